"""Every threshold and parameter of the evaluation, with its default and unit."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

from graspd_jax import constants

# Per-grasp metric names of `Metrics` (and of every output file), in output order.
METRIC_FIELDS = (
    "contact_area_cm2",
    "penetration_volume_cm3",
    "max_penetration_mm",
    "epsilon",
    "volume",
    "sim_displacement_cm_mean",
    "sim_displacement_cm_max",
    "sim_rotation_deg_max",
    "sim_success",
    "sim_directions_held",
    "sim_start_fail",
    "pregrasp_penetration_mm",
    "sim_penetration_mm",
    "self_penetration_mm",
    "fingertips_in_contact",
)
BOOL_METRIC_FIELDS = ("sim_success", "sim_start_fail")
"""The boolean fields of METRIC_FIELDS (every other one is float64)."""

PROTOCOL = "dexgraspbench"
"""Name of the default (the field's) rollout protocol; ``EvalConfig.legacy()`` is ``"legacy"``."""

_INTEGRATORS = ("euler", "rk4", "implicit", "implicitfast")
_CONES = ("pyramidal", "elliptic")
_SIMULATORS = ("mujoco", "mjx", "auto")


@dataclass(frozen=True)
class EvalConfig:
    """Parameters of :func:`graspd_jax.evaluate.evaluate` (all recorded in ``Metrics.thresholds``).

    Analytic metrics:
      contact_threshold_m: a hand surface sample with ``|sdf| <= contact_threshold_m`` (inside or
        outside the object) is in contact; used for CA and for the Q1 contacts.
      interior_spacing_m: spacing of the regular grid of object-interior points for IV (cell
        centres; each stands for ``spacing**3``).
      max_interior_points: cap on the interior grid; the spacing is coarsened (and recorded)
        when an object would need more.
      friction_mu: Coulomb coefficient of the linearised friction cones of Q1.
      num_cone_edges: edges per linearised friction cone (unit normal component, tangential
        magnitude ``mu``: GraspIt's convention).
      torque_length_m: torques are divided by this length; ``None`` uses the object's max
        radius (largest vertex distance from its bounding-box centre).
      max_contacts: contacts are clustered to at most this many (farthest-point seeds, each
        contact averaged into its nearest seed) before the wrench hull is built.
      batch_size: grasps per vectorised chunk of the analytic metrics.

    Simulation (the DexGraspBench / BODex force-closure protocol by default; the module
    docstring of :mod:`graspd_jax.evaluate.simulate` describes it step by step). Gravity is
    always off.
      simulate: run the MuJoCo rollouts at all (False: sim fields are NaN / False).
      protocol: name of the parameter set (``"dexgraspbench"``; ``legacy()`` gives
        ``"legacy"``), recorded with the thresholds.
      object_mass_kg: mass of the free object (inertia of its solid, see ``object_inertia``).
      friction, torsional_friction, rolling_friction: set on EVERY geom of the hand and of the
        object (MuJoCo combines a contact's two geoms by max, so no geom may keep its own).
      condim: contact dimensionality set on every geom (4: sliding + torsional friction).
      timestep_s: MuJoCo timestep.
      integrator: ``"implicitfast"`` etc.; ``None`` keeps the hand MJCF's.
      cone: ``"elliptic"`` or ``"pyramidal"``; ``None`` keeps the hand MJCF's.
      noslip_iterations: MuJoCo ``noslip_iterations``; ``None`` keeps the hand MJCF's.
      impratio: MuJoCo ``impratio``; ``None`` keeps the hand MJCF's.
      hand_solref, hand_solimp: first 2 / 3 entries of every hand geom's solref / solimp
        (DexGraspBench forces the Shadow Hand's stiff values on every hand geom); ``None``
        keeps each geom's own.
      object_solref, object_solimp: the same for the object's collision geoms (default:
        MuJoCo's defaults, which DexGraspBench leaves); ``None`` copies a hand collision
        geom's values (the legacy behaviour).
      wrist_mount: ``"weld"``: the hand root keeps its free joint and is welded to a separate
        mocap body (DexGraspBench); ``"mocap"``: the hand root itself is the mocap body.
      wrist_from_pregrasp: the wrist (mocap) starts at the grasps' pregrasp wrist pose (when
        they have one) and is interpolated to the grasp pose; False holds it at the grasp pose
        from the start (legacy).
      grasp_time_s: pregrasp → grasp phase: wrist pose and finger position targets are
        interpolated over this time ...
      squeeze_time_s: ... then grasp → squeeze over this time (wrist at the grasp pose).
      close_waypoints: each of those two phases is ``close_waypoints`` held targets (straight
        interpolation, the last one the phase's end), each held for
        ``phase time / close_waypoints``; ``None`` changes the targets at every step (a ramp).
      force_time_s: then, per direction ±x, ±y, ±z, a constant external force on the object's
        centre of mass for at most this long ...
      force_n: ... of this magnitude in N; ``None`` is the object's weight
        (mass × `constants.GRAVITY`).
      check_interval_s: the displacement / rotation test is applied every this long during the
        pull; the first failing check ends that direction's test (verdict and recorded
        displacement are those of that check). ``None``: one test at the end (legacy).
      success_translation_cm: a check passes when the object moved less than this ...
      success_rotation_deg: ... and rotated less than this, against its pose at the start
        (before the fingers close). Success: every check of all six directions passes.
      start_check: ``"pregrasp"``: a grasp whose hand penetrates the object's collision
        geometry by more than ``max_initial_penetration_mm`` at the pregrasp (MuJoCo contact
        distances after ``mj_forward``) fails outright (``sim_start_fail``); ``"analytic"``:
        the analytic ``max_penetration_mm`` at the grasp is used instead (legacy).
      max_initial_penetration_mm: that threshold.
      fingertip_suffix: hand bodies whose name ends with this are fingertips (for
        ``fingertips_in_contact``) unless the hand names its ``fingertip_links``.
      num_workers: parallel rollout threads/processes; ``None`` uses every CPU core.
      backend: ``"rollout"`` (``mujoco.rollout``, C threads) or ``"process"``
        (``ProcessPoolExecutor``, model sent once per worker).
      simulator: ``"mujoco"`` (MuJoCo C on the CPU, through ``backend``; the reference and
        the default), ``"mjx"`` (MJX's JAX pipeline on JAX's default device, every (grasp,
        direction) rollout of an object in one compiled call: :mod:`simulate_mjx`), or
        ``"auto"`` (MJX when JAX's default backend is a GPU, else MuJoCo C). The default stays
        ``"mujoco"`` so that results never depend on which machine ran them; the simulator
        used is recorded (``thresholds["sim_simulator_used"]``). MJX deviates from the C
        rollouts in: cylinders collide as inscribed prisms of ``mjx_cylinder_sides`` sides
        (MJX has no cylinder–mesh / cylinder–box test), meshes through hulls of at most
        ``mjx_hull_vertices`` vertices, margins / gaps zeroed, no noslip iterations (MJX has
        none), up to 4 contacts per convex pair, float32 unless ``mjx_float64``. The start
        check, penetrations and fingertip contacts are measured in MuJoCo C either way.
      mjx_hull_vertices: MuJoCo ``maxhullvert`` of every mesh in the MJX model.
      mjx_cylinder_sides: sides of the prism a cylinder collides as in the MJX model.
      mjx_batch: rollouts per MJX call (rounded up to a multiple of 6, at most six per
        grasp): the closings of that many grasps (padded past the last), or the pulls of a
        sixth of them in the six directions (one compiled function per object; each grasp's
        closing runs once, its state is copied into its six pulls). ``None``: on a GPU six
        per grasp (every pull of the object in one call; the box's 624 rollouts: 23.0 s on
        an H100), elsewhere the object's grasp count.
      mjx_ls_iterations: the MJX model's ``ls_iterations`` (linesearch iterations per solver
        iteration); ``None`` keeps the protocol model's (MuJoCo's default, 50). MJX's
        linesearch is a fixed-length ``scan`` of ``lax.cond`` steps, which under ``vmap``
        computes every one of them whether or not it has converged (MuJoCo C stops at
        convergence, in a few): a bound on MJX's step cost, for speed studies.
      mjx_float64: run MJX in float64 (``jax.enable_x64`` around the rollouts).
      mjx_self_margin_m: hand–hand body pairs that stay farther apart than this (m) at every
        finger configuration of the object's grasps' paths (pregrasp → grasp → squeeze,
        sampled; MuJoCo C distances on the MJX geometry) are excluded from the MJX model:
        MJX tests every pair at every step, and the Shadow Hand's ~1000 hand–hand contact
        slots are ~10× its hand–object ones. ``None``: keep every hand–hand pair.
      mjx_hand_hand: False drops every hand–hand pair from the MJX model (a deviation from
        the protocol, which simulates them; measured against MuJoCo C by
        ``benchmarks/mjx_agreement.py --self-margin off``).
      verify_fraction: with MJX, re-simulate this random fraction of each object's grasps
        (at least one when > 0) with MuJoCo C and record the agreement
        (``thresholds["sim_verification"]``: grasps, agreeing success flags, confusion
        counts, largest per-direction displacement difference).
      verify_seed: seed of that random choice.
      convex_tolerance: a watertight mesh whose volume is at least ``1 - convex_tolerance`` of its
        convex hull's collides as that hull; any other mesh through a CoACD decomposition.
      coacd_threshold: CoACD concavity threshold (its ``threshold`` parameter).
      coacd_max_hulls: CoACD ``max_convex_hull`` (-1: unlimited).
      coacd_seed: CoACD random seed (decompositions are deterministic given it).
      cache_dir: where decompositions are cached; ``None`` uses ``$GRASPD_CACHE`` or
        ``~/.cache/graspd_jax``.
    """

    contact_threshold_m: float = constants.CONTACT_THRESHOLD_M
    interior_spacing_m: float = 0.002
    max_interior_points: int = 400_000
    friction_mu: float = 0.5
    num_cone_edges: int = 8
    torque_length_m: float | None = None
    max_contacts: int = 16
    batch_size: int = 16

    simulate: bool = True
    protocol: str = PROTOCOL
    object_mass_kg: float = constants.OBJECT_MASS_KG
    friction: float = 0.6
    torsional_friction: float = 0.02
    rolling_friction: float = 0.0001
    condim: int = 4
    timestep_s: float = 0.004
    integrator: str | None = "implicitfast"
    cone: str | None = "elliptic"
    noslip_iterations: int | None = 2
    impratio: float | None = None
    hand_solref: tuple[float, ...] | None = (0.005, 1.0)
    hand_solimp: tuple[float, ...] | None = (0.5, 0.99, 0.0001)
    object_solref: tuple[float, ...] | None = (0.02, 1.0)
    object_solimp: tuple[float, ...] | None = (0.9, 0.95, 0.001)
    wrist_mount: str = "weld"
    wrist_from_pregrasp: bool = True
    grasp_time_s: float = 0.4
    squeeze_time_s: float = 0.4
    close_waypoints: int | None = 10
    force_time_s: float = 2.0
    force_n: float | None = 1.0
    check_interval_s: float | None = 0.2
    success_translation_cm: float = 5.0
    success_rotation_deg: float = 15.0
    start_check: str = "pregrasp"
    max_initial_penetration_mm: float = 10.0
    fingertip_suffix: str = "distal"
    num_workers: int | None = None
    backend: str = "rollout"
    simulator: str = "mujoco"
    mjx_hull_vertices: int = 64
    mjx_cylinder_sides: int = 16
    mjx_batch: int | None = None
    mjx_ls_iterations: int | None = None
    mjx_float64: bool = False
    mjx_self_margin_m: float | None = 0.01
    mjx_hand_hand: bool = True
    verify_fraction: float = 0.0
    verify_seed: int = 0

    convex_tolerance: float = 0.01
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = -1
    coacd_seed: int = 0
    cache_dir: str | None = None

    def __post_init__(self):
        checks = (
            ("integrator", self.integrator, (None, *_INTEGRATORS)),
            ("cone", self.cone, (None, *_CONES)),
            ("wrist_mount", self.wrist_mount, ("weld", "mocap")),
            ("start_check", self.start_check, ("pregrasp", "analytic")),
            ("backend", self.backend, ("rollout", "process")),
            ("simulator", self.simulator, _SIMULATORS),
        )
        for name, value, allowed in checks:
            if value not in allowed:
                raise ValueError(f"EvalConfig.{name}={value!r}: expected one of {allowed}")
        for name in ("hand_solref", "hand_solimp", "object_solref", "object_solimp"):
            v = getattr(self, name)
            if v is not None:  # lists from TOML/JSON become tuples (the config stays hashable)
                object.__setattr__(self, name, tuple(float(x) for x in v))
        if self.timestep_s <= 0 or self.force_time_s <= 0:
            raise ValueError("EvalConfig: timestep_s and force_time_s must be positive")

    @classmethod
    def legacy(cls, **overrides) -> EvalConfig:
        """The rollout parameters used before the protocol defaults (``protocol="legacy"``):
        friction 0.7 (torsional 0.005, rolling 0.0001: the bundled hand's own), condim 3,
        2 ms steps, the hand MJCF's integrator / cone / noslip / impratio and solref / solimp
        (copied to the object), the hand root as the mocap body held at the grasp pose from
        the start, targets ramped every step, pull = the object's weight, one test at the end
        of the 2 s pull, and the analytic penetration for the start check."""
        values = dict(protocol="legacy", friction=0.7, torsional_friction=0.005,
                      rolling_friction=0.0001, condim=3, timestep_s=0.002, integrator=None,
                      cone=None, noslip_iterations=None, impratio=None, hand_solref=None,
                      hand_solimp=None, object_solref=None, object_solimp=None,
                      wrist_mount="mocap", wrist_from_pregrasp=False, close_waypoints=None,
                      force_n=None, check_interval_s=None, start_check="analytic")
        values.update(overrides)
        return cls(**values)

    @property
    def force(self) -> float:
        """External force magnitude in N."""
        return self.object_mass_kg * constants.GRAVITY if self.force_n is None else self.force_n

    @property
    def simulator_used(self) -> str:
        """``"mujoco"`` or ``"mjx"``: ``simulator``, with ``"auto"`` resolved (MJX when JAX's
        default backend is a GPU)."""
        if self.simulator != "auto":
            return self.simulator
        import jax

        return "mjx" if jax.default_backend() == "gpu" else "mujoco"

    @property
    def workers(self) -> int:
        """Number of rollout workers actually used."""
        return self.num_workers or os.cpu_count() or 1

    def as_dict(self) -> dict:
        """All fields as a plain dict (JSON-ready)."""
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
