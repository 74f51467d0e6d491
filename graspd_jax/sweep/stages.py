"""The work done for one object, stage by stage: load (mesh, convex pieces, SDF grid; cached),
optimise, evaluate and write. :mod:`graspd_jax.sweep.pipeline` decides where and when each
stage runs; each function here is the same whichever thread or process calls it.
"""

from __future__ import annotations

import datetime
import os
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from graspd_jax import results as results_lib
from graspd_jax.sweep.discovery import ObjectEntry, object_seed
from graspd_jax.sweep.settings import Settings

OPTIMISER_LOCK = threading.Lock()
"""Held while a batch is optimised: the evaluate stage's further screening rounds
(:func:`round_candidates`) and the optimise stage's next object take turns, so the batch plan's
memory estimate holds."""


class AllInvalidError(RuntimeError):
    """Every grasp of an object is non-finite: the object failed."""


def error_record(entry: ObjectEntry, stage: str, exc: BaseException) -> dict:
    """The ``errors/<id>.json`` record of an object that failed in ``stage``: one-line reason
    (a ``MeshError``'s own message, else ``"<path>: <stage> failed: <type>: <message>"``) and,
    for failures that are not the mesh file's, the traceback."""
    from graspd_jax.objects import MeshError

    if isinstance(exc, MeshError):
        reason = str(exc)
        detail = None
    else:
        reason = f"{entry.path}: {stage} failed: {type(exc).__name__}: {exc}"
        reason = " ".join(reason.split())
        detail = "".join(traceback.format_exception(exc))
    record = {"object": entry.object_id, "path": str(entry.path), "stage": stage,
              "reason": reason,
              "time": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
    if detail:
        record["traceback"] = detail
    return record


def _raw_diagonal(path: Path) -> float | None:
    """Bounding-box diagonal of a mesh file's referenced vertices in file units (None when it
    does not parse: loading then reports why)."""
    import trimesh

    try:
        m = trimesh.load(str(path), force="mesh", process=False)
        v = np.asarray(m.vertices, np.float64)[np.unique(np.asarray(m.faces))]
        d = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    except Exception:  # trimesh raises many types on junk input
        return None
    return d if np.isfinite(d) and d > 0 else None


def load_object_of(entry: ObjectEntry, scale: float, object_config=None):
    """The entry's GraspObject: at ``scale``, or rescaled so that its bounding-box diagonal is
    ``entry.size`` (scale = size / diagonal in file units), with the settings of
    ``object_config`` (a :class:`graspd_jax.config.ObjectConfig`; None: its defaults): SDF
    resolution, surface samples, geometry and decomposition. Builds (or reads from the cache)
    its convex pieces and SDF grid."""
    from graspd_jax.config import ObjectConfig
    from graspd_jax.objects import load_object, object_kwargs

    if entry.size is not None:
        diagonal = _raw_diagonal(entry.path)
        if diagonal is not None:
            scale = entry.size / diagonal
    return load_object(entry.path, scale,
                       **object_kwargs(object_config if object_config is not None
                                       else ObjectConfig()))


def load_entry(entry: ObjectEntry, settings: Settings):
    """:func:`load_object_of` with the sweep's scale and object settings."""
    return load_object_of(entry, settings.scale, settings.config.object)


def build_ahead(entry: ObjectEntry, scale: float, object_config=None,
                cache_root: str | None = None) -> float:
    """Process-pool task: loads the entry once so that its convex pieces and SDF grid are in
    the on-disk cache when the sweep loads it (any failure is left for that load to report).

    Args:
      object_config: the sweep's :class:`graspd_jax.config.ObjectConfig` (None: defaults).
      cache_root: the sweep's :func:`graspd_jax.cache.cache_root` (a pool worker's environment
        is the one its pool started with, which the caller may have changed since).

    Returns:
      the seconds it took.
    """
    t0 = time.perf_counter()
    if cache_root is not None:
        from graspd_jax import cache as cache_lib

        os.environ[cache_lib.CACHE_ENV_VAR] = cache_root  # this worker's own environment
    try:
        load_object_of(entry, scale, object_config)
    except Exception:  # the sweep's own load of this entry records the error
        pass
    return time.perf_counter() - t0


def optimize_one(hand, obj, entry, settings, console, recorder, stats):
    """Optimises one object. Returns (grasps, wall time, history or None)."""
    from graspd_jax import batching

    steps = settings.config.optim.steps
    history = recorder.history() if recorder is not None else None
    plan = batching.plan_batches(hand, obj, settings.optimised, settings.config)
    if stats.batch_plan is None:
        stats.batch_plan = plan.describe()
        console.message(f"optimiser: {stats.batch_plan}")

    def on_chunk(batch, steps_done, params, losses):
        where = f" batch {batch + 1}/{plan.batches}" if plan.batches > 1 else ""
        console.step(f"{entry.object_id}{where} step {steps_done}/{steps}")
        if history is not None and batch == 0:  # the tracked grasps are the first ones
            history.on_chunk(steps_done, params, losses)

    t0 = time.perf_counter()
    if screens(settings):  # every candidate (the same keys): the evaluate stage keeps the best
        kw = dict(num_grasps=settings.optimised, candidates=1)
    else:
        kw = dict(num_grasps=settings.grasps, candidates=settings.candidates)
    with OPTIMISER_LOCK:
        grasps = batching.optimize_in_batches(
            hand, obj, key=object_seed(settings.seed, entry.object_id), config=settings.config,
            plan=plan, on_chunk=on_chunk, **kw)
    return grasps, time.perf_counter() - t0, history


def round_candidates(hand, obj, entry, settings, r: int):
    """The r-th further round of one object's candidates for the closing screen
    (`graspd_jax.evaluate.screening.screen_rounds`): ``settings.optimised`` grasps, their keys
    split from the object's seed with r folded in."""
    import jax

    from graspd_jax import batching

    key = jax.random.fold_in(jax.random.key(object_seed(settings.seed, entry.object_id)), r)
    with OPTIMISER_LOCK:  # the optimise stage's next object waits: one batch in memory
        return batching.optimize_in_batches(hand, obj, key=key, num_grasps=settings.optimised,
                                            config=settings.config)


def screens(settings: Settings) -> bool:
    """The kept grasps are chosen by their closing in MuJoCo (``graspd_jax.screen``), in the
    evaluate stage: the optimise stage hands over every candidate (`Settings.screens`)."""
    return settings.screens


def evaluate_and_write(hand, obj, entry, grasps, opt_s, settings, out, fp, config_json,
                       result_versions, mesh_sha, claimer, clock=None):
    """Evaluates one object's grasps and writes its npz. Returns the evaluation time, or None
    when the claim was taken over meanwhile (the new owner writes the result).

    Args:
      clock: a :class:`graspd_jax.sweep.pipeline.StageClock` that gets the ``screen`` (the
        candidates' closing, :func:`screens`), ``evaluate`` and ``write`` times (None: not
        recorded).
    """
    from graspd_jax.evaluate import evaluate
    from graspd_jax.evaluate.screening import screen_rounds

    t0 = time.perf_counter()
    truth = getattr(obj, "ground_truth", None)  # sensed objects: score on the true mesh
    if screens(settings) and len(grasps.loss) > settings.grasps:
        # the candidates close on the object the optimiser saw (a sensed object's estimate);
        # where too few close well (the first tier), more rounds of them (this thread, the
        # optimiser's lock)
        grasps = screen_rounds(
            hand, obj, grasps, settings.grasps,
            lambda r: round_candidates(hand, obj, entry, settings, r),
            rounds=settings.rounds, config=settings.eval_config,
            until_tier=settings.until_tier, min_score=settings.min_score)
    t_eval = time.perf_counter()
    metrics = evaluate(hand, obj if truth is None else truth, grasps,
                       config=settings.eval_config)
    t1 = time.perf_counter()
    eval_s = t1 - t0  # the screening included
    arrays = results_lib.pack_object(
        object_id=entry.object_id, mesh=obj.mesh, grasps=grasps, metrics=metrics,
        seed=object_seed(settings.seed, entry.object_id), sweep_seed=settings.seed,
        hand_path=hand.path, hand_sha256=hand.sha256, config=config_json, fingerprint=fp,
        versions=result_versions, mesh_sha256=mesh_sha, size=entry.size,
        optimize_s=opt_s, evaluate_s=eval_s)
    arrays["written_by"] = np.asarray(f"{results_lib.HOST}:{os.getpid()}")
    try:
        if not claimer.owns(entry.object_id):
            return None
        results_lib.write_npz(results_lib.object_path(out, entry.object_id), arrays)
        results_lib.clear_error(out, entry.object_id)
    finally:
        if clock is not None:
            if screens(settings):
                clock.add("screen", t_eval - t0)
            clock.add("evaluate", t1 - t_eval)
            clock.add("write", time.perf_counter() - t1)
    return eval_s
