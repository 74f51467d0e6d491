"""Every threshold and parameter of the evaluation, with its default and unit."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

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
)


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

    Simulation (DexGraspBench / BODex force-closure protocol):
      simulate: run the MuJoCo rollouts at all (False: sim fields are NaN-free zeros/False).
      object_mass_kg: mass of the free object.
      friction: sliding friction of the object and of the hand's collision geoms in the sim.
      timestep_s: MuJoCo timestep.
      grasp_time_s: fingers' position targets ramp linearly pregrasp → grasp over this time.
      squeeze_time_s: then grasp → squeeze over this time.
      force_time_s: then a constant external force is applied for this long, per direction.
      force_n: magnitude of that force; ``None`` is the object's weight (mass × 9.81).
      success_translation_cm: success when the object moves less than this ...
      success_rotation_deg: ... and rotates less than this, in every direction; both measured
        at the end of the force phase against the object's pose before the fingers close.
      max_initial_penetration_mm: a grasp whose (analytic) max penetration exceeds this fails
        outright.
      num_workers: parallel rollout threads/processes; ``None`` uses every CPU core.
      backend: ``"rollout"`` (``mujoco.rollout``, C threads) or ``"process"``
        (``ProcessPoolExecutor``, model sent once per worker).
      convex_tolerance: a watertight mesh whose volume is at least ``1 - convex_tolerance`` of its
        convex hull's collides as that hull; any other mesh through a CoACD decomposition.
      coacd_threshold: CoACD concavity threshold (its ``threshold`` parameter).
      coacd_max_hulls: CoACD ``max_convex_hull`` (-1: unlimited).
      coacd_seed: CoACD random seed (decompositions are deterministic given it).
      cache_dir: where decompositions are cached; ``None`` uses ``$GRASPD_CACHE`` or
        ``~/.cache/graspd_jax``.
    """

    contact_threshold_m: float = 0.003
    interior_spacing_m: float = 0.002
    max_interior_points: int = 400_000
    friction_mu: float = 0.5
    num_cone_edges: int = 8
    torque_length_m: float | None = None
    max_contacts: int = 16
    batch_size: int = 16

    simulate: bool = True
    object_mass_kg: float = 0.1
    friction: float = 0.7
    timestep_s: float = 0.002
    grasp_time_s: float = 0.4
    squeeze_time_s: float = 0.4
    force_time_s: float = 2.0
    force_n: float | None = None
    success_translation_cm: float = 5.0
    success_rotation_deg: float = 15.0
    max_initial_penetration_mm: float = 10.0
    num_workers: int | None = None
    backend: str = "rollout"

    convex_tolerance: float = 0.01
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = -1
    coacd_seed: int = 0
    cache_dir: str | None = None

    @property
    def force(self) -> float:
        """External force magnitude in N."""
        return self.object_mass_kg * 9.81 if self.force_n is None else self.force_n

    @property
    def workers(self) -> int:
        """Number of rollout workers actually used."""
        return self.num_workers or os.cpu_count() or 1

    def as_dict(self) -> dict:
        """All fields as a plain dict (JSON-ready)."""
        return dataclasses.asdict(self)
