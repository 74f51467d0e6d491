"""The command line of ``python -m graspd_jax.sweep``: arguments, the run and its console
output, ``--summarize-only`` and ``--clear-cache``.

For every object: claim it (:mod:`graspd_jax.claims`: any number of processes may share one
``--out``), load and validate the mesh and build its SDF (cached), optimise ``--grasps``
grasps in batches that fit the memory (:mod:`graspd_jax.batching`; one compiled step for the
whole sweep: every SDF has the same shape), evaluate them (analytic metrics and MuJoCo
rollouts) and write ``objects/<id>.npz`` atomically (:mod:`graspd_jax.sweep.pipeline`: the
stages overlap). At the end the per-grasp rows, the summary table and the error list are
regenerated from the per-object files made with this run's settings and package versions
(:mod:`graspd_jax.sweep.finalize`; see :mod:`graspd_jax.results` for the folder layout), by
one process at a time; the last process to finish writes the complete summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from graspd_jax import determinism
from graspd_jax import results as results_lib
from graspd_jax.sweep.console import Console
from graspd_jax.sweep.discovery import discover, distinct_from_folder, file_sha256, select_shard
from graspd_jax.sweep.finalize import finalize, verification_totals
from graspd_jax.sweep.pipeline import (
    Context,
    StageClock,
    SweepStats,
    default_prefetch,
    format_stages,
    run_objects,
)
from graspd_jax.sweep.settings import (
    DEFAULT_CANDIDATES,
    DEFAULT_GRASPS,
    DEFAULT_MIN_SCORE,
    DEFAULT_ROUNDS,
    RESULT_PACKAGES,
    SCREENS,
    Settings,
    SettingsError,
    check_folder,
    check_hand,
    fingerprint,
    settings_dict,
    settings_from_args,
    versions,
)
from graspd_jax.sweep.stages import screens

MAX_TABLE_OBJECTS = 40
"""With more objects than this, only the overall rows of the table are printed."""

EPILOG = """\
examples:
  # grasps for the bundled household objects (what `make run` does)
  python -m graspd_jax.sweep --bundled --out results/bundled --grasps 8 --steps 600

  # a dataset folder (searched recursively), millimetre meshes, no rollouts, a viewer file
  python -m graspd_jax.sweep data/meshes --scale 0.001 --out results/meshes \\
      --no-simulate --rerun results/meshes.rrd

  # job array: every task runs the same command into the same DIR (objects are claimed
  # one at a time); see examples/slurm/sweep.sbatch. Rerun any task to resume.
  python -m graspd_jax.sweep data/meshes --out results/meshes

  # every mesh at three sizes (bounding-box diagonal, metres): ids mug@0.1, mug@0.16, ...
  python -m graspd_jax.sweep data/meshes --size 0.1,0.16,0.25 --out results/sizes

  # rebuild grasps.*, summary.* and errors.jsonl from the per-object files
  python -m graspd_jax.sweep --summarize-only results/meshes

outputs (in --out DIR):
  objects/<id>.npz      every grasp of one object: poses in the mesh file's frame (after
                        --scale), pregrasp/squeeze joints, losses, metrics, settings
  grasps.jsonl/.csv     one row per grasp, same names as in the npz
  summary.json/.csv     the Grasp'D table: all grasps and the top-2 / top-5 per object (by
                        predicted success), each row's columns over its subset
  errors.jsonl          one line per object that could not be done, with the reason
  run.json              settings, versions, devices, command line, cache location and size
  claims/<id>.lock      objects being worked on (deleted when done)
  report/index.html     one page: counts, table, plots, pictures of the best grasps
                        (skip with --no-report; redo with python -m graspd_jax.report DIR)

