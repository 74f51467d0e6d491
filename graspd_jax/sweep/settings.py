"""What determines a sweep's results: settings (preset, settings file, flags), the hand check,
the fingerprint and package versions that identify a result, and the check that a results
folder holds only results of these.

Every setting is checked before any work (:func:`settings_from_args`, :func:`check_hand`): a
bad one stops the sweep with one line naming the file (and line, for syntax errors) and the
field.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib.metadata
import json
import platform
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspd_jax import results as results_lib
from graspd_jax.config import HELD_CHOICES

DEFAULT_GRASPS = 32
DEFAULT_CANDIDATES = 4
"""Candidates optimised per grasp kept: on held-out grasps the best quarter by the score held
about twice as often as all of them (benchmarks/results/candidates.md)."""
SCREENS = ("closing", "score")
"""How the kept grasps are chosen among the candidates: ``"closing"`` those that pass the closing
screen first (and of those, the ones with 3 fingertips on the object and no self-penetration
over 0.5 mm first), each by the score times the closing factor (``graspd_jax.screen``: each
candidate's approach and squeeze simulated once in MuJoCo C), ``"score"`` by the optimiser's
predicted-success score alone."""
DEFAULT_SCREEN = "closing"
DEFAULT_ROUNDS = 8
"""Rounds of candidates the closing screen draws at most, while too few are in its first tier
(pass, >= 3 fingertips, <= 0.5 mm self-penetration:
``graspd_jax.evaluate.screening.screen_rounds``; its DEFAULT_ROUNDS, the same number: not
imported, so that the settings load without MuJoCo)."""
DEFAULT_UNTIL_TIER = 0
"""The screen's tier the rounds count (0: pass with >= 3 fingertips and <= 0.5 mm
self-penetration; 1: pass): ``screening.UNTIL_TIER``, the same number, not imported (as
DEFAULT_ROUNDS)."""
DEFAULT_MIN_SCORE = 0.05
"""The screened score (predicted success x closing factor) from which a grasp of the counted
tier counts towards the grasps that stop the rounds: ``screening.MIN_SCORE``, the same number,
not imported (as DEFAULT_ROUNDS)."""
_EXCLUDED_FROM_FINGERPRINT = ("num_workers", "backend", "cache_dir", "mjx_batch",
                              "verify_fraction", "verify_seed")
"""EvalConfig fields that change how fast, not what, is computed (the MJX verification
re-simulates a subset in MuJoCo C and records the agreement beside the results)."""


@dataclass(frozen=True)
class SweepOptions:
    """The ``[sweep]`` section of a settings file (types checked field by field).

    Attributes:
      grasps: grasps per object. seed: sweep seed. scale: mesh file units -> metres.
      hand: hand MJCF (None: the bundled Shadow Hand). size: bounding-box diagonals, m.
      candidates: k; k * grasps are optimised per object and the grasps with the highest
        predicted-success score kept (`graspd_jax.optimize(candidates=)`).
      screen: how they are chosen (`SCREENS`).
      rounds: with the closing screen, while fewer than ``grasps`` of the candidates are in
        its first tier, another ``k * grasps`` are optimised, up to this many rounds in all
        (``graspd_jax.evaluate.screening.screen_rounds``).
      until_tier: the tier the rounds count (``DEFAULT_UNTIL_TIER``): 0, the first (pass,
        >= 3 fingertips, <= 0.5 mm self-penetration); 1, passing (fewer rounds).
      min_score: a grasp of that tier counts from this screened score
        (``DEFAULT_MIN_SCORE``; 0: every one).
    """

    grasps: int = DEFAULT_GRASPS
    candidates: int = DEFAULT_CANDIDATES
    screen: str = DEFAULT_SCREEN
    rounds: int = DEFAULT_ROUNDS
    until_tier: int = DEFAULT_UNTIL_TIER
    min_score: float = DEFAULT_MIN_SCORE
    seed: int = 0
    scale: float = 1.0
    hand: str | None = None
    size: tuple[float, ...] = ()


SWEEP_RULES = {"grasps": (1, None, True), "candidates": (1, None, True), "rounds": (1, None, True),
               "until_tier": (0, 1, True), "min_score": (0.0, 1.0, True),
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
      screen: how the kept grasps are chosen among candidates (`SCREENS`).
      rounds: rounds of candidates the closing screen draws at most (`SweepOptions`).
      until_tier: the screen's tier the rounds count (`SweepOptions`).
      min_score: the screened score from which a grasp of that tier counts (`SweepOptions`).
    """

    config: object
    eval_config: object
    grasps: int
    seed: int
    scale: float
    hand_path: str | None
    sizes: tuple[float, ...] = ()
    candidates: int = 1
    screen: str = "score"
    rounds: int = 1
    until_tier: int = DEFAULT_UNTIL_TIER
    min_score: float = DEFAULT_MIN_SCORE

    @property
    def optimised(self) -> int:
        """Grasps optimised per object: grasps x candidates."""
        return self.grasps * self.candidates

    @property
    def screens(self) -> bool:
        """The kept grasps are chosen among the candidates by their closing in MuJoCo (the
        closing screen and its rounds)."""
        return self.candidates > 1 and self.screen == "closing"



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
        check_dataclass(options, "sweep", SWEEP_RULES, {"screen": SCREENS})
        if any(not v > 0 for v in options.size):
            raise ValueError(f"[sweep] size must be positive diagonals, got {list(options.size)}")
    except (TypeError, ValueError) as e:
        raise SettingsError(f"{where}{e}") from None
    optim, obj, final = {}, {}, {}
    if args.steps is not None:
        optim["steps"] = args.steps
    if getattr(args, "collision_every", None) is not None:
        optim["collision_every"] = final["collision_every"] = args.collision_every
    if getattr(args, "select_every", None) is not None:
        optim["select_every"] = final["select_every"] = args.select_every
    if getattr(args, "held_terms", None) is not None:
        optim["held_terms"] = [t.strip() for t in args.held_terms.split(",") if t.strip()]
    if args.max_batch is not None:
        optim["max_batch"] = args.max_batch
    if args.resolution is not None:
        obj["resolution"] = args.resolution
    try:
        config = config.replace(optim=optim, object=obj, final=final).validate()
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
                    candidates=args.candidates or options.candidates,
                    screen=(getattr(args, "screen", None)
                            or (options.screen if "screen" in sweep_section else None)
                            or (DEFAULT_SCREEN if eval_config.simulate else "score")),
                    rounds=getattr(args, "rounds", None) or options.rounds,
                    until_tier=(options.until_tier if getattr(args, "until_tier", None) is None
                                else args.until_tier),
                    min_score=(options.min_score if getattr(args, "min_score", None) is None
                               else args.min_score))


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


