"""Where and when each stage of a sweep runs, so that no stage waits when it need not.

- **build ahead** (a process pool, ``prefetch`` processes): the convex pieces and SDF grids of
  the next objects in the queue are built into the on-disk cache (:func:`stages.build_ahead`)
  while earlier objects are optimised;
- **load** (one thread): the next object is read (from that cache) while this one is
  optimised;
- **optimise** (the calling thread): one object at a time;
- **evaluate and write** (one thread): object k's analytic metrics, MuJoCo rollouts and npz,
  while object k+1 (and k+2) are optimised; at most :data:`MAX_PENDING_EVALUATIONS` objects
  wait for it.

``sequential=True`` does the same stages one after the other in the calling thread (no pool,
no threads). Every stage of an object depends only on that object (its id, file and the
settings), so both give the same results, object for object. :class:`StageClock` adds up the
time each stage is busy; :func:`format_stages` is the line printed at the end of a sweep.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspd_jax import results as results_lib
from graspd_jax.cache import cache_root
from graspd_jax.sweep import stages
from graspd_jax.sweep.console import Console
from graspd_jax.sweep.discovery import ObjectEntry
from graspd_jax.sweep.settings import Settings, settings_dict

MAX_PENDING_EVALUATIONS = 2
"""Objects optimised but not yet evaluated and written, at most (the optimiser waits for the
evaluator beyond this)."""
STAGES = ("prefetch", "load", "optimize", "screen", "evaluate", "write", "summary")
"""The stages :class:`StageClock` reports, in pipeline order."""


def default_prefetch() -> int:
    """Processes building convex pieces and SDF grids ahead: one fewer than the CPU cores,
    at least 1, at most 4."""
    return max(1, min(4, (os.cpu_count() or 1) - 1))


@dataclass
class SweepStats:
    """What a sweep did (filled in as it goes)."""

    total: int = 0  # objects in this shard
    already_done: int = 0
    succeeded: int = 0
    failed: int = 0
    failed_run: int = 0  # of which in the optimiser or the evaluation (exit status 3)
    by_others: int = 0  # done or failed by another process sharing the folder
    grasps: int = 0  # grasps optimised and evaluated by this run
    optimize_s: float = 0.0
    evaluate_s: float = 0.0
    first_object_s: float | None = None  # optimisation wall time of the first object (compile)
    wall_s: float = 0.0
    batch_plan: str | None = None


class StageClock:
    """Busy seconds per stage, added from any thread.

    Attributes:
      workers: stage -> how many run it at once (a pool's size; default 1).
    """

    def __init__(self):
        self.busy: dict[str, float] = collections.defaultdict(float)
        self.workers: dict[str, int] = {}
        self._lock = threading.Lock()

    def add(self, stage: str, seconds: float) -> None:
        with self._lock:
            self.busy[stage] += float(seconds)

    @contextlib.contextmanager
    def timing(self, stage: str):
        """``with clock.timing("optimize"): ...`` adds the block's wall time to the stage."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(stage, time.perf_counter() - t0)

    def report(self, wall_s: float) -> dict:
        """``{stage: {"busy_s", "workers", "busy_fraction"}}`` for every stage that ran:
        busy fraction = busy seconds / (workers x wall seconds)."""
        with self._lock:
            busy = dict(self.busy)
        names = [s for s in STAGES if s in busy] + sorted(set(busy) - set(STAGES))
        out = {}
        for name in names:
            w = self.workers.get(name, 1)
            out[name] = {"busy_s": round(busy[name], 3), "workers": w,
                         "busy_fraction": round(busy[name] / (w * wall_s), 4)
                         if wall_s > 0 else None}
        return out


def format_stages(report: dict, wall_s: float) -> str:
    """``"stages (busy fraction of 708.1 s, sweep start to summary): prefetch 0.02
    (1 process), load 0.01, optimize 0.97, evaluate 0.25, write 0.00, summary 0.00"``."""
    parts = []
    for name, r in report.items():
        frac = r["busy_fraction"]
        text = f"{name} {frac:.2f}" if frac is not None else f"{name} -"
        if r["workers"] > 1 or name == "prefetch":
            text += f" ({r['workers']} process{'es' if r['workers'] > 1 else ''})"
        parts.append(text)
    return (f"stages (busy fraction of {wall_s:.1f} s, sweep start to summary): "
            + ", ".join(parts))


class _Immediate:
    """An executor that runs each task at once in the calling thread (the sequential sweep)."""

    def submit(self, fn, *args, **kwargs) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - delivered by result(), as a pool does
            future.set_exception(e)
        return future

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class Prefetcher:
    """Builds the convex pieces and SDF grids of the next entries in a process pool (the
    on-disk caches of :mod:`graspd_jax.cache`), so that loading them is a cache read.

    Args:
      settings: the sweep's settings (scale and object settings).
      processes: pool size; 0 builds nothing ahead.
      depth: entries built ahead at most, beyond the one being loaded.
      clock: gets the ``prefetch`` time (the workers' own busy seconds).
    """

    def __init__(self, settings: Settings, processes: int, clock: StageClock,
                 depth: int | None = None):
        self.settings = settings
        self.processes = int(processes)
        self.depth = 2 * self.processes if depth is None else int(depth)
        self.clock = clock
        self.pool: cf.ProcessPoolExecutor | None = None
        self.futures: dict[str, cf.Future] = {}
        if self.processes > 0:
            clock.workers["prefetch"] = self.processes

    def ahead(self, entries: Sequence[ObjectEntry]) -> None:
        """Submits the first ``depth`` of ``entries`` not submitted yet."""
        if self.processes <= 0:
            return
        cfg = self.settings.config.object
        for e in list(entries)[: self.depth]:
            if e.object_id in self.futures:
                continue
            if self.pool is None:
                # forkserver: workers fork from a clean server that imported the stages once
                # (no fork of the multithreaded JAX parent; unlike spawn, the caller's
                # __main__ is not re-run in the workers)
                ctx = multiprocessing.get_context("forkserver")
                ctx.set_forkserver_preload([stages.__name__])
                self.pool = cf.ProcessPoolExecutor(self.processes, mp_context=ctx)
            try:
                f = self.pool.submit(stages.build_ahead, e, self.settings.scale, cfg,
                                     str(cache_root()))
            except RuntimeError:  # a broken pool: the loads simply build in-process
                self.processes = 0
                return
            f.add_done_callback(self._done)
            self.futures[e.object_id] = f

    def _done(self, f: cf.Future) -> None:
        if not f.cancelled() and f.exception() is None:
            self.clock.add("prefetch", f.result())

    def wait(self, entry: ObjectEntry) -> None:
        """Until the entry's build (if submitted) has ended, however it ended."""
        f = self.futures.pop(entry.object_id, None)
        if f is not None:
            with contextlib.suppress(Exception):
                f.result()

    def close(self, cancel: bool = False) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=not cancel, cancel_futures=True)
            self.pool = None