Rerunning the same command skips finished objects (same mesh content, settings and package
versions) and retries failed ones; an object whose mesh file changed is redone. Rerunning with
other settings into a folder with results stops at once; add --overwrite to redo those
objects (results of other settings are never mixed into the summary). Exit status: 0 when
every object is done or failed only because its mesh file is unusable (errors.jsonl), 1 when
no object could be done, 2 for bad arguments or settings, 3 when an object failed in the
optimiser or the evaluation (e.g. every grasp non-finite), 130 when interrupted. Folder inputs
contribute files ending in .obj .stl .ply .off .glb (any case); a file named explicitly is
always attempted. Settings file (--config): TOML or YAML with the sections of
graspd_jax.Config (optim, contact, weights, init, object, hand, liu), plus [evaluate]
(graspd_jax.EvalConfig fields) and [sweep] (grasps, candidates, screen, seed, scale, hand,
size); flags override it.

environment: GRASPD_JAX_CACHE=DIR keeps SDF grids (default ~/.cache/graspd_jax);
JAX_COMPILATION_CACHE_DIR=DIR keeps compiled steps between runs (JAX's persistent cache) and,
under DIR/graspd_programs, the traced optimiser programs (GRASPD_JAX_PROGRAMS=DIR elsewhere,
=off none), so a warm run starts its first step in seconds.
"""



def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected I/N (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise argparse.ArgumentTypeError(f"need 0 <= I < N, got {text!r}")
    return i, n


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _non_negative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


def _unit_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= v <= 1.0:  # NaN fails too
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _sizes(text: str) -> tuple[float, ...]:
    try:
        values = tuple(_positive_float(t) for t in text.split(",") if t.strip())
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected positive diagonals in metres, e.g. 0.1,0.16, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected at least one size, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m graspd_jax.sweep",
        description="Synthesise and evaluate grasps of a hand for every mesh in OBJECTS "
                    "(files and folders). Results go to --out DIR; rerun to resume.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("objects", nargs="*", metavar="OBJECTS",
                   help="mesh files (.obj .stl .ply .off .glb) or folders to search recursively")
    p.add_argument("--out", metavar="DIR", help="results folder (created; required)")
    p.add_argument("--bundled", action="store_true",
                   help="add the bundled household test objects (sphere, mug, bowl, ...)")
    p.add_argument("--hand", metavar="NAME|PATH",
                   help="hand: a bundled one (shadow, allegro, leap), an MJCF file, or a folder "
                        "with hand.toml and its MJCF (default: shadow)")
    p.add_argument("--grasps", type=_positive_int, metavar="N",
                   help=f"grasps per object (default {DEFAULT_GRASPS})")
    p.add_argument("--candidates", type=_positive_int, metavar="K",
                   help="optimise K x N grasps per object and keep the N with the highest "
                        f"predicted-success score (default {DEFAULT_CANDIDATES}; 1 keeps all)")
    p.add_argument("--screen", choices=SCREENS,
                   help="how the N kept are chosen among the candidates: 'closing' (default): "
                        "those whose approach and squeeze, simulated once in MuJoCo, hold the "
                        "object in place first (those with >= 3 fingertips on it and <= 0.5 "
                        "mm of self-penetration before the others), each by the score times "
                        "how well they do; "
                        "'score': by the optimiser's predicted-success score alone")
    p.add_argument("--rounds", type=_positive_int, metavar="R",
                   help="with the closing screen: while fewer than N of the candidates close "
                        "well (closing factor >= 0.5) with >= 3 fingertips and <= 0.5 mm of "
                        "self-penetration, optimise another K x N, up to R rounds in all "
                        f"(default {DEFAULT_ROUNDS}; 1: one round)")
    p.add_argument("--until-tier", type=int, choices=(0, 1), metavar="T",
                   help="with the closing screen: the tier the rounds count: 0 (default), "
                        "close well with >= 3 fingertips and <= 0.5 mm of self-penetration; "
                        "1, close well (fewer rounds, fewer fingertip grasps)")
    p.add_argument("--min-score", type=_unit_float, metavar="S",
                   help="with the closing screen: a grasp of that tier counts towards the N "
                        f"from this score x closing factor (default {DEFAULT_MIN_SCORE}; 0: "
                        "every one)")
    p.add_argument("--steps", type=_positive_int, metavar="S",
                   help="optimisation steps per grasp (default: the preset's, 800)")
    p.add_argument("--collision-every", type=_positive_int, metavar="K",
                   help="compute the costliest collision terms (self-collision, object in "
                        "hand, object edges) every K steps in both stages and hold their "
                        "gradient in between (default 1: every step; 4: a 2.6x faster step "
                        "at large batches, benchmarks/results/collision_every.md)")
    p.add_argument("--held-terms", metavar="NAMES",
                   help="with --collision-every K > 1: which of self_collision, object_in_hand, "
                        "object_edges are held, comma-separated (default all three; "
                        "self_collision alone keeps the raw grasps' contacts)")
    p.add_argument("--select-every", type=_positive_int, metavar="K",
                   help="object_in_hand and object_edges rank their object samples every K "
                        "steps in both stages and test the chosen ones exactly every step "
                        "(default 1; with --held-terms self_collision and --collision-every 4: "
                        "~2x the CPU step at the contacts of every step)")
    p.add_argument("--seed", type=int, metavar="K", help="random seed (default 0)")
    p.add_argument("--deterministic", action=argparse.BooleanOptionalAction, default=True,
                   help="on a GPU, XLA flags that make a seed give the same grasps in every "
                        "run (graspd_jax.determinism; default on; the optimiser is then "
                        "several times slower on a GPU: --no-deterministic for speed; the CPU "
                        "is deterministic either way)")
    p.add_argument("--scale", type=_positive_float, metavar="X",
                   help="factor from mesh file units to metres, e.g. 0.001 for mm (default 1)")
    p.add_argument("--size", type=_sizes, metavar="D1,D2,...",
                   help="sweep every mesh once per size: rescaled to this bounding-box "
                        "diagonal (metres; --scale is then ignored), id <name>@<D>")
    p.add_argument("--resolution", type=_positive_int, metavar="R",
                   help="SDF grid nodes per axis, the same for every object (default 64; "
                        "8..256)")
    p.add_argument("--max-batch", type=_positive_int, metavar="B",
                   help="at most B grasps optimised at once (default: as many as fit the "
                        "memory; results do not depend on it)")
    p.add_argument("--preset", choices=("graspd", "liu2020"),
                   help="objective: graspd (Turpin et al. 2022, default) or liu2020 "
                        "(Liu et al. 2020)")
    p.add_argument("--config", metavar="FILE", help="TOML/YAML settings (see below)")
    p.add_argument("--shard", type=_shard, metavar="I/N", default=(0, 1),
                   help="do only the I-th of every N objects (sorted by id), for job arrays")
    p.add_argument("--overwrite", action="store_true",
                   help="redo objects whose results in --out were made with other settings "
                        "or package versions (without it the sweep stops)")
    p.add_argument("--claim-timeout", type=_positive_float, metavar="S",
                   default=claims_default_timeout(),
                   help="an object claimed by a process that has not shown life for S "
                        "seconds is taken over (default %(default)g; a dead pid on this host "
                        "at once)")
    p.add_argument("--summarize-only", metavar="DIR",
                   help="only rebuild DIR's grasps.*, summary.* and errors.jsonl")
    p.add_argument("--clear-cache", action="store_true",
                   help="delete the SDF-grid and decomposition caches ($GRASPD_JAX_CACHE, "
                        "default ~/.cache/graspd_jax) and exit")
    p.add_argument("--no-simulate", action="store_true",
                   help="skip the MuJoCo rollouts (sim_* fields are NaN / False); the "
                        "candidates are then kept by score unless --screen closing is given")
    p.add_argument("--simulator", choices=("mujoco", "mjx", "auto"),
                   help="rollout simulator ([evaluate] simulator): MuJoCo C on the CPU "
                        "(default, the reference), MJX batched on the accelerator, or auto "
                        "(MJX when JAX runs on a GPU)")
    p.add_argument("--verify-fraction", type=float, metavar="F",
                   help="with the MJX simulator, re-simulate a random fraction F of each "
                        "object's grasps with MuJoCo C and record the agreement "
                        "([evaluate] verify_fraction; run.json's mjx_verification)")
    p.add_argument("--rerun", metavar="FILE.rrd",
                   help="write a rerun-sdk recording (open with `rerun FILE.rrd`)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table; errors only")
    p.add_argument("--no-report", action="store_true",
                   help="do not write DIR/report/index.html (graspd_jax.report) at the end")
    p.add_argument("--prefetch", type=_non_negative_int, metavar="P",
                   help="processes that build the next objects' convex pieces and SDF grids "
                        "into the cache ahead of the optimiser (default: CPU cores - 1, "
                        f"currently {default_prefetch()}; 0: none; results do not depend "
                        "on it)")
    p.add_argument("--sequential", action="store_true",
                   help="run the stages one after the other in one thread, no overlap and no "
                        "prefetch (the same results; for timing and debugging)")
    return p


def claims_default_timeout() -> float:
    from graspd_jax.claims import DEFAULT_TIMEOUT_S

    return DEFAULT_TIMEOUT_S




def cache_info() -> dict:
    """Where the caches are and how big (``graspd_jax.objects.cache_info`` when available)."""
    from graspd_jax import objects

    if hasattr(objects, "cache_info"):
        return results_lib.json_safe(objects.cache_info())
    from graspd_jax import sdf
    from graspd_jax.evaluate import decompose

    info = {}
    for name, folder in (("sdf", sdf.default_cache_dir()),
                         ("coacd", decompose.default_cache_dir())):
        folder = Path(folder).expanduser()
        files = [p for p in folder.rglob("*") if p.is_file()] if folder.is_dir() else []
        info[name] = {"path": str(folder), "files": len(files),
                      "bytes": sum(p.stat().st_size for p in files)}
    return info




def _devices() -> list[str]:
    import jax

    return [f"{d.platform}:{d.id} {d.device_kind}" for d in jax.devices()]


def _settings_error(text: str) -> SystemExit:
    print(f"error: {' '.join(text.split())}", file=sys.stderr, flush=True)
    return SystemExit(2)


def summarize_only(folder: str, quiet: bool) -> int:
    """``--summarize-only DIR``: rebuilds the row files, the table and the error list."""
    from graspd_jax.evaluate import summary

    out = Path(folder)
    if not (out / results_lib.OBJECTS_DIR).is_dir():
        raise _settings_error(f"{out}: not a results folder (no {results_lib.OBJECTS_DIR}/)")
    from graspd_jax.claims import Claimer

    left_out: list[str] = []
    with Claimer(out, folder="claims/_run") as lock:
        lock.wait_for("summary")
        try:
            table = finalize(out, left_out=left_out)
        except ValueError as e:
            raise _settings_error(str(e)) from None
        finally:
            lock.release("summary")
    for line in left_out:
        print(f"left out: {line}", file=sys.stderr)
    if not quiet:
        print(summary.format_table([r for r in table if r["object"] == "overall"]
                                   if len(table) > 2 * MAX_TABLE_OBJECTS else table))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the sweep. Returns the exit code (see the epilog of :func:`build_parser`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.deterministic:  # before anything starts a JAX backend (XLA reads its flags once)
        try:
            determinism.deterministic_gpu()
        except RuntimeError as e:
            raise _settings_error(f"{e} (or pass --no-deterministic)") from None
    if args.clear_cache:
        from graspd_jax import cache as cache_lib

        root = cache_lib.cache_root()
        print(f"removed {cache_lib.clear_cache(root)} cache entries from {root}")
        return 0
    if args.summarize_only:
        return summarize_only(args.summarize_only, args.quiet)
    if not args.out:
        parser.error("the following arguments are required: --out")
    if not args.objects and not args.bundled:
        parser.error("give mesh files or folders, or --bundled")
    try:
        settings = settings_from_args(args)
    except SettingsError as e:
        raise _settings_error(str(e)) from None
    from graspd_jax.hand import hand_kwargs, load_hand

    try:
        hand = load_hand(settings.hand_path, **hand_kwargs(settings.config.hand))
        note = check_hand(hand, settings.config)
    except SettingsError as e:
        raise _settings_error(str(e)) from None
    except Exception as e:
        raise _settings_error(f"--hand {settings.hand_path}: {type(e).__name__}: {e}") from None
    if note:
        print(f"note: {note}", file=sys.stderr)
    return run(args, settings, hand, argv)


def run(args: argparse.Namespace, settings: Settings, hand, argv: Sequence[str] | None) -> int:
    """The sweep proper, after argument checking (see :func:`main`)."""
    import jax

    from graspd_jax.claims import Claimer
    from graspd_jax.evaluate import summary
    from graspd_jax.optim import optimizer as optimize_lib

    t_start = time.perf_counter()
    started_at = time.time()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    out = Path(args.out)
    quiet = args.quiet
    fp = fingerprint(settings, hand)
    result_versions = versions(RESULT_PACKAGES)
    current = settings_dict(settings, hand)
    if (out / results_lib.OBJECTS_DIR).is_dir() and not args.overwrite:
        count, first = check_folder(out, fp, result_versions, current)
        if count:
            raise _settings_error(
                f"{out} holds {count} result(s) made with other settings or package versions "
                f"({first}); rerun with --overwrite to redo them with these settings, or use "
                "another --out")
    (out / results_lib.OBJECTS_DIR).mkdir(parents=True, exist_ok=True)
    for folder in (out, out / results_lib.OBJECTS_DIR, out / results_lib.ERRORS_DIR):
        results_lib.remove_stale_temporaries(folder)

    found, skipped = discover(args.objects, bundled=args.bundled, sizes=settings.sizes)
    shas = {e.object_id: file_sha256(e.path) for e in found}
    all_entries = distinct_from_folder(found, out, shas)
    shard_i, shard_n = args.shard
    entries = select_shard(all_entries, shard_i, shard_n)
    claimer = Claimer(out, timeout_s=args.claim_timeout)
    ctx = Context(settings=settings, hand=hand, out=out, fingerprint=fp,
                  result_versions=result_versions, shas=shas, claimer=claimer,
                  started=started_at)
    stats = SweepStats(total=len(entries))
    for e in entries:
        if ctx.done(e):
            stats.already_done += 1
            results_lib.clear_error(out, e.object_id)
    ndev = len(jax.local_devices())

    def note(text):
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    note(f"{len(all_entries)} objects found"
         + (f", shard {shard_i}/{shard_n}: {len(entries)}" if shard_n > 1 else "")
         + f"; {stats.already_done} already done, {len(entries) - stats.already_done} to do; "
         f"{settings.grasps} grasps (best of {settings.optimised}"
         f"{', by their closing in MuJoCo' if screens(settings) else ''}) x "
         f"{settings.config.optim.steps} steps each on {ndev} {jax.default_backend()} device(s)")
    if skipped:
        note("ignored non-mesh files in folders: "
             + ", ".join(f"{k} x{v}" for k, v in sorted(skipped.items())))
    if ndev > 1 and settings.optimised % ndev:
        note(f"note: {settings.optimised} candidates (--grasps x "
             f"--candidates) is not a multiple of the {ndev} devices; "
             "the batch runs on one device")

    run_info = {
        "command": [sys.executable, "-m", "graspd_jax.sweep",
                    *(sys.argv[1:] if argv is None else list(argv))],
        "cwd": os.getcwd(), "started": started, "settings": current,
        "fingerprint": fp, "result_versions": result_versions, "shard": [shard_i, shard_n],
        "host": results_lib.HOST, "pid": os.getpid(), "versions": versions(),
        "devices": _devices(), "platform": platform.platform(),
        "deterministic": {"asked": args.deterministic,
                          "gpu_flags_set": determinism.flags_set(),
                          "xla_flags": os.environ.get("XLA_FLAGS", "")},
        "skipped_files": dict(skipped), "cache": cache_info(),
    }
    run_name = f"runs/{started.replace(':', '')}-{results_lib.HOST}-{os.getpid()}.json"
    results_lib.write_json(out / "run.json", run_info)
    results_lib.write_json(out / run_name, run_info)

    recorder = None
    if args.rerun:
        from graspd_jax import viz

        recorder = viz.Recorder(args.rerun)
    console = Console(total=len(entries), initial=stats.already_done, quiet=quiet)
    traces_before = optimize_lib.TRACE_COUNT
    interrupted = False
    todo = [e for e in entries if not ctx.done(e)]
    clock = StageClock()
    sequential = bool(getattr(args, "sequential", False))
    prefetch = getattr(args, "prefetch", None)
    prefetch = 0 if sequential else (default_prefetch() if prefetch is None else prefetch)
    try:
        run_objects(todo, ctx, console=console, recorder=recorder, stats=stats, clock=clock,
                    prefetch=prefetch, sequential=sequential)
    except KeyboardInterrupt:
        interrupted = True
        console.message("interrupted: finished objects are kept; rerun to resume", error=True)
    finally:
        claimer.close()
        console.close()
        if recorder is not None:
            recorder.close()
    left_out: list[str] = []
    with Claimer(out, timeout_s=args.claim_timeout, folder="claims/_run") as lock:
        lock.wait_for("summary")  # one process at a time: the last one sees every result
        try:
            with clock.timing("summary"):
                for folder in (out, out / results_lib.OBJECTS_DIR,
                               out / results_lib.ERRORS_DIR):
                    results_lib.remove_stale_temporaries(folder)
                table = finalize(out, thresholds=settings.eval_config.as_dict(),
                                 fingerprint=fp, result_versions=result_versions,
                                 left_out=left_out)
        finally:
            lock.release("summary")
    if left_out:
        note(f"left out of the summary: {len(left_out)} file(s), e.g. {left_out[0]}")
    stats.wall_s = time.perf_counter() - t_start
    if settings.eval_config.verify_fraction > 0:
        run_info["mjx_verification"] = verification_totals(out, fp, result_versions)
    run_info.update(
        finished=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        interrupted=interrupted, stats=dataclasses.asdict(stats),
        grasps_per_s=stats.grasps / stats.wall_s if stats.wall_s > 0 else None,
        optimizer_traces=optimize_lib.TRACE_COUNT - traces_before, left_out=left_out,
        cache=cache_info(), stages=clock.report(stats.wall_s),
        pipeline={"sequential": sequential, "prefetch_processes": prefetch})
    results_lib.write_json(out / "run.json", run_info)
    results_lib.write_json(out / run_name, run_info)

    if not quiet:
        objects_in_table = {r["object"] for r in table} - {"overall"}
        shown = table if len(objects_in_table) <= MAX_TABLE_OBJECTS else [
            r for r in table if r["object"] == "overall"]
        print(summary.format_table(shown, settings.eval_config.as_dict()))
        print(f"{stats.succeeded} done, {stats.failed} failed, {stats.already_done} done "
              f"before, {stats.by_others} by other processes; {stats.grasps} grasps in "
              f"{stats.wall_s:.1f} s ({run_info['grasps_per_s'] or 0:.2f} grasps/s); "
              f"results in {out}")
        print(format_stages(run_info["stages"], stats.wall_s))
        if stats.failed:
            print(f"errors: {out / 'errors.jsonl'}")
    if not getattr(args, "no_report", False) and not interrupted:  # pictures never cost results
        try:
            from graspd_jax.report import build_report

            print(f"report: {build_report(out)}", flush=True)
        except Exception as e:
            print(f"warning: no report: {type(e).__name__}: {e}", file=sys.stderr)
    if interrupted:
        return 130
    if stats.failed_run:
        return 3
    if stats.succeeded + stats.already_done + stats.by_others > 0:
        return 0
    if not all_entries:
        print("no mesh files found", file=sys.stderr)
        return 1
    return 0 if not entries else 1


if __name__ == "__main__":
    sys.exit(main())