def settings_dict(settings: Settings, hand) -> dict:
    """JSON-ready settings: optimiser config, evaluation config, sweep parameters."""
    return {
        "optimizer": settings.config.to_dict(),
        "evaluate": settings.eval_config.as_dict(),
        "sweep": {"grasps": settings.grasps, "candidates": settings.candidates,
                  "screen": settings.screen if settings.candidates > 1 else None,
                  "rounds": settings.rounds if settings.screens else None,
                  # only where not the default: the fingerprint of earlier folders holds
                  **({"until_tier": settings.until_tier}
                     if settings.until_tier != DEFAULT_UNTIL_TIER and settings.screens else {}),
                  **({"min_score": settings.min_score}
                     if settings.min_score != DEFAULT_MIN_SCORE and settings.screens else {}),
                  "seed": settings.seed, "scale": settings.scale,
                  "sizes": list(settings.sizes),
                  "hand_path": str(hand.path), "hand_sha256": hand.sha256},
    }


def fingerprint(settings: Settings, hand) -> str:
    """Hash of the settings that determine the results (not of speed-only settings such as
    ``optim.max_batch``, ``optim.compile_ahead`` or the rollout workers, nor of the ``--size``
    list: each object's size is part of its own record). With the closing screen, its rules'
    number too (``graspd_jax.evaluate.screening.RULES_VERSION``: a folder screened under other
    rules is not resumed)."""
    d = settings_dict(settings, hand)
    d["evaluate"] = {k: v for k, v in d["evaluate"].items()
                     if k not in _EXCLUDED_FROM_FINGERPRINT}
    d["optimizer"]["optim"].pop("max_batch", None)
    d["optimizer"]["optim"].pop("compile_ahead", None)
    optim = d["optimizer"]["optim"]  # held_terms: all three (the only choice before the
    # field) or nothing held at all: the fingerprint of earlier folders holds
    if (tuple(optim.get("held_terms", ())) == HELD_CHOICES
            or all(d["optimizer"][s].get("collision_every") == 1 for s in ("optim", "final"))):
        optim.pop("held_terms", None)
    for section in ("optim", "final"):  # at its default 1 the fingerprint of earlier folders
        for field in ("collision_every", "select_every"):  # (before the field) holds
            if d["optimizer"][section].get(field) == 1:
                d["optimizer"][section].pop(field)
    d["sweep"].pop("hand_path")
    d["sweep"].pop("sizes")
    if settings.sizes:
        d["sweep"].pop("scale")
    d["schema_version"] = results_lib.SCHEMA_VERSION
    if settings.screens:
        from graspd_jax.evaluate import screening

        d["screen_rules"] = screening.RULES_VERSION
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
