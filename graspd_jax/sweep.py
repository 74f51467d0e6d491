"""``python -m graspd_jax.sweep``: grasps for every mesh of a dataset, resumable and sharded.

For every object: load and validate the mesh and build its SDF (cached), optimise
``--grasps`` grasps (one compiled step for the whole sweep: every SDF has the same shape),
evaluate them (analytic metrics and MuJoCo rollouts) and write ``objects/<id>.npz``
atomically. The evaluation of object k runs in a worker thread while object k+1 is optimised.
At the end the per-grasp rows, the summary table and the error list are regenerated from the
per-object files (see :mod:`graspd_jax.results` for the folder layout).

Object ids: the path relative to the folder given on the command line (a file given directly:
its name), without extension, ``/`` replaced by ``__``; ids that would clash (also ignoring
case) get ``-<8 hex of sha256(absolute path)>`` appended.

Seeds: object ``id`` is optimised with the integer seed :func:`object_seed` ``(--seed, id)``,
so its grasps do not depend on which other objects are in the sweep or shard.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import datetime
import hashlib
import importlib.metadata
import json
import os
import platform
import sys
import time
import traceback
import zlib
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspd_jax import results as results_lib

DEFAULT_GRASPS = 32
MAX_TABLE_OBJECTS = 40
"""With more objects than this, only the overall rows of the table are printed."""
_EXCLUDED_FROM_FINGERPRINT = ("num_workers", "backend", "cache_dir")
"""EvalConfig fields that change how fast, not what, is computed."""

EPILOG = """\
examples:
  # grasps for the bundled household objects (what `make run` does)
  python -m graspd_jax.sweep --bundled --out results/bundled --grasps 8 --steps 300

  # a dataset folder (searched recursively), millimetre meshes, no rollouts, a viewer file
  python -m graspd_jax.sweep data/meshes --scale 0.001 --out results/meshes \\
      --no-simulate --rerun results/meshes.rrd

  # job array: task I of N writes into the same DIR; rerun any task to resume it
  python -m graspd_jax.sweep data/meshes --out results/meshes --shard $SLURM_ARRAY_TASK_ID/8

outputs (in --out DIR):
  objects/<id>.npz      every grasp of one object: poses in the mesh file's frame (after
                        --scale), pregrasp/squeeze joints, losses, metrics, settings
  grasps.jsonl/.csv     one row per grasp, same names as in the npz
  summary.json/.csv     the Grasp'D table (top-2 / top-5 grasps per object by loss)
  errors.jsonl          one line per object that could not be done, with the reason
  run.json              settings, versions, devices and command line
  report/index.html     one page: counts, table, plots, pictures of the best grasps
                        (skip with --no-report; redo with python -m graspd_jax.report DIR)

Rerunning the same command skips finished objects and retries failed ones. Folder inputs
contribute files ending in .obj .stl .ply .off .glb (any case); a file named explicitly is
always attempted. Settings file (--config): TOML or YAML with the sections of
graspd_jax.Config (optim, contact, weights, init, object, hand, liu), plus [evaluate]
(graspd_jax.EvalConfig fields) and [sweep] (grasps, seed, scale); flags override it.

