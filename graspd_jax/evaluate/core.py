"""``evaluate``: every metric of the Grasp'D table plus MuJoCo rollouts, one record per grasp."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import hand as hand_lib
from graspd_jax import objects
from graspd_jax import sdf as sdf_lib
from graspd_jax.evaluate import decompose, metrics, simulate
from graspd_jax.evaluate.config import METRIC_FIELDS, EvalConfig

_FAR = 100.0  # m: wrist position substituted for non-finite grasps (no hand near the object)
_DIGITS = 9  # exact distances are rounded to 1e-9 m
_PAD = 4096  # interior point counts are padded to a power of two >= this (few recompilations)



@dataclass(frozen=True, eq=False)
class Metrics:
    """Per-grasp metrics of n grasps (numpy), names as in DESIGN.md's output schema.

    Attributes:
      contact_area_cm2: (n,) hand surface within ``contact_threshold_m`` of the object, cm^2.
      penetration_volume_cm3: (n,) object interior (grid cells) inside the hand, cm^3.
      max_penetration_mm: (n,) deepest hand point in the object or object point in the hand.
      epsilon: (n,) Q1, radius of the largest origin ball in the grasp wrench space hull.
      volume: (n,) 6-volume of that hull.
      sim_displacement_cm_mean: (n,) object displacement, mean over the six force directions.
      sim_displacement_cm_max: (n,) its max over the directions.
      sim_rotation_deg_max: (n,) object rotation, max over the directions.
      sim_success: (n,) bool, held in all six directions and not ``sim_start_fail``.
      sim_directions_held: (n,) float, how many of the six directions held (0..6).
      sim_start_fail: (n,) bool, failed the start check (hand–object penetration above
        ``max_initial_penetration_mm`` at the pregrasp, on the simulated geometry).
      pregrasp_penetration_mm: (n,) deepest hand–object MuJoCo contact at the pregrasp.
      sim_penetration_mm: (n,) deepest hand–object MuJoCo contact at the grasp pose (hand
        placed kinematically, object at rest; the geometry that is simulated).
      self_penetration_mm: (n,) deepest hand–hand MuJoCo contact at the grasp pose (the pairs
        the hand MJCF collides).
      fingertips_in_contact: (n,) float, fingertip bodies touching the object after the
        squeeze, before any pull.
      thresholds: every parameter used (EvalConfig fields plus derived values such as the
        interior spacing actually used, torque length and collision-part count).
      sim_displacement_cm_per_direction: (n, 6) object displacement per pull direction
        (``thresholds["sim_directions"]`` order), or None when not simulated (not a
        per-grasp scalar: kept out of ``arrays()`` / ``to_rows()``).
    Sim fields (``sim_*`` and the MuJoCo penetrations / contact count) are NaN, and the
    booleans False, when ``simulate=False`` (not measured); nothing else is ever NaN.
    """

    contact_area_cm2: np.ndarray
    penetration_volume_cm3: np.ndarray
    max_penetration_mm: np.ndarray
    epsilon: np.ndarray
    volume: np.ndarray
    sim_displacement_cm_mean: np.ndarray
    sim_displacement_cm_max: np.ndarray
    sim_rotation_deg_max: np.ndarray
    sim_success: np.ndarray
    sim_directions_held: np.ndarray
    sim_start_fail: np.ndarray
    pregrasp_penetration_mm: np.ndarray
    sim_penetration_mm: np.ndarray
    self_penetration_mm: np.ndarray
    fingertips_in_contact: np.ndarray
    thresholds: dict
    sim_displacement_cm_per_direction: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.contact_area_cm2.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Metrics):
            return NotImplemented
        return self.thresholds == other.thresholds and all(
            np.array_equal(getattr(self, f), getattr(other, f), equal_nan=True)
            for f in METRIC_FIELDS)

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-grasp fields as a dict of (n,) arrays."""
        return {f: getattr(self, f) for f in METRIC_FIELDS}

    def to_rows(self) -> list[dict]:
        """One dict per grasp: ``grasp`` index plus every metric as a Python scalar."""
        cols = self.arrays()
        return [{"grasp": i, **{k: v[i].item() for k, v in cols.items()}}
                for i in range(len(self))]


_INTERIOR_CHUNK = 4096
"""Interior points per hand-SDF evaluation: memory O(chunk x geoms x hull planes) per grasp
instead of O(M x ...) (M up to 2^19: 8 grasps of a 24 cm box peaked at 22.5 GB at once)."""


