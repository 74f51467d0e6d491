"""``python -m graspd_jax.sweep``: grasps for every mesh of a dataset, resumable and sharded.

Every setting is checked before any work (:func:`settings_from_args`, :func:`check_hand`): a
bad one stops the sweep with one line naming the file (and line, for syntax errors) and the
field. For every object: claim it (:mod:`graspd_jax.claims`: any number of processes may share
one ``--out``), load and validate the mesh and build its SDF (cached), optimise ``--grasps``
grasps in batches that fit the memory (:mod:`graspd_jax.batching`; one compiled step for the
whole sweep: every SDF has the same shape), evaluate them (analytic metrics and MuJoCo
rollouts) and write ``objects/<id>.npz`` atomically. The evaluation of object k runs in a
worker thread while object k+1 is optimised. At the end the per-grasp rows, the summary table
and the error list are regenerated from the per-object files made with this run's settings
and package versions (see :mod:`graspd_jax.results` for the folder layout), by one process at
a time; the last process to finish writes the complete summary.

Object ids: the path relative to the folder given on the command line (a file given directly:
its name), without extension, ``/`` replaced by ``__``; ids that would clash (also ignoring
case) get ``-<8 hex of sha256(absolute path)>`` appended, and so does an id whose result in
``--out`` is of another file with other content. With ``--size D1,D2`` every mesh is swept
once per size and its id gets ``@<D>`` (e.g. ``mug@0.16``).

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
DEFAULT_CANDIDATES = 4
"""Candidates optimised per grasp kept: on held-out grasps the best quarter by the score held
about twice as often as all of them (benchmarks/results/candidates.md)."""
MAX_TABLE_OBJECTS = 40
"""With more objects than this, only the overall rows of the table are printed."""
_EXCLUDED_FROM_FINGERPRINT = ("num_workers", "backend", "cache_dir", "mjx_batch",
                              "verify_fraction", "verify_seed")
"""EvalConfig fields that change how fast, not what, is computed (the MJX verification
re-simulates a subset in MuJoCo C and records the agreement beside the results)."""

EPILOG = """\
examples:
  # grasps for the bundled household objects (what `make run` does)
  python -m graspd_jax.sweep --bundled --out results/bundled --grasps 8 --steps 300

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
  summary.json/.csv     the Grasp'D table (top-2 / top-5 grasps per object by predicted success)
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
(graspd_jax.EvalConfig fields) and [sweep] (grasps, candidates, seed, scale, hand, size);
flags override it.