@dataclass
class Context:
    """What every object of a run shares."""

    settings: Settings
    hand: object
    out: Path
    fingerprint: str
    result_versions: dict
    shas: dict  # object id -> mesh file sha256
    claimer: object
    started: float  # time.time() at the start: error records newer than this are this run's

    def expected(self, entry: ObjectEntry) -> results_lib.Expected:
        return results_lib.Expected(mesh_sha256=self.shas.get(entry.object_id),
                                    size=entry.size, fingerprint=self.fingerprint,
                                    versions=self.result_versions)

    def done(self, entry: ObjectEntry) -> bool:
        return results_lib.is_done(self.out, entry.object_id, self.expected(entry))

    def failed_in_this_run(self, entry: ObjectEntry) -> bool:
        try:
            return results_lib.error_path(self.out, entry.object_id).stat().st_mtime >= \
                self.started - 1.0
        except FileNotFoundError:
            return False


class _Queue:
    """The entries still to do; hands out the next one this process could claim."""

    def __init__(self, entries: Sequence[ObjectEntry], ctx: Context, stats: SweepStats,
                 poll_s: float):
        self.left = list(entries)
        self.ctx = ctx
        self.stats = stats
        self.poll_s = poll_s
        self.mine: set[str] = set()

    def take(self, block: bool, console: Console | None = None) -> ObjectEntry | None:
        """The next entry claimed by this process; None when none is claimable now
        (``block``: waits while other processes hold the rest; None when nothing is left)."""
        waited = False
        while True:
            still = []
            got = None
            for k, e in enumerate(self.left):
                if self.ctx.done(e) or self.ctx.failed_in_this_run(e):
                    self.stats.by_others += 1
                    if console is not None:
                        console.object_done(0)
                    continue
                if self.ctx.claimer.try_claim(e.object_id):
                    if self.ctx.done(e):  # finished between the check and the claim
                        self.ctx.claimer.release(e.object_id)
                        self.stats.by_others += 1
                        continue
                    got = e
                    still.extend(self.left[k + 1:])
                    break
                still.append(e)
            self.left = still
            if got is not None or not self.left or not block:
                return got
            if console is not None and not waited:
                console.message(f"waiting for {len(self.left)} object(s) other processes are "
                                "doing (taken over if they stop)")
                waited = True
            time.sleep(self.poll_s)