def interior_in_hand(hand, xpos, xmat, interior):
    """Interior points inside the hand (count) and the least hand SDF over them (),
    evaluated :data:`_INTERIOR_CHUNK` points at a time."""
    m = interior.shape[0]
    k = max(1, min(_INTERIOR_CHUNK, m))
    pad = (-m) % k
    if pad:
        interior = jnp.concatenate([interior, jnp.full((pad, 3), 10.0 * _FAR, interior.dtype)])

    def chunk(x):
        s = hand_lib.hand_sdf(hand, xpos, xmat, x)
        return jnp.sum(s < 0.0), jnp.min(s)

    counts, mins = jax.lax.map(chunk, interior.reshape(-1, k, 3))
    return jnp.sum(counts), jnp.min(mins)


def _analytic_one(hand, sdf, interior, qpos):
    """Distance terms of one grasp (JAX).

    Returns:
      points (P,3), sdf distance (P,), unit SDF normals (P,3), interior points inside the
      hand (count), max object-in-hand depth () (of the interior points, the surface samples
      and the sharp-edge samples).
    """
    with jax.named_scope("evaluate.analytic"):
        pts, _ = hand_lib.surface_points(hand, qpos)
        d, g = jax.vmap(sdf_lib.sdf_value_and_grad, in_axes=(None, 0))(sdf, pts)
        n = g / jnp.sqrt(jnp.sum(g * g, axis=-1, keepdims=True) + 1e-18)
        xpos, xmat = hand_lib.geom_poses(hand, qpos)
        count, in_hand_min = interior_in_hand(hand, xpos, xmat, interior)
        on_surface = hand_lib.hand_sdf(hand, xpos, xmat,
                                       jnp.concatenate([sdf.surface, sdf.edges]))
        depth = jnp.maximum(0.0, -jnp.minimum(in_hand_min, jnp.min(on_surface)))
        return pts, d, n, count, depth


@partial(jax.jit, static_argnames=("batch_size",))
def _analytic_batch(hand, sdf, interior, qpos, batch_size):
    return jax.lax.map(lambda q: _analytic_one(hand, sdf, interior, q), qpos,
                       batch_size=batch_size)


@dataclass(frozen=True)
class _ObjectData:
    interior: np.ndarray  # (M_padded,3), padding points far from everything
    num_interior: int  # M, the real interior points
    spacing: float
    centre: np.ndarray  # (3,) reference point for torques (centre of mass)
    torque_length: float
    band: float  # |sdf| below threshold + band is refined with the exact distance


_OBJECT_CACHE: dict[tuple, _ObjectData] = {}
_OBJECT_CACHE_SIZE = 8


def _object_data(obj, config: EvalConfig) -> _ObjectData:
    """Per-object precomputation (interior grid, centre, torque length), memoised in-process
    by mesh content and the parameters it depends on."""
    key = (obj.mesh.sha256, obj.mesh.vertices.shape, obj.mesh.faces.shape,
           float(obj.mesh.vertices.sum()), config.interior_spacing_m,
           config.max_interior_points, config.torque_length_m,
           tuple(np.asarray(obj.sdf.spacing).tolist()))
    if key not in _OBJECT_CACHE:
        if len(_OBJECT_CACHE) >= _OBJECT_CACHE_SIZE:
            _OBJECT_CACHE.pop(next(iter(_OBJECT_CACHE)))
        _OBJECT_CACHE[key] = _compute_object_data(obj, config)
    return _OBJECT_CACHE[key]


def _compute_object_data(obj, config: EvalConfig) -> _ObjectData:
    mesh = obj.mesh
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    interior, h = metrics.interior_grid(lo, hi, lambda x: sdf_lib.mesh_distance(mesh, x),
                                        config.interior_spacing_m, config.max_interior_points)
    count = len(interior)
    padded = max(_PAD, 1 << int(np.ceil(np.log2(max(len(interior), 1)))))
    interior = np.concatenate([interior, np.full((padded - len(interior), 3), 10.0 * _FAR)])
    centre, _, _ = simulate.object_inertia(mesh.vertices, mesh.faces, 1.0, mesh.watertight)
    radius = float(np.max(np.linalg.norm(mesh.vertices - centre, axis=1)))
    torque_length = radius if config.torque_length_m is None else config.torque_length_m
    band = 2.0 * float(np.max(np.asarray(obj.sdf.spacing)))
    return _ObjectData(interior=interior, num_interior=count, spacing=h, centre=centre,
                       torque_length=torque_length, band=band)