environment: GRASPD_JAX_CACHE=DIR keeps SDF grids (default ~/.cache/graspd_jax);
JAX_COMPILATION_CACHE_DIR=DIR keeps compiled steps between runs (JAX's persistent cache).
"""


# ----------------------------------------------------------------------------- discovery


@dataclass(frozen=True)
class ObjectEntry:
    """One mesh of the sweep: its id and its file."""

    object_id: str
    path: Path


def _supported(name: str) -> bool:
    from graspd_jax.objects import SUPPORTED_EXTENSIONS
    from graspd_jax.pointcloud import DISCOVERED_EXTENSIONS

    return Path(name).suffix.lower() in SUPPORTED_EXTENSIONS + DISCOVERED_EXTENSIONS


def _walk(root: Path) -> tuple[list[Path], Counter]:
    """Mesh files under ``root`` (following folder symlinks, each real folder once) and a count
    of the other files by extension."""
    found, skipped = [], Counter()
    seen: set[tuple[int, int]] = set()
    for folder, dirs, files in os.walk(root, followlinks=True):
        try:
            st = os.stat(folder)
        except OSError:
            dirs[:] = []
            continue
        if (st.st_dev, st.st_ino) in seen:  # a folder symlink loop or a second link
            dirs[:] = []
            continue
        seen.add((st.st_dev, st.st_ino))
        if folder != str(root) and os.path.isfile(os.path.join(folder, "views.json")):
            found.append(Path(folder))  # a multi-view depth folder is one object
            dirs[:] = []
            continue
        dirs.sort()
        for name in sorted(files):
            if _supported(name):
                found.append(Path(folder) / name)
            else:
                skipped[Path(name).suffix.lower() or "(none)"] += 1
    return found, skipped


def _base_id(relative: Path) -> str:
    rel = relative.with_suffix("") if relative.suffix else relative
    return "__".join(rel.parts)


def _short_hash(path: Path) -> str:
    return hashlib.sha256(os.path.abspath(path).encode()).hexdigest()[:8]


def discover(inputs: Sequence[str | os.PathLike], *, bundled: bool = False
             ) -> tuple[list[ObjectEntry], Counter]:
    """The sweep's objects, sorted by id.

    Args:
      inputs: mesh files and folders (searched recursively for supported extensions).
      bundled: also add :func:`graspd_jax.assets.bundled_paths`.

    Returns:
      (entries, skipped): the objects, and per extension the number of folder files that are
      not meshes. A file (or anything that is not a folder, e.g. a symlink loop) named in
      ``inputs`` is always an entry; loading reports what is wrong with it.
    """
    pairs: list[tuple[Path, Path]] = []  # (path, path relative to its input)
    skipped: Counter = Counter()
    roots = [Path(p) for p in inputs]
    if bundled:
        from graspd_jax import assets

        roots_bundled = [(p, Path(p.name)) for p in assets.bundled_paths()]
    else:
        roots_bundled = []
    for root in roots:
        if root.is_dir() and not (root / "views.json").is_file():
            files, skip = _walk(root)
            skipped.update(skip)
            pairs.extend((f, f.relative_to(root)) for f in files)
        else:
            pairs.append((root, Path(root.name)))
    pairs.extend(roots_bundled)
    unique: dict[str, tuple[Path, Path]] = {}  # one entry per real file, named by a non-link
    for path, rel in pairs:
        real = os.path.realpath(path)
        if real not in unique or (unique[real][0].is_symlink() and not path.is_symlink()):
            unique[real] = (path, rel)
    items = list(unique.values())
    bases = [_base_id(rel) for _, rel in items]
    counts = Counter(b.lower() for b in bases)
    entries = [ObjectEntry(b if counts[b.lower()] == 1 else f"{b}-{_short_hash(p)}", p)
               for b, (p, _) in zip(bases, items)]
    return sorted(entries, key=lambda e: e.object_id), skipped


def select_shard(entries: Sequence[ObjectEntry], index: int, count: int) -> list[ObjectEntry]:
    """The ``index``-th of every ``count`` entries of the sorted list (0 <= index < count)."""
    return list(entries)[index::count]


def object_seed(sweep_seed: int, object_id: str) -> int:
    """The integer PRNG seed of one object: a function of ``--seed`` and the id only."""
    return (int(sweep_seed) * 1_000_003 + zlib.crc32(object_id.encode())) % (2**31 - 1)


# ------------------------------------------------------------------------------ settings


@dataclass(frozen=True)
class Settings:
    """Everything that determines a sweep's results.

    Attributes:
      config: the optimiser's ``graspd_jax.Config``.
      eval_config: the ``graspd_jax.EvalConfig``.
      grasps: grasps per object. seed: the sweep seed. scale: mesh units → metres.
      hand_path: the hand MJCF (None: the bundled Shadow Hand).
    """

    config: object
    eval_config: object
    grasps: int
    seed: int
    scale: float
    hand_path: str | None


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


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m graspd_jax.sweep",
        description="Synthesise and evaluate Shadow Hand grasps for every mesh in OBJECTS "
                    "(files and folders). Results go to --out DIR; rerun to resume.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("objects", nargs="*", metavar="OBJECTS",
                   help="mesh files (.obj .stl .ply .off .glb) or folders to search recursively")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder (created)")
    p.add_argument("--bundled", action="store_true",
                   help="add the bundled household test objects (sphere, mug, bowl, ...)")
    p.add_argument("--hand", metavar="MJCF", help="hand model (default: bundled Shadow Hand)")
    p.add_argument("--grasps", type=_positive_int, metavar="N",
                   help=f"grasps per object (default {DEFAULT_GRASPS})")
    p.add_argument("--steps", type=_positive_int, metavar="S",
                   help="optimisation steps per grasp (default: the preset's, 400)")
    p.add_argument("--seed", type=int, metavar="K", help="random seed (default 0)")
    p.add_argument("--scale", type=_positive_float, metavar="X",
                   help="factor from mesh file units to metres, e.g. 0.001 for mm (default 1)")
    p.add_argument("--resolution", type=_positive_int, metavar="R",
                   help="SDF grid nodes per axis, the same for every object (default 64)")
    p.add_argument("--preset", choices=("graspd", "liu2020"),
                   help="objective: graspd (Turpin et al. 2022, default) or liu2020 "
                        "(Liu et al. 2020)")
    p.add_argument("--config", metavar="FILE", help="TOML/YAML settings (see below)")
    p.add_argument("--shard", type=_shard, metavar="I/N", default=(0, 1),
                   help="do only the I-th of every N objects (sorted by id), for job arrays")
    p.add_argument("--no-simulate", action="store_true",
                   help="skip the MuJoCo rollouts (sim_* fields are NaN / False)")
    p.add_argument("--rerun", metavar="FILE.rrd",
                   help="write a rerun-sdk recording (open with `rerun FILE.rrd`)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table; errors only")
    p.add_argument("--no-report", action="store_true",
                   help="do not write DIR/report/index.html (graspd_jax.report) at the end")
    return p


def _read_settings_file(path: Path) -> dict:
    from graspd_jax.config import read_settings_file

    try:
        return read_settings_file(path)
    except ValueError as e:  # the caller prefixes the path
        raise ValueError(str(e).removeprefix(f"{path}: ")) from None


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Merges preset, settings file and flags (flags win).

    Raises:
      ValueError: an unreadable settings file or an unknown / mistyped setting.
    """
    from graspd_jax.config import Config
    from graspd_jax.evaluate import EvalConfig

    data: dict = {}
    if args.config:
        path = Path(args.config)
        try:
            data = _read_settings_file(path)
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: {e}") from None
    data = dict(data)
    eval_section = data.pop("evaluate", {}) or {}
    sweep_section = data.pop("sweep", {}) or {}
    where = f"{args.config}: " if args.config else ""
    base = Config.preset_named(args.preset) if args.preset else None
    try:
        config = Config.from_dict(data, base)
        eval_config = dataclasses.replace(EvalConfig(), **eval_section)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}{e}") from None
    unknown = set(sweep_section) - {"grasps", "seed", "scale", "hand"}
    if unknown:
        raise ValueError(f"{where}unknown [sweep] settings {sorted(unknown)}")
    optim, obj = {}, {}
    if args.steps is not None:
        optim["steps"] = args.steps
    if args.resolution is not None:
        obj["resolution"] = args.resolution
    config = config.replace(optim=optim, object=obj)
    if args.no_simulate:
        eval_config = dataclasses.replace(eval_config, simulate=False)
    grasps = args.grasps or int(sweep_section.get("grasps", DEFAULT_GRASPS))
    seed = args.seed if args.seed is not None else int(sweep_section.get("seed", 0))
    scale = args.scale or float(sweep_section.get("scale", 1.0))
    hand = args.hand or sweep_section.get("hand")
    if grasps < 1 or not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"{where}grasps must be >= 1 and scale > 0")
    return Settings(config=config, eval_config=eval_config, grasps=grasps, seed=seed,
                    scale=scale, hand_path=hand)


