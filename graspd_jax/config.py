"""One typed configuration for the optimiser, its losses and the evaluation.

`Config` is a frozen (hashable) dataclass, so it can be passed to `jax.jit` as a static
argument: two objects optimised with equal configs share one compilation. Presets:
`Config.graspd()` (the default, Turpin et al. 2022) and `Config.liu2020()` (Liu et al. 2020).
`Config.from_file(path)` reads TOML or YAML with the same nested section names.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class ContactConfig:
    """Grasp'D contact model (001, "leaky gradient" and "dilated SDF").

    Attributes:
      stiffness: k_n, normal force per metre of (dilated) penetration per hand sample, N/m.
      friction: mu, Coulomb friction coefficient of the desired-force friction cones.
      dilation_start: r at step 0, m; annealed linearly to 0.
      dilation_end_frac: fraction of the run after which r is held at 0.
      leak_start: alpha at step 0 (fraction of the gradient inactive contacts pass).
      leak_end: alpha at the last step.
      object_mass: mass used for the task wrenches (object weight), kg.
      gravity: m/s^2.
      torque_tasks: also ask the grasp to resist torques about +-x, +-y, +-z.
      task_torque: magnitude of the torque tasks, N*m.
    """

    stiffness: float = 1000.0
    friction: float = 0.5
    dilation_start: float = 0.02
    dilation_end_frac: float = 0.5
    leak_start: float = 0.1
    leak_end: float = 0.01
    object_mass: float = 0.1
    gravity: float = 9.81
    torque_tasks: bool = False
    task_torque: float = 0.01


@dataclass(frozen=True)
class LossWeights:
    """Weights of each loss term; a zero weight switches a term off (it is not computed)."""

    force_match: float = 1.0  # Grasp'D relaxation (1): actual normal forces match desired
    task: float = 10.0  # Grasp'D relaxation (2): desired forces balance each task wrench
    penetration: float = 0.3  # hand samples inside the object (true surface)
    object_in_hand: float = 0.3  # object surface samples inside hand geoms
    self_collision: float = 0.3  # hand samples of one link inside another link
    joint_limits: float = 1.0  # joints near their limits (sigmoid saturation)
    joint_prior: float = 0.0  # joints away from mid-range (off: it fights the leaky pull)
    q1: float = 0.0  # 002: exp(-Q1 upper bound) on the labelled grasp points
    coll: float = 0.0  # 002: L_coll
    self_liu: float = 0.0  # 002: L_self
    guide: float = 0.1  # 002: L_guide on the labelled finger-pad/palm points [cm^2]


@dataclass(frozen=True)
class LiuConfig:
    """Parameters of the 002 terms (Liu et al., Table I).

    Table I's values assume lengths of order one: with SI metres, alpha = 6 barely weights the
    distance and m = 0.001 makes torques ~1000x weaker than forces. Distances are therefore
    divided by `length_unit` (cm) and torques multiplied by `torque_scale` before they enter
    the Q1 bounds and the geometric losses.
    """

    alpha: float = 6.0
    beta: float = 8.0
    mu: float = 0.7
    metric_m: float = 0.001
    num_directions: int = 64
    torque_scale: float = 1000.0  # torques as if positions were in mm (Table I's m = 0.001)
    length_unit: float = 0.01  # distances enter exp(-alpha |d|), L_coll, L_guide in cm


@dataclass(frozen=True)
class OptimConfig:
    """Adam and the run length.

    Learning rates are per parameter group (translation m, 6D rotation, joint logits, desired
    force variables); all decay linearly to `lr_final_frac` of their value over the run.
    """

    steps: int = 400
    chunk: int = 50
    lr_translation: float = 2e-3
    lr_rotation: float = 1e-2
    lr_joints: float = 5e-2
    lr_forces: float = 5e-2
    lr_final_frac: float = 0.1
    beta1: float = 0.9
    beta2: float = 0.9
    eps: float = 1e-8


@dataclass(frozen=True)
class InitConfig:
    """Initial wrist poses spread around the object (palm towards it)."""

    distance: float = 0.03  # palm to object surface along the approach ray, m
    jitter_pos: float = 0.005  # m
    jitter_angle: float = 0.2  # rad, tilt of the palm normal away from the approach ray
    joint_jitter: float = 0.1  # rad on each finger joint around the relaxed open hand


@dataclass(frozen=True)
class HandConfig:
    """num_points: hand surface samples P; self_collision_stride: every k-th sample is tested
    against the other links (the self-collision term costs P x G primitive distances)."""

    num_points: int = 768
    point_seed: int = 0
    self_collision_stride: int = 4


@dataclass(frozen=True)
class ObjectConfig:
    """The object the optimiser sees (`objects.load_object`; `objects.object_kwargs` maps it).

    resolution: SDF grid nodes per axis; num_surface: object surface samples.
    geometry: "union" (mesh ∪ the convex collision pieces the simulator uses; default),
      "mesh" (the mesh alone: ablation) or "parts" (the pieces alone).
    convex_tolerance, coacd_threshold, coacd_max_hulls, coacd_seed: how the mesh is split into
      those pieces (`decomposition.DecompositionConfig`).
    """

    resolution: int = 64
    num_surface: int = 512
    geometry: str = "union"
    convex_tolerance: float = 0.01
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = -1
    coacd_seed: int = 0


@dataclass(frozen=True)
class Config:
    """Every setting of a run. Frozen and hashable (a static jit argument)."""

    preset: str = "graspd"
    hand: HandConfig = field(default_factory=HandConfig)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    weights: LossWeights = field(default_factory=LossWeights)
    liu: LiuConfig = field(default_factory=LiuConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    init: InitConfig = field(default_factory=InitConfig)

    @staticmethod
    def graspd() -> Config:
        """Grasp'D (001): relaxed simulation-based objective, leaky gradients, dilated SDF."""
        return Config()

    @staticmethod
    def liu2020() -> Config:
        """Liu et al. 2020 (002): exp(-Q1) + c_coll L_coll + c_self L_self + c_guide L_guide."""
        w = LossWeights(
            force_match=0.0,
            task=0.0,
            penetration=0.0,
            object_in_hand=0.0,
            self_collision=0.0,
            joint_limits=0.0,
            joint_prior=0.0,
            q1=1.0,
            coll=1.0,
            self_liu=1.0,
            guide=0.1,
        )
        return Config(preset="liu2020", weights=w)

    @staticmethod
    def preset_named(name: str) -> Config:
        presets = {"graspd": Config.graspd, "liu2020": Config.liu2020}
        if name not in presets:
            raise ValueError(f"unknown preset {name!r}; choose one of {sorted(presets)}")
        return presets[name]()

    def replace(self, **sections: Any) -> Config:
        """Returns a copy; `sections` are whole sections or dicts of a section's fields."""
        return _merge(self, sections)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any], base: Config | None = None) -> Config:
        """A config from nested dicts; a `preset` key picks the base, missing keys keep it."""
        d = dict(d)
        if base is None:
            base = Config.preset_named(d.pop("preset", "graspd"))
        else:
            d.pop("preset", None)
        return _merge(base, d)

    @staticmethod
    def from_file(path: str | Path, base: Config | None = None) -> Config:
        """Reads TOML (.toml) or YAML (.yaml/.yml) with the section names of `Config`."""
        path = Path(path)
        data = read_settings_file(path)
        try:
            return Config.from_dict(data, base)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: {e}") from None