environment: GRASPD_JAX_CACHE=DIR keeps SDF grids (default ~/.cache/graspd_jax);
JAX_COMPILATION_CACHE_DIR=DIR keeps compiled steps between runs (JAX's persistent cache).
"""


# ----------------------------------------------------------------------------- discovery


@dataclass(frozen=True)
class ObjectEntry:
    """One (mesh, size) of the sweep: its id, its file, and the requested size.

    Attributes:
      object_id: unique id (``<base>`` or ``<base>@<size>``).
      path: the mesh file.
      size: bounding-box diagonal to rescale the mesh to, m (None: ``--scale`` applies).
    """

    object_id: str
    path: Path
    size: float | None = None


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


def size_suffix(size: float | None) -> str:
    """``"@0.16"`` for a size of 0.16 m, ``""`` for None."""
    return "" if size is None else f"@{size:g}"


def discover(inputs: Sequence[str | os.PathLike], *, bundled: bool = False,
             sizes: Sequence[float] = ()) -> tuple[list[ObjectEntry], Counter]:
    """The sweep's objects, sorted by id.

    Args:
      inputs: mesh files and folders (searched recursively for supported extensions).
      bundled: also add :func:`graspd_jax.assets.bundled_paths`.
      sizes: bounding-box diagonals (m); each mesh becomes one entry per size, with id
        ``<base>@<size>``. Empty: one entry per mesh, at ``--scale``.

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
    entries = []
    for b, (p, _) in zip(bases, items):
        base = b if counts[b.lower()] == 1 else f"{b}-{_short_hash(p)}"
        for size in (sizes or (None,)):
            entries.append(ObjectEntry(base + size_suffix(size), p, size))
    return sorted(entries, key=lambda e: e.object_id), skipped


def file_sha256(path: str | os.PathLike) -> str | None:
    """sha256 of a file's bytes, or of a folder's files (a depth folder: each file's path
    relative to the folder and its bytes, in sorted order); None when it cannot be read
    (loading reports why)."""
    h = hashlib.sha256()
    path = Path(path)
    try:
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for file in files:
            if file != path:
                h.update(f"{file.relative_to(path).as_posix()}\0".encode())
            with open(file, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def distinct_from_folder(entries: Sequence[ObjectEntry], out: str | os.PathLike,
                         shas: dict[str, str | None]) -> list[ObjectEntry]:
    """Entries whose id is taken in ``out`` by a result of *another file with other content*
    (e.g. ``mug.obj`` of another dataset folder) get ``-<8 hex of the path hash>`` before the
    size suffix, so both results stay. The same file with new content keeps its id (it is
    redone); other content at the same path is the same object.

    Args:
      entries: from :func:`discover`.
      out: the results folder.
      shas: object id -> :func:`file_sha256` of the entry's file.
    """
    fixed = []
    for e in entries:
        rec = results_lib.read_record(results_lib.object_path(out, e.object_id))
        if (rec is not None and shas.get(e.object_id) is not None
                and rec["mesh_sha256"] != shas[e.object_id]
                and os.path.realpath(rec["object_path"]) != os.path.realpath(e.path)):
            base = e.object_id[: len(e.object_id) - len(size_suffix(e.size))]
            new_id = f"{base}-{_short_hash(e.path)}{size_suffix(e.size)}"
            shas[new_id] = shas[e.object_id]
            e = dataclasses.replace(e, object_id=new_id)
        fixed.append(e)
    return sorted(fixed, key=lambda e: e.object_id)


def select_shard(entries: Sequence[ObjectEntry], index: int, count: int) -> list[ObjectEntry]:
    """The ``index``-th of every ``count`` entries of the sorted list (0 <= index < count)."""
    return list(entries)[index::count]


def object_seed(sweep_seed: int, object_id: str) -> int:
    """The integer PRNG seed of one object: a function of ``--seed`` and the id only."""
    return (int(sweep_seed) * 1_000_003 + zlib.crc32(object_id.encode())) % (2**31 - 1)


# ------------------------------------------------------------------------------ settings


@dataclass(frozen=True)
class SweepOptions:
    """The ``[sweep]`` section of a settings file (types checked field by field).

    Attributes:
      grasps: grasps per object. seed: sweep seed. scale: mesh file units -> metres.
      hand: hand MJCF (None: the bundled Shadow Hand). size: bounding-box diagonals, m.
      candidates: k; k * grasps are optimised per object and the grasps with the highest
        predicted-success score kept (`graspd_jax.optimize(candidates=)`).
    """

    grasps: int = DEFAULT_GRASPS
    candidates: int = DEFAULT_CANDIDATES
    seed: int = 0
    scale: float = 1.0
    hand: str | None = None
    size: tuple[float, ...] = ()


SWEEP_RULES = {"grasps": (1, None, True), "candidates": (1, None, True),
               "scale": (0.0, None, False)}


@dataclass(frozen=True)
class Settings:
    """Everything that determines a sweep's results.

    Attributes:
      config: the optimiser's ``graspd_jax.Config``.
      eval_config: the ``graspd_jax.EvalConfig``.
      grasps: grasps per object. seed: the sweep seed. scale: mesh units → metres.
      hand_path: the hand MJCF (None: the bundled Shadow Hand).
      sizes: bounding-box diagonals each mesh is swept at, m (empty: at ``scale`` only).
      candidates: grasps optimised per grasp kept (the best by predicted success).
    """

    config: object
    eval_config: object
    grasps: int
    seed: int
    scale: float
    hand_path: str | None
    sizes: tuple[float, ...] = ()
    candidates: int = 1

    @property
    def optimised(self) -> int:
        """Grasps optimised per object: grasps x candidates."""
        return self.grasps * self.candidates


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
    p.add_argument("--steps", type=_positive_int, metavar="S",
                   help="optimisation steps per grasp (default: the preset's, 400)")
    p.add_argument("--seed", type=int, metavar="K", help="random seed (default 0)")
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
                   help="skip the MuJoCo rollouts (sim_* fields are NaN / False)")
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
    return p


def claims_default_timeout() -> float:
    from graspd_jax.claims import DEFAULT_TIMEOUT_S

    return DEFAULT_TIMEOUT_S


class SettingsError(ValueError):
    """A setting that cannot be used; the message is one line naming where and which."""


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Merges preset, settings file and flags (flags win), and validates the result.

    Raises:
      SettingsError: one line: ``"<file>[:line]: [section] field must be ..., got ..."`` for
        the settings file, ``"command line: ..."`` for a flag.
    """
    from graspd_jax.config import (
        Config,
        check_dataclass,
        merge_dataclass,
        read_settings_file,
        validate_eval_config,
    )
    from graspd_jax.evaluate import EvalConfig

    data: dict = {}
    where = f"{args.config}: " if args.config else ""
    if args.config:
        try:
            data = read_settings_file(Path(args.config))  # "<path>[:line]: reason"
        except ValueError as e:
            raise SettingsError(str(e)) from None
    data = dict(data)
    eval_section = data.pop("evaluate", None) or {}
    sweep_section = data.pop("sweep", None) or {}
    base = Config.preset_named(args.preset) if args.preset else None
    try:
        for name, section in (("evaluate", eval_section), ("sweep", sweep_section)):
            if not isinstance(section, dict):
                raise ValueError(f"[{name}] must be a section (table)")
        config = Config.from_dict(data, base).validate()
        eval_config = validate_eval_config(merge_dataclass(EvalConfig(), eval_section,
                                                           "evaluate"))
        options = merge_dataclass(SweepOptions(), sweep_section, "sweep")
        check_dataclass(options, "sweep", SWEEP_RULES)
        if any(not v > 0 for v in options.size):
            raise ValueError(f"[sweep] size must be positive diagonals, got {list(options.size)}")
    except (TypeError, ValueError) as e:
        raise SettingsError(f"{where}{e}") from None
    optim, obj = {}, {}
    if args.steps is not None:
        optim["steps"] = args.steps
    if args.max_batch is not None:
        optim["max_batch"] = args.max_batch
    if args.resolution is not None:
        obj["resolution"] = args.resolution
    try:
        config = config.replace(optim=optim, object=obj).validate()
    except ValueError as e:
        raise SettingsError(f"command line: {e}") from None
    if args.no_simulate:
        eval_config = dataclasses.replace(eval_config, simulate=False)
    try:
        if getattr(args, "simulator", None):
            eval_config = dataclasses.replace(eval_config, simulator=args.simulator)
        if getattr(args, "verify_fraction", None) is not None:
            eval_config = validate_eval_config(dataclasses.replace(
                eval_config, verify_fraction=args.verify_fraction))
    except ValueError as e:
        raise SettingsError(f"command line: {e}") from None
    return Settings(config=config, eval_config=eval_config,
                    grasps=args.grasps or options.grasps,
                    seed=args.seed if args.seed is not None else options.seed,
                    scale=args.scale or options.scale, hand_path=args.hand or options.hand,
                    sizes=tuple(args.size or options.size),
                    candidates=args.candidates or options.candidates)


def check_hand(hand, config) -> str | None:
    """Checks that the hand fits the objective: finger joints, and the bodies its grasp points
    name when a term uses them (``weights.guide`` or ``weights.q1`` > 0). A hand without grasp
    points cannot have ``q1``; its ``guide`` term is skipped (the returned note says so).

    Returns:
      None, or a one-line note for the log.

    Raises:
      SettingsError: one line naming the MJCF.
    """
    if hand.num_joints < 1:
        raise SettingsError(f"{hand.path}: the hand has no finger joints (hinges after the "
                            "free joint)")
    w = config.weights
    from graspd_jax.objectives import liu2020 as liu_losses

    if not liu_losses.has_grasp_points(hand):
        if w.q1 > 0:
            raise SettingsError(f"{hand.path}: [weights] q1 = {w.q1:g} needs grasp points and "
                                "the hand has none (hand.toml [grasp_points] file); set q1 = 0")
        if w.guide > 0:
            return (f"{hand.path}: no grasp points (hand.toml [grasp_points]): the guide term "
                    f"(weight {w.guide:g}) is skipped")
        return None
    if w.guide > 0 or w.q1 > 0:
        try:
            liu_losses.load_grasp_points(hand)
        except ValueError as e:
            raise SettingsError(f"{e} (grasp points are used by [weights] guide = {w.guide:g}"
                                f" and q1 = {w.q1:g}; set both to 0 for this hand)") from None
    return None


def verification_totals(out: Path, fp: str | None = None,
                        result_versions: dict | None = None) -> dict:
    """Totals of the objects' ``sim_verification`` (``EvalConfig.verify_fraction``: MJX
    outcomes of a random subset re-simulated in MuJoCo C): grasps, agreeing success flags,
    the confusion counts, agreement, per-direction max displacement difference, and the
    (object, grasp) pairs that disagree."""
    keys = ("grasps", "success_agree", "both_success", "reference_only", "test_only",
            "both_fail")
    tot = dict.fromkeys(keys, 0)
    diff_max: list = [None] * 6
    disagree, objects_seen = [], 0
    for r in results_lib.iter_results(out, fp, result_versions):
        v = r.thresholds.get("sim_verification")
        if not v:
            continue
        objects_seen += 1
        for k in keys:
            tot[k] += int(v.get(k, 0))
        for i, d in enumerate(v.get("displacement_diff_cm_max") or []):
            if d is not None:
                diff_max[i] = d if diff_max[i] is None else max(diff_max[i], d)
        idx = v.get("indices", [])
        disagree += [[r.object_id, int(idx[j])] for j in v.get("disagree", [])]
    return {**tot, "objects": objects_seen,
            "success_agreement": tot["success_agree"] / tot["grasps"] if tot["grasps"]
            else None, "displacement_diff_cm_max": diff_max, "disagree": disagree,
            "reference": "mujoco (C)", "tested": "mjx"}


def settings_dict(settings: Settings, hand) -> dict:
    """JSON-ready settings: optimiser config, evaluation config, sweep parameters."""
    return {
        "optimizer": settings.config.to_dict(),
        "evaluate": settings.eval_config.as_dict(),
        "sweep": {"grasps": settings.grasps, "candidates": settings.candidates,
                  "seed": settings.seed, "scale": settings.scale,
                  "sizes": list(settings.sizes),
                  "hand_path": str(hand.path), "hand_sha256": hand.sha256},
    }


def fingerprint(settings: Settings, hand) -> str:
    """Hash of the settings that determine the results (not of speed-only settings such as
    ``optim.max_batch`` or the rollout workers, nor of the ``--size`` list: each object's size
    is part of its own record)."""
    d = settings_dict(settings, hand)
    d["evaluate"] = {k: v for k, v in d["evaluate"].items()
                     if k not in _EXCLUDED_FROM_FINGERPRINT}
    d["optimizer"]["optim"].pop("max_batch", None)
    d["sweep"].pop("hand_path")
    d["sweep"].pop("sizes")
    if settings.sizes:
        d["sweep"].pop("scale")
    d["schema_version"] = results_lib.SCHEMA_VERSION
    text = json.dumps(results_lib.json_safe(d), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


RESULT_PACKAGES = ("graspd_jax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "scipy",
                   "trimesh", "libigl", "coacd", "clarabel")
"""Packages whose versions are part of a result's identity (a result made with other versions
is not resumed)."""


def versions(packages: Sequence[str] | None = None) -> dict:
    """Versions of the packages a result depends on (default: those and python, rerun-sdk)."""
    names = packages or (*RESULT_PACKAGES, "rerun-sdk")
    out = {} if packages else {"python": platform.python_version()}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    if "graspd_jax" in names:
        import graspd_jax

        out["graspd_jax"] = graspd_jax.__version__
    return out


def _flat(d, prefix=""):
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def _differences(old: dict, new: dict, limit: int = 3) -> str:
    """``"optim.steps 4 -> 5, ..."``: the first keys whose values differ."""
    a, b = _flat(results_lib.json_safe(old)), _flat(results_lib.json_safe(new))
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    text = ", ".join(f"{k} {a.get(k)!r} -> {b.get(k)!r}" for k in keys[:limit])
    return text + (f" (+{len(keys) - limit} more)" if len(keys) > limit else "")


def check_folder(out: Path, fp: str, result_versions: dict, current: dict) -> tuple[int, str]:
    """Results in ``out`` made with other settings or package versions.

    Returns:
      (count, description of the first one's differences; "" when count is 0).
    """
    count, first = 0, ""
    for path, rec in results_lib.iter_records(out):
        if rec is None:
            try:
                with np.load(path, allow_pickle=False) as z:
                    schema = int(z["schema_version"]) if "schema_version" in z.files else None
            except Exception:  # unreadable: it is simply redone
                continue
            if schema == results_lib.SCHEMA_VERSION:
                continue
            count += 1
            first = first or (f"{path}: results schema {schema}, this graspd_jax writes "
                              f"{results_lib.SCHEMA_VERSION}")
            continue
        if results_lib.same_run(rec, fp, result_versions):
            continue
        count += 1
        if not first:
            old_versions = json.loads(rec["versions_json"])
            diff = (_differences(json.loads(rec["config_json"]), current)
                    if rec["fingerprint"] != fp else _differences(old_versions,
                                                                  result_versions))
            first = f"{path}: {diff or 'other settings'}"
    return count, first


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


# ------------------------------------------------------------------------------- running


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

    def step(self, text: str) -> None:
        self.current = f"| {text}"
        self._postfix()

    def object_done(self, grasps: int) -> None:
        self.grasps += grasps
        self.bar.update(1)
        self._postfix()

    def close(self) -> None:
        self.current = ""
        self._postfix()
        self.bar.close()


def _optimize_one(hand, obj, entry, settings, console, recorder, stats):
    """Optimises one object (main thread). Returns (grasps, wall time, history or None)."""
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
    grasps = batching.optimize_in_batches(
        hand, obj, key=object_seed(settings.seed, entry.object_id), num_grasps=settings.grasps,
        config=settings.config, plan=plan, on_chunk=on_chunk, candidates=settings.candidates)
    return grasps, time.perf_counter() - t0, history


class AllInvalidError(RuntimeError):
    """Every grasp of an object is non-finite: the object failed."""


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


def load_entry(entry: ObjectEntry, settings: Settings):
    """The entry's GraspObject: at ``settings.scale``, or rescaled so that its bounding-box
    diagonal is ``entry.size`` (scale = size / diagonal in file units).

    When ``graspd_jax.objects.load_object`` gains ``size=``, replace the rescale below by
    ``load_object(entry.path, size=entry.size, ...)``: nothing else depends on how it is done.
    """
    from graspd_jax.objects import load_object

    cfg = settings.config
    scale = settings.scale
    if entry.size is not None:
        diagonal = _raw_diagonal(entry.path)
        if diagonal is not None:
            scale = entry.size / diagonal
    return load_object(entry.path, scale, resolution=cfg.object.resolution,
                       num_surface=cfg.object.num_surface)


def _evaluate_and_write(hand, obj, entry, grasps, opt_s, settings, out, fp, config_json,
                        result_versions, mesh_sha, claimer):
    """Evaluates one object's grasps and writes its npz (worker thread). Returns eval time, or
    None when the claim was taken over meanwhile (the new owner writes the result)."""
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
        versions=result_versions, mesh_sha256=mesh_sha, size=entry.size,
        optimize_s=opt_s, evaluate_s=eval_s)
    arrays["written_by"] = np.asarray(f"{results_lib.HOST}:{os.getpid()}")
    if not claimer.owns(entry.object_id):
        return None
    results_lib.write_npz(results_lib.object_path(out, entry.object_id), arrays)
    results_lib.clear_error(out, entry.object_id)
    return eval_s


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

    def take(self, block: bool, console: _Console | None = None) -> ObjectEntry | None:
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


def run_objects(entries: Sequence[ObjectEntry], ctx: Context, *, console: _Console,
                recorder=None, stats: SweepStats, poll_s: float = 1.0) -> None:
    """Claims, loads, optimises, evaluates and writes every entry not done (the evaluation of
    object k overlaps the loading and optimisation of object k+1); then waits for the objects
    other processes hold, taking over those whose claims go stale."""
    settings, hand, out = ctx.settings, ctx.hand, ctx.out
    config_json = settings_dict(settings, hand)
    cfg = settings.config
    queue = _Queue(entries, ctx, stats, poll_s)

    def load(entry):
        try:
            return load_entry(entry, settings), None
        except Exception as e:  # every failure of one object is recorded, the sweep goes on
            return None, _error_record(entry, "load", e)

    def fail(entry, record):
        results_lib.write_error(out, record)
        ctx.claimer.release(entry.object_id)
        console.message(f"error: {record['reason']}", error=True)
        stats.failed += 1
        stats.failed_run += record["stage"] != "load"
        console.object_done(0)

    def collect(pending):
        entry, n, future = pending
        try:
            eval_s = future.result()
        except Exception as e:
            fail(entry, _error_record(entry, "evaluate", e))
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

    with cf.ThreadPoolExecutor(1, thread_name_prefix="load") as loader, \
            cf.ThreadPoolExecutor(1, thread_name_prefix="evaluate") as evaluator:
        pending = None
        entry = queue.take(block=True, console=console)
        next_load = loader.submit(load, entry) if entry is not None else None
        try:
            while entry is not None:
                obj, err = next_load.result()
                following = queue.take(block=False, console=console)
                next_load = loader.submit(load, following) if following is not None else None
                if err is not None:
                    fail(entry, err)
                else:
                    try:
                        grasps, opt_s, history = _optimize_one(hand, obj, entry, settings,
                                                               console, recorder, stats)
                        if not np.any(grasps.valid):
                            raise AllInvalidError(
                                f"all {len(grasps)} grasps are invalid (non-finite loss or "
                                "gradient): check the learning rates and loss weights")
                    except Exception as e:
                        fail(entry, _error_record(entry, "optimize", e))
                        grasps = None
                    if grasps is not None:
                        if recorder is not None:
                            try:
                                recorder.log_object(entry.object_id, hand, obj, grasps, history,
                                                    config=cfg,
                                                    eval_config=settings.eval_config)
                            except Exception as e:  # a recording problem never costs results
                                console.message(f"warning: {entry.object_id}: not recorded: "
                                                f"{type(e).__name__}: {e}", error=True)
                        stats.optimize_s += opt_s
                        if stats.first_object_s is None:
                            stats.first_object_s = opt_s
                        if pending is not None:
                            collect(pending)
                        pending = (entry, len(grasps), evaluator.submit(
                            _evaluate_and_write, hand, obj, entry, grasps, opt_s, settings,
                            out, ctx.fingerprint, config_json, ctx.result_versions,
                            ctx.shas.get(entry.object_id), ctx.claimer))
                if following is None:
                    if pending is not None:  # finish (and release) ours before waiting
                        collect(pending)
                        pending = None
                    following = queue.take(block=True, console=console)
                    if following is not None:
                        next_load = loader.submit(load, following)
                entry = following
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


def finalize(out: str | os.PathLike, thresholds: dict | None = None, *,
             fingerprint: str | None = None, result_versions: dict | None = None,
             left_out: list[str] | None = None) -> list[dict]:
    """Regenerates grasps.jsonl/csv, summary.json/csv and errors.jsonl from ``out``'s
    per-object files (whichever run or shard made them).

    Args:
      out: the results folder.
      thresholds: the evaluation thresholds for the table (default: run.json's evaluation
        settings, else the first result's).
      fingerprint, result_versions: only results made with these settings and versions go
        in (default: those recorded in ``run.json``; without one, every result, if they all
        agree).
      left_out: when given, one line is appended per file left out, with the reason.

    Returns:
      the summary rows (``graspd_jax.evaluate.summary.summary_rows``).

    Raises:
      ValueError: no settings given or recorded, and the results disagree.
    """
    from graspd_jax.evaluate import summary

    out = Path(out)
    if fingerprint is None:
        try:
            run = json.loads((out / "run.json").read_text())
            fingerprint, result_versions = run["fingerprint"], run["result_versions"]
            if thresholds is None:
                thresholds = run["settings"]["evaluate"]
        except (OSError, ValueError, KeyError):
            keys = {(r["fingerprint"], r["versions_json"])
                    for _, r in results_lib.iter_records(out) if r is not None}
            if len(keys) > 1:
                raise ValueError(f"{out}: results of {len(keys)} different settings and no "
                                 "run.json to choose; move the others out") from None
            if keys:
                fingerprint, vj = keys.pop()
                result_versions = json.loads(vj)
    rows, per_object = [], {}
    skipped: list[str] = [] if left_out is None else left_out
    kept = (results_lib.iter_results(out, fingerprint, result_versions, skipped)
            if fingerprint is not None else ())
    for r in kept:
        rows.extend(r.rows())
        # ranked by the predicted-success score (best first), as summary_rows ranks by "loss"
        per_object[r.object_id] = (metrics_from_result(r), -np.asarray(r["score"]))
        if thresholds is None:
            thresholds = r.thresholds
    results_lib.write_text(out / "grasps.jsonl", results_lib.to_jsonl(rows))
    results_lib.write_text(out / "grasps.csv", results_lib.to_csv(rows))
    table = summary.summary_rows(per_object)
    summary.save_summary(table, out / "summary", thresholds=thresholds)
    for name in ("summary.json", "summary.csv"):  # written private by mkstemp
        if (out / name).exists():
            os.chmod(out / name, results_lib._FILE_MODE)
    errors = [{k: v for k, v in e.items() if k != "traceback"}
              for e in results_lib.read_errors(out) if e.get("object") not in per_object]
    results_lib.write_text(out / "errors.jsonl", results_lib.to_jsonl(errors))
    return table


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
         f"{settings.grasps} grasps (best of {settings.optimised}) x "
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
        "skipped_files": dict(skipped), "cache": cache_info(),
    }
    run_name = f"runs/{started.replace(':', '')}-{results_lib.HOST}-{os.getpid()}.json"
    results_lib.write_json(out / "run.json", run_info)
    results_lib.write_json(out / run_name, run_info)

    recorder = None
    if args.rerun:
        from graspd_jax import viz

        recorder = viz.Recorder(args.rerun)
    console = _Console(total=len(entries), initial=stats.already_done, quiet=quiet)
    traces_before = optimize_lib.TRACE_COUNT
    interrupted = False
    todo = [e for e in entries if not ctx.done(e)]
    try:
        run_objects(todo, ctx, console=console, recorder=recorder, stats=stats)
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
            for folder in (out, out / results_lib.OBJECTS_DIR, out / results_lib.ERRORS_DIR):
                results_lib.remove_stale_temporaries(folder)
            table = finalize(out, thresholds=settings.eval_config.as_dict(), fingerprint=fp,
                             result_versions=result_versions, left_out=left_out)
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
        cache=cache_info())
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