def internal_poses(grasps, hand, offset):
    """Input-frame grasps → sanitised internal-frame arrays and a finite mask.

    Returns:
      finite (n,), grasp wrist pos (n,3) and quat (n,4), pregrasp wrist pos and quat (the
      grasps' ``pregrasp_wrist_pos`` / ``pregrasp_wrist_quat`` when present, else the grasp
      wrist pose), [pregrasp, grasp, squeeze] joints (n,J) in the hand's joint order.
    """
    names = list(grasps.joint_names)
    missing = [n for n in hand.joint_names if n not in names]
    if missing or len(names) != len(hand.joint_names):
        raise ValueError(
            f"{hand.path}: the grasps are for another hand: they name {len(names)} joints "
            f"({', '.join(names[:3])}{', ...' if len(names) > 3 else ''}), this hand has "
            f"{len(hand.joint_names)} ({len(missing)} of them not in the grasps, e.g. "
            f"{missing[0] if missing else '-'})")
    order = [names.index(n) for n in hand.joint_names]
    joints = [np.asarray(getattr(grasps, f), np.float64)[:, order]
              for f in ("pregrasp_joints", "joints", "squeeze_joints")]
    pre_pos = getattr(grasps, "pregrasp_wrist_pos", None)
    pre_quat = getattr(grasps, "pregrasp_wrist_quat", None)
    poses = [(grasps.wrist_pos, grasps.wrist_quat),
             (grasps.wrist_pos if pre_pos is None else pre_pos,
              grasps.wrist_quat if pre_quat is None else pre_quat)]
    poses = [(np.asarray(p, np.float64) - offset, np.asarray(q, np.float64)) for p, q in poses]
    finite = np.ones(len(joints[0]), bool)
    for pos, quat in poses:
        norm = np.linalg.norm(np.nan_to_num(quat), axis=1)
        finite &= np.all(np.isfinite(pos), 1) & np.all(np.isfinite(quat), 1) & (norm > 1e-9)
    for j in joints:
        finite &= np.all(np.isfinite(j), 1)
    out = []
    for pos, quat in poses:
        norm = np.linalg.norm(np.nan_to_num(quat), axis=1)
        out.append(np.where(finite[:, None], np.nan_to_num(pos), _FAR))
        out.append(np.where(finite[:, None],
                            np.nan_to_num(quat) / np.maximum(norm, 1e-9)[:, None],
                            np.array([1.0, 0.0, 0.0, 0.0])))
    joints = [np.where(finite[:, None], np.nan_to_num(j), 0.0) for j in joints]
    return (finite, *out, joints)


def fingertip_names(hand) -> tuple[str, ...] | None:
    """``hand.fingertip_links`` as body names (indices into ``hand.link_names`` or names);
    ``None`` when the hand has none (the simulation then uses ``fingertip_suffix``)."""
    tips = getattr(hand, "fingertip_links", None)
    if tips is None:
        return None
    return tuple(hand.link_names[int(t)] if isinstance(t, (int, np.integer)) else str(t)
                 for t in tips)


def collision_parts(obj, config: EvalConfig) -> list:
    """The object's convex pieces: its ``collision_parts``, or (an object built without them)
    decomposed here with ``config``'s parameters."""
    parts = getattr(obj, "collision_parts", None)
    return decompose.collision_parts(obj.mesh, config) if parts is None else parts


def sim_scene(hand, obj, config: EvalConfig, parts: list | None = None) -> simulate.SimScene:
    """The MuJoCo scene the rollouts simulate: the hand and the object's convex pieces
    (``parts``; default :func:`collision_parts`)."""
    parts = collision_parts(obj, config) if parts is None else parts
    return simulate.build_scene(hand.path, hand.joint_names, parts, obj.mesh.vertices,
                                obj.mesh.faces, obj.mesh.watertight, config,
                                fingertip_bodies=fingertip_names(hand))