def read_settings_file(path: str | Path) -> dict[str, Any]:
    """The table of sections in a TOML (.toml) or YAML (.yaml/.yml) settings file.

    Raises:
      ValueError: "<path>: reason" for another suffix or a file that is not a table.
    """
    path = Path(path)
    text = path.read_text()
    if path.suffix == ".toml":
        data = tomllib.loads(text)
    elif path.suffix in (".yaml", ".yml"):
        import yaml

        data = yaml.safe_load(text) or {}
    else:
        raise ValueError(f"{path}: settings file must be .toml, .yaml or .yml")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: settings file must be a table of sections")
    return data


def _merge(obj: Any, updates: dict[str, Any]) -> Any:
    names = {f.name: f for f in fields(obj)}
    changes = {}
    for key, value in updates.items():
        if key not in names:
            raise ValueError(f"unknown setting {key!r} in {type(obj).__name__}")
        current = getattr(obj, key)
        if is_dataclass(current) and isinstance(value, dict):
            changes[key] = _merge(current, value)
        elif is_dataclass(current) and not is_dataclass(value):
            raise ValueError(f"{key!r} must be a section (table)")
        else:
            if isinstance(current, bool) and not isinstance(value, bool):
                raise ValueError(f"{key!r} must be true/false")
            if isinstance(current, float) and isinstance(value, int) and not isinstance(
                value, bool
            ):
                value = float(value)
            if type(current) is not type(value) and not is_dataclass(current):
                raise ValueError(
                    f"{key!r} must be {type(current).__name__}, got {type(value).__name__}"
                )
            changes[key] = value
    return dataclasses.replace(obj, **changes)