def run_objects(entries: Sequence[ObjectEntry], ctx: Context, *, console: Console,
                recorder=None, stats: SweepStats, poll_s: float = 1.0,
                clock: StageClock | None = None, prefetch: int = 0,
                sequential: bool = False) -> None:
    """Claims, loads, optimises, evaluates and writes every entry not done; then waits for
    the objects other processes hold, taking over those whose claims go stale.

    Args:
      entries: the objects to do (this shard's, not done).
      ctx: what every object shares.
      console: progress and messages. recorder: a ``viz.Recorder`` or None.
      stats: filled in. poll_s: how often to look at the other processes' claims.
      clock: gets each stage's busy time (None: a private one).
      prefetch: processes building convex pieces and SDF grids ahead (0: none).
      sequential: every stage in this thread, one object after the other (no pool, no
        threads; the same results).
    """
    settings, hand, out = ctx.settings, ctx.hand, ctx.out
    config_json = settings_dict(settings, hand)
    cfg = settings.config
    clock = clock or StageClock()
    queue = _Queue(entries, ctx, stats, poll_s)
    builder = Prefetcher(settings, 0 if sequential else prefetch, clock)
    max_pending = 1 if sequential else MAX_PENDING_EVALUATIONS

    def load(entry):
        builder.wait(entry)
        try:
            with clock.timing("load"):
                return stages.load_entry(entry, settings), None
        except Exception as e:  # every failure of one object is recorded, the sweep goes on
            return None, stages.error_record(entry, "load", e)

    def fail(entry, record):
        results_lib.write_error(out, record)
        ctx.claimer.release(entry.object_id)
        console.message(f"error: {record['reason']}", error=True)
        stats.failed += 1
        stats.failed_run += record["stage"] != "load"
        console.object_done(0)

    def collect(item):
        entry, n, future = item
        try:
            eval_s = future.result()
        except Exception as e:
            fail(entry, stages.error_record(entry, "evaluate", e))
            return
        ctx.claimer.release(entry.object_id)
        if eval_s is None:
            console.message(f"warning: {entry.object_id}: claim taken over by another process "
                            "(this one was unresponsive); its result is theirs", error=True)
            stats.by_others += 1
            console.object_done(0)
            return
        stats.evaluate_s += eval_s
        stats.succeeded += 1
        stats.grasps += n
        console.object_done(n)

    pending: collections.deque = collections.deque()

    def drain(keep: int) -> None:
        """Collects the finished evaluations (in order), and waits until at most ``keep``
        are left."""
        while pending and (len(pending) > keep or pending[0][2].done()):
            collect(pending.popleft())

    def optimise(entry, obj):
        try:
            with clock.timing("optimize"):
                grasps, opt_s, history = stages.optimize_one(hand, obj, entry, settings,
                                                             console, recorder, stats)
            if not np.any(grasps.valid):
                raise stages.AllInvalidError(
                    f"all {len(grasps)} grasps are invalid (non-finite loss or "
                    "gradient): check the learning rates and loss weights")
        except Exception as e:
            fail(entry, stages.error_record(entry, "optimize", e))
            return None
        if recorder is not None:
            try:
                recorder.log_object(entry.object_id, hand, obj, grasps, history, config=cfg,
                                    eval_config=settings.eval_config)
            except Exception as e:  # a recording problem never costs results
                console.message(f"warning: {entry.object_id}: not recorded: "
                                f"{type(e).__name__}: {e}", error=True)
        stats.optimize_s += opt_s
        if stats.first_object_s is None:
            stats.first_object_s = opt_s
        return grasps, opt_s

    if sequential:
        pools = (_Immediate(), _Immediate())
    else:
        pools = (cf.ThreadPoolExecutor(1, thread_name_prefix="load"),
                 cf.ThreadPoolExecutor(1, thread_name_prefix="evaluate"))
    with pools[0] as loader, pools[1] as evaluator:
        entry = queue.take(block=True, console=console)
        builder.ahead(queue.left)
        next_load = loader.submit(load, entry) if entry is not None else None
        try:
            while entry is not None:
                obj, err = next_load.result()
                following = queue.take(block=False, console=console)
                builder.ahead(queue.left)
                next_load = loader.submit(load, following) if following is not None else None
                done = fail(entry, err) if err is not None else optimise(entry, obj)
                if done is not None:
                    grasps, opt_s = done
                    drain(max_pending - 1)
                    kept = min(len(grasps), settings.grasps)  # screened: the best of them
                    pending.append((entry, kept, evaluator.submit(
                        stages.evaluate_and_write, hand, obj, entry, grasps, opt_s, settings,
                        out, ctx.fingerprint, config_json, ctx.result_versions,
                        ctx.shas.get(entry.object_id), ctx.claimer, clock)))
                drain(max_pending)  # only those already finished
                if following is None:
                    drain(0)  # finish (and release) ours before waiting
                    following = queue.take(block=True, console=console)
                    builder.ahead(queue.left)
                    if following is not None:
                        next_load = loader.submit(load, following)
                entry = following
            drain(0)
        except BaseException:
            if next_load is not None:
                next_load.cancel()
            for item in pending:  # keep what the worker finishes; a second ^C abandons it
                item[2].cancel()
            builder.close(cancel=True)
            raise
        finally:
            builder.close()