def evaluate(hand, obj, grasps, *, config: EvalConfig | None = None) -> Metrics:
    """Scores grasps of one object with the analytic metrics and the MuJoCo rollouts.

    Args:
      hand: the :class:`graspd_jax.hand.Hand` the grasps are for.
      obj: the :class:`graspd_jax.objects.GraspObject`.
      grasps: :class:`graspd_jax.optim.optimizer.Grasps` (poses in the input mesh frame; any object
        with the same fields works), n grasps; optional ``pregrasp_wrist_pos`` (n,3) /
        ``pregrasp_wrist_quat`` (n,4), where the simulated approach starts (default: the grasp
        wrist pose).
      config: thresholds and parameters (``None``: the defaults).

    Returns:
      :class:`Metrics`, one entry per grasp. Non-finite grasps are scored as "no hand near the
      object": zero contact, zero penetration, epsilon 0, failing rollouts with finite
      displacement.
    """
    config = EvalConfig() if config is None else config
    n = len(grasps.wrist_pos)
    finite, pos, quat, pre_pos, pre_quat, (pre, gra, squ) = internal_poses(
        grasps, hand, obj.mesh.offset)
    od = _object_data(obj, config)

    # --- distance terms (JAX, batched) ---
    qpos = np.concatenate([pos, quat, gra], axis=1).astype(np.float32)
    if n:
        pts, d, normals, count, depth = (np.asarray(x, np.float64) for x in _analytic_batch(
            hand, obj.sdf, jnp.asarray(od.interior, jnp.float32), jnp.asarray(qpos),
            batch_size=max(1, min(config.batch_size, n))))
    else:
        pts = normals = np.zeros((0, 0, 3))
        d = np.zeros((0, 0))
        count = depth = np.zeros(0)
    thr = config.contact_threshold_m
    near = d < thr + od.band  # refine near-surface and penetrating samples exactly
    d_exact = d.copy()
    if np.any(near):
        # libigl's result jitters by ~1 ulp between calls; nanometre rounding makes the metrics
        # reproducible (evaluating the same grasps twice gives identical numbers).
        d_exact[near] = np.round(objects.surface_distance(obj, pts[near]), _DIGITS)
    area = np.asarray(hand.point_area, np.float64)
    in_contact = np.abs(d_exact) <= thr
    ca = np.sum(np.where(in_contact, area[None, :], 0.0), axis=1) * 1e4
    iv = count * od.spacing**3 * 1e6
    pen_hand = np.maximum(0.0, np.max(-d_exact, axis=1, initial=0.0))
    pen = np.maximum(pen_hand, depth) * 1e3

    # --- wrench space (numpy / qhull) ---
    eps = np.zeros(n)
    vol = np.zeros(n)
    for i in range(n):
        m = in_contact[i]
        cpts = pts[i][m] - d_exact[i][m][:, None] * normals[i][m] - od.centre
        eps[i], vol[i] = metrics.q1_metrics(
            cpts, normals[i][m], mu=config.friction_mu, num_edges=config.num_cone_edges,
            torque_length=od.torque_length, max_contacts=config.max_contacts)

    ca, iv, pen = (np.where(finite, x, 0.0) for x in (ca, iv, pen))
    eps, vol = np.where(finite, eps, 0.0), np.where(finite, vol, 0.0)

    # --- rollouts ---
    thresholds = config.as_dict()
    sch = simulate.schedule(config)
    thresholds.update(interior_spacing_used_m=od.spacing, interior_points=od.num_interior,
                      torque_length_used_m=od.torque_length,
                      force_used_n=config.force, contact_definition="|d| <= contact_threshold_m",
                      sim_reference="object pose at the start, before the fingers close",
                      sim_directions="+x,-x,+y,-y,+z,-z", sim_gravity="off",
                      sim_simulator_used=config.simulator_used if config.simulate else None,
                      sim_steps=dict(grasp=[sch.grasp_waypoints, sch.grasp_substeps],
                                     squeeze=[sch.squeeze_waypoints, sch.squeeze_substeps],
                                     pull=[sch.checks, sch.check_steps]))
    nan = np.full(n, np.nan)
    sim_fields = dict(sim_displacement_cm_mean=nan, sim_displacement_cm_max=nan,
                      sim_rotation_deg_max=nan, sim_success=np.zeros(n, bool),
                      sim_directions_held=nan, sim_start_fail=np.zeros(n, bool),
                      pregrasp_penetration_mm=nan, sim_penetration_mm=nan,
                      self_penetration_mm=nan, fingertips_in_contact=nan)
    per_direction = None
    if config.simulate:
        parts = collision_parts(obj, config)
        thresholds.update(collision_parts=len(parts))
        scene = sim_scene(hand, obj, config, parts)
        sim = simulate.simulate(scene, pos, quat, pre, gra, squ, config=config,
                                pregrasp_wrist_pos=pre_pos, pregrasp_wrist_quat=pre_quat,
                                penetration_mm=pen)
        disp, rot = sim.displacement_cm, sim.rotation_deg
        zero = np.where(finite, 1.0, 0.0)  # non-finite grasps: no hand near the object
        sim_fields = dict(
            sim_displacement_cm_mean=disp.mean(axis=1), sim_displacement_cm_max=disp.max(axis=1),
            sim_rotation_deg_max=rot.max(axis=1), sim_success=sim.success & finite,
            sim_directions_held=sim.held.sum(axis=1).astype(np.float64),
            sim_start_fail=sim.start_fail & finite,
            pregrasp_penetration_mm=sim.pregrasp_penetration_mm * zero,
            sim_penetration_mm=sim.penetration_mm * zero,
            self_penetration_mm=sim.self_penetration_mm * zero,
            fingertips_in_contact=sim.fingertips_in_contact.astype(np.float64) * zero)
        per_direction = np.asarray(disp, np.float64)
        if sim.verification is not None:
            thresholds.update(sim_verification=sim.verification)
    sim_fields["sim_success"] = np.asarray(sim_fields["sim_success"], bool)
    sim_fields["sim_start_fail"] = np.asarray(sim_fields["sim_start_fail"], bool)
    return Metrics(contact_area_cm2=ca, penetration_volume_cm3=iv, max_penetration_mm=pen,
                   epsilon=eps, volume=vol, **sim_fields, thresholds=thresholds,
                   sim_displacement_cm_per_direction=per_direction)