def settings_dict(settings: Settings, hand) -> dict:
    """JSON-ready settings: optimiser config, evaluation config, sweep parameters."""
    return {
        "optimizer": settings.config.to_dict(),
        "evaluate": settings.eval_config.as_dict(),
        "sweep": {"grasps": settings.grasps, "seed": settings.seed, "scale": settings.scale,
                  "hand_path": str(hand.path), "hand_sha256": hand.sha256},
    }


def fingerprint(settings: Settings, hand) -> str:
    """Hash of the settings that determine the results (not of speed-only settings)."""
    d = settings_dict(settings, hand)
    d["evaluate"] = {k: v for k, v in d["evaluate"].items()
                     if k not in _EXCLUDED_FROM_FINGERPRINT}
    d["sweep"].pop("hand_path")
    d["schema_version"] = results_lib.SCHEMA_VERSION
    text = json.dumps(results_lib.json_safe(d), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def versions() -> dict:
    """Versions of the packages a result depends on."""
    out = {"python": platform.python_version()}
    for name in ("graspd_jax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "trimesh",
                 "libigl", "coacd", "rerun-sdk"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    import graspd_jax

    out["graspd_jax"] = graspd_jax.__version__
    return out


# ------------------------------------------------------------------------------- running


@dataclass
class SweepStats:
    """What a sweep did (filled in as it goes)."""

    total: int = 0  # objects in this shard
    already_done: int = 0
    succeeded: int = 0
    failed: int = 0
    grasps: int = 0  # grasps optimised and evaluated by this run
    optimize_s: float = 0.0
    evaluate_s: float = 0.0
    first_object_s: float | None = None  # optimisation wall time of the first object (compile)
    wall_s: float = 0.0


def _error_record(entry: ObjectEntry, stage: str, exc: BaseException) -> dict:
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


class _Console:
    """Progress bar (tqdm) and messages; silent but for errors when quiet."""

    def __init__(self, total: int, initial: int, quiet: bool):
        from tqdm import tqdm

        self.quiet = quiet
        self.bar = tqdm(total=total, initial=initial, unit="obj", disable=quiet,
                        dynamic_ncols=True, desc="objects", file=sys.stderr)
        self.start = time.perf_counter()
        self.grasps = 0
        self.current = ""

    def message(self, text: str, error: bool = False) -> None:
        if self.quiet and not error:
            return
        if self.bar.disable:
            print(text, file=sys.stderr, flush=True)
        else:
            self.bar.write(text, file=sys.stderr)

    def _postfix(self) -> None:
        rate = self.grasps / max(time.perf_counter() - self.start, 1e-9)
        self.bar.set_postfix_str(f"{rate:.2f} grasps/s {self.current}".rstrip())

    def step(self, object_id: str, steps_done: int, steps: int) -> None:
        self.current = f"| {object_id} step {steps_done}/{steps}"
        self._postfix()

    def object_done(self, grasps: int) -> None:
        self.grasps += grasps
        self.bar.update(1)
        self._postfix()

    def close(self) -> None:
        self.current = ""
        self._postfix()
        self.bar.close()


def _optimize_one(hand, obj, entry, settings, console, recorder):
    """Optimises one object (main thread). Returns (grasps, wall time, history or None)."""
    from graspd_jax.optimizer import optimize

    steps = settings.config.optim.steps
    history = recorder.history() if recorder is not None else None

    def on_chunk(steps_done, params, losses):
        console.step(entry.object_id, steps_done, steps)
        if history is not None:
            history.on_chunk(steps_done, params, losses)

    t0 = time.perf_counter()
    grasps = optimize(hand, obj, key=object_seed(settings.seed, entry.object_id),
                      num_grasps=settings.grasps, config=settings.config, on_chunk=on_chunk)
    return grasps, time.perf_counter() - t0, history


def _evaluate_and_write(hand, obj, entry, grasps, opt_s, settings, out, fp, config_json):
    """Evaluates one object's grasps and writes its npz (worker thread). Returns eval time."""
    from graspd_jax.evaluate import evaluate

    t0 = time.perf_counter()
    truth = getattr(obj, "ground_truth", None)  # sensed objects: score on the true mesh
    metrics = evaluate(hand, obj if truth is None else truth, grasps,
                       config=settings.eval_config)
    eval_s = time.perf_counter() - t0
    arrays = results_lib.pack_object(
        object_id=entry.object_id, mesh=obj.mesh, grasps=grasps, metrics=metrics,
        seed=object_seed(settings.seed, entry.object_id), sweep_seed=settings.seed,
        hand_path=hand.path, hand_sha256=hand.sha256, config=config_json, fingerprint=fp,
        optimize_s=opt_s, evaluate_s=eval_s)
    results_lib.write_npz(results_lib.object_path(out, entry.object_id), arrays)
    results_lib.clear_error(out, entry.object_id)
    return eval_s


def run_objects(entries: Sequence[ObjectEntry], settings: Settings, hand, out: Path, *,
                console: _Console, recorder=None, stats: SweepStats) -> None:
    """Loads, optimises, evaluates and writes every entry (the evaluation of object k
    overlaps the loading and optimisation of object k+1)."""
    from graspd_jax.objects import load_object

    fp = fingerprint(settings, hand)
    config_json = settings_dict(settings, hand)
    cfg = settings.config

    def load(entry):
        try:
            return load_object(entry.path, settings.scale, resolution=cfg.object.resolution,
                               num_surface=cfg.object.num_surface), None
        except Exception as e:  # every failure of one object is recorded, the sweep goes on
            return None, _error_record(entry, "load", e)

    def fail(record):
        results_lib.write_error(out, record)
        console.message(f"error: {record['reason']}", error=True)
        stats.failed += 1
        console.object_done(0)

    def collect(pending):
        entry, n, future = pending
        try:
            stats.evaluate_s += future.result()
        except Exception as e:
            fail(_error_record(entry, "evaluate", e))
            return
        stats.succeeded += 1
        stats.grasps += n
        console.object_done(n)

    with cf.ThreadPoolExecutor(1, thread_name_prefix="load") as loader, \
            cf.ThreadPoolExecutor(1, thread_name_prefix="evaluate") as evaluator:
        pending = None
        next_load = loader.submit(load, entries[0]) if entries else None
        try:
            for k, entry in enumerate(entries):
                obj, err = next_load.result()
                next_load = loader.submit(load, entries[k + 1]) if k + 1 < len(entries) else None
                if err is not None:
                    fail(err)
                    continue
                try:
                    grasps, opt_s, history = _optimize_one(hand, obj, entry, settings, console,
                                                           recorder)
                except Exception as e:
                    fail(_error_record(entry, "optimize", e))
                    continue
                if recorder is not None:
                    try:
                        recorder.log_object(entry.object_id, hand, obj, grasps, history,
                                            config=cfg, eval_config=settings.eval_config)
                    except Exception as e:  # a recording problem never costs the results
                        console.message(f"warning: {entry.object_id}: not recorded: "
                                        f"{type(e).__name__}: {e}", error=True)
                stats.optimize_s += opt_s
                if stats.first_object_s is None:
                    stats.first_object_s = opt_s
                if pending is not None:
                    collect(pending)
                pending = (entry, len(grasps), evaluator.submit(
                    _evaluate_and_write, hand, obj, entry, grasps, opt_s, settings, out, fp,
                    config_json))
            if pending is not None:
                collect(pending)
                pending = None
        except BaseException:
            if next_load is not None:
                next_load.cancel()
            if pending is not None:  # keep what the worker finishes; a second ^C abandons it
                pending[2].cancel()
            raise


def metrics_from_result(result):
    """The ``graspd_jax.evaluate.Metrics`` stored in an ObjectResult."""
    from graspd_jax.evaluate import Metrics

    return Metrics(**{f: np.asarray(result[f]) for f in results_lib.METRIC_FIELDS},
                   thresholds=result.thresholds)


def finalize(out: str | os.PathLike, thresholds: dict | None = None) -> list[dict]:
    """Regenerates grasps.jsonl/csv, summary.json/csv and errors.jsonl from ``out``'s
    per-object files (all of them, whichever run or shard made them).

    Returns:
      the summary rows (``graspd_jax.evaluate.summary.summary_rows``).
    """
    from graspd_jax.evaluate import summary

    out = Path(out)
    rows, per_object = [], {}
    for r in results_lib.iter_results(out):
        rows.extend(r.rows())
        per_object[r.object_id] = (metrics_from_result(r), np.asarray(r["loss"]))
        if thresholds is None:
            thresholds = r.thresholds
    results_lib.write_text(out / "grasps.jsonl", results_lib.to_jsonl(rows))
    results_lib.write_text(out / "grasps.csv", results_lib.to_csv(rows))
    table = summary.summary_rows(per_object)
    summary.save_summary(table, out / "summary", thresholds=thresholds)
    errors = [{k: v for k, v in e.items() if k != "traceback"}
              for e in results_lib.read_errors(out)]
    results_lib.write_text(out / "errors.jsonl", results_lib.to_jsonl(errors))
    return table


def _devices() -> list[str]:
    import jax

    return [f"{d.platform}:{d.id} {d.device_kind}" for d in jax.devices()]


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the sweep. Returns the exit code: 0 when at least one object is done (now or
    before), 1 when nothing could be done, 2 for bad arguments."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.objects and not args.bundled:
        parser.error("give mesh files or folders, or --bundled")
    try:
        settings = settings_from_args(args)
    except ValueError as e:
        parser.error(str(e))
    from graspd_jax.hand import load_hand

    try:
        hand = load_hand(settings.hand_path, num_points=settings.config.hand.num_points,
                         seed=settings.config.hand.point_seed)
    except Exception as e:
        parser.error(f"--hand {settings.hand_path}: {type(e).__name__}: {e}")
    return run(args, settings, hand, argv)


def run(args: argparse.Namespace, settings: Settings, hand, argv: Sequence[str] | None) -> int:
    """The sweep proper, after argument checking (see :func:`main`)."""
    import jax

    from graspd_jax import optimizer as optimize_lib
    from graspd_jax.evaluate import summary

    t_start = time.perf_counter()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    out = Path(args.out)
    (out / results_lib.OBJECTS_DIR).mkdir(parents=True, exist_ok=True)
    for folder in (out, out / results_lib.OBJECTS_DIR, out / results_lib.ERRORS_DIR):
        results_lib.remove_stale_temporaries(folder)

    all_entries, skipped = discover(args.objects, bundled=args.bundled)
    shard_i, shard_n = args.shard
    entries = select_shard(all_entries, shard_i, shard_n)
    fp = fingerprint(settings, hand)
    todo = []
    stats = SweepStats(total=len(entries))
    for e in entries:
        if results_lib.is_done(out, e.object_id, fp):
            stats.already_done += 1
            results_lib.clear_error(out, e.object_id)
        else:
            todo.append(e)
    ndev = len(jax.local_devices())
    quiet = args.quiet

    def note(text):
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    note(f"{len(all_entries)} objects found"
         + (f", shard {shard_i}/{shard_n}: {len(entries)}" if shard_n > 1 else "")
         + f"; {stats.already_done} already done, {len(todo)} to do; "
         f"{settings.grasps} grasps x {settings.config.optim.steps} steps each on "
         f"{ndev} {jax.default_backend()} device(s)")
    if skipped:
        note("ignored non-mesh files in folders: "
             + ", ".join(f"{k} x{v}" for k, v in sorted(skipped.items())))
    if ndev > 1 and settings.grasps % ndev:
        note(f"note: --grasps {settings.grasps} is not a multiple of the {ndev} devices; "
             "the batch runs on one device")

    run_info = {
        "command": [sys.executable, "-m", "graspd_jax.sweep",
                    *(sys.argv[1:] if argv is None else list(argv))],
        "cwd": os.getcwd(), "started": started, "settings": settings_dict(settings, hand),
        "fingerprint": fp, "shard": [shard_i, shard_n], "versions": versions(),
        "devices": _devices(), "platform": platform.platform(),
        "skipped_files": dict(skipped),
    }
    results_lib.write_json(out / "run.json", run_info)

    recorder = None
    if args.rerun:
        from graspd_jax import viz

        recorder = viz.Recorder(args.rerun)
    console = _Console(total=len(entries), initial=stats.already_done, quiet=quiet)
    traces_before = optimize_lib.TRACE_COUNT
    interrupted = False
    try:
        run_objects(todo, settings, hand, out, console=console, recorder=recorder, stats=stats)
    except KeyboardInterrupt:
        interrupted = True
        console.message("interrupted: finished objects are kept; rerun to resume", error=True)
    finally:
        console.close()
        if recorder is not None:
            recorder.close()
    table = finalize(out, thresholds=settings.eval_config.as_dict())
    stats.wall_s = time.perf_counter() - t_start
    run_info.update(
        finished=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        interrupted=interrupted, stats=dataclasses.asdict(stats),
        grasps_per_s=stats.grasps / stats.wall_s if stats.wall_s > 0 else None,
        optimizer_traces=optimize_lib.TRACE_COUNT - traces_before)
    results_lib.write_json(out / "run.json", run_info)

    if not quiet:
        objects_in_table = {r["object"] for r in table} - {"overall"}
        shown = table if len(objects_in_table) <= MAX_TABLE_OBJECTS else [
            r for r in table if r["object"] == "overall"]
        print(summary.format_table(shown, settings.eval_config.as_dict()))
        print(f"{stats.succeeded} done, {stats.failed} failed, {stats.already_done} done "
              f"before; {stats.grasps} grasps in {stats.wall_s:.1f} s "
              f"({run_info['grasps_per_s'] or 0:.2f} grasps/s); results in {out}")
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
    if stats.succeeded + stats.already_done > 0:
        return 0
    if not all_entries:
        print("no mesh files found", file=sys.stderr)
        return 1
    return 0 if not entries else 1


if __name__ == "__main__":
    sys.exit(main())
