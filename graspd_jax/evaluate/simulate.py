"""MuJoCo CPU rollouts of grasps: the DexGraspBench / BODex force-closure test.

The protocol (defaults of :class:`EvalConfig`, ``protocol="dexgraspbench"``; one object and
one compiled model for all its grasps):

  * Scene: the hand MJCF with its own collision bits, ``<exclude>`` s and contact pairs
    (hand–hand contacts are whatever the MJCF collides), its own actuators (by joint or by
    tendon) and impratio; gravity off; timestep 4 ms, implicitfast, elliptic cones, noslip 2
    iterations; every geom of the hand and of the object gets friction 0.6 sliding /
    0.02 torsional / 0.0001 rolling and condim 4 (MuJoCo combines two geoms by max, so no
    geom may keep its own). Hand geoms get solref (0.005, 1) / solimp (0.5, 0.99, 0.0001),
    the object keeps MuJoCo's defaults (as DexGraspBench does).
  * Wrist: the hand root keeps its free joint and is welded to a separate mocap body
    (DexGraspBench's weld, solimp (0.9, 0.95, 0.001, 0.5, 2)); ``wrist_mount="mocap"`` makes
    the root itself the mocap body instead.
  * Object: a free body of 0.1 kg, inertia of its solid mesh (hull if not watertight), body
    frame at its centre of mass, at rest, identity orientation; it collides through its
    convex hull if convex, else through its CoACD parts (:mod:`decompose`).
  * Start: hand at the pregrasp joints, wrist (free root and mocap) at the pregrasp wrist pose
    (the grasp pose when the grasps have none), ``mj_forward``. A hand–object contact deeper
    than 10 mm (MuJoCo contact ``dist``) fails the grasp outright (``start_fail``).
  * Approach, pregrasp → grasp: 10 waypoints, each held for 10 steps: wrist mocap pose
    interpolated linearly in position and by slerp in orientation, finger position targets
    (actuator lengths at the joint configurations, so tendon actuators get J1 + J2) linearly;
    waypoint k of 10 is the fraction k/10 (the last is the grasp).
  * Squeeze, grasp → squeeze: the same, 10 × 10 steps, wrist held at the grasp pose.
  * Pull: six rollouts continuing from there (one per direction +x, -x, +y, -y, +z, -z, world
    axes = the object's internal frame), a constant 1 N force on the object's centre of mass,
    targets held at squeeze, for up to 10 × 50 steps; after every 50 steps (0.2 s) the object
    pose is tested against its pose at the start: moved < 5 cm and rotated < 15°. The first
    failing check ends that direction's test; its displacement / rotation are those of that
    check (else of the last check). Success: not ``start_fail`` and every direction held.

Each direction's rollout re-runs the closing phase from the start state, as DexGraspBench does
(the six closings are identical), so the solver's warm start is never reset mid-trajectory;
the object trajectory is post-processed at the check times (the test reads only those poses).

Measurements on the simulated geometry (hand placed kinematically, object at rest,
``mj_forward``, contact distances): deepest hand–object and hand–hand penetration at the grasp
pose and at the pregrasp; fingertip bodies touching the object after the squeeze.

``EvalConfig.legacy()`` gives the earlier parameters (see there). Rollouts run on all cores,
either through ``mujoco.rollout`` (C threads) or worker processes; or, with
``EvalConfig(simulator="mjx")``, batched in MJX on JAX's device (:mod:`simulate_mjx`, which
lists how its model deviates from this one), the measurements above staying in MuJoCo C.
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import dataclasses
import multiprocessing as mp
import pickle
from collections.abc import Sequence

import mujoco
import numpy as np
import trimesh
from mujoco import rollout as mj_rollout

from graspd_jax.evaluate.config import EvalConfig

DIRECTIONS = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
"""(6,3) directions of the external force, in this order."""

OBJECT_BODY = "graspd_object"
MOCAP_BODY = "graspd_wrist_mocap"
WELD_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
"""solimp of the mocap–root weld (DexGraspBench's); its solref is MuJoCo's default."""
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
# rollout's initial state is FULLPHYSICS (no mocap): the wrist pose travels with the controls.
_CONTROL = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
            | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
_FAR = 100.0  # m: where the wrist of a non-finite grasp is put (no hand near the object)
_CHUNK_BYTES = 256 * 2**20  # bound on one rollout call's control + state arrays


@dataclasses.dataclass(frozen=True)
class SimResult:
    """Rollout outcomes and simulated-geometry measurements of n grasps.

    Attributes:
      displacement_cm: (n, 6) object displacement per force direction (``DIRECTIONS`` order),
        at the first failing check or the last one.
      rotation_deg: (n, 6) object rotation angle per direction, at the same check.
      held: (n, 6) bool, every check of that direction passed.
      success: (n,) bool: held in all six directions, finite and not ``start_fail``.
      start_fail: (n,) bool: failed the start check (see ``EvalConfig.start_check``).
      pregrasp_penetration_mm: (n,) deepest hand–object contact at the pregrasp.
      penetration_mm: (n,) deepest hand–object contact at the grasp pose.
      self_penetration_mm: (n,) deepest hand–hand contact at the grasp pose.
      fingertips_in_contact: (n,) int, fingertip bodies touching the object after the squeeze.
      verification: with MJX and ``config.verify_fraction > 0``, :func:`agreement` of the MJX
        outcomes of a random subset against MuJoCo C's, plus the ``indices`` re-simulated;
        else None.
    """

    displacement_cm: np.ndarray
    rotation_deg: np.ndarray
    held: np.ndarray
    success: np.ndarray
    start_fail: np.ndarray
    pregrasp_penetration_mm: np.ndarray
    penetration_mm: np.ndarray
    self_penetration_mm: np.ndarray
    fingertips_in_contact: np.ndarray
    verification: dict | None = None


def cohen_kappa(a: np.ndarray, b: np.ndarray) -> float | None:
    """Cohen's kappa of two boolean verdict arrays (None when empty or when chance agreement
    is 1: both constant and equal)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if len(a) == 0:
        return None
    pa, pb = float(np.mean(a)), float(np.mean(b))
    chance = pa * pb + (1 - pa) * (1 - pb)
    return None if chance >= 1.0 else (float(np.mean(a == b)) - chance) / (1 - chance)


def agreement(test: SimResult, reference: SimResult) -> dict:
    """How far the outcomes of the same grasps under two simulators agree (JSON-ready).

    Returns:
      grasps; success_agree (grasps with the same success flag) and its fraction
      success_agreement; kappa (Cohen's, of the success flags); confusion: both_success,
      reference_only (the reference held, the tested one did not), test_only, both_fail;
      direction_agreement (fraction of the (grasp, direction) held flags that agree);
      displacement_diff_cm_max / _mean per direction (``DIRECTIONS`` order, |test -
      reference| at each one's recorded check, over
      the grasps with finite values); disagree: indices of the grasps whose success differs.
    """
    a, b = np.asarray(test.success, bool), np.asarray(reference.success, bool)
    n = len(a)
    diff = np.abs(np.asarray(test.displacement_cm) - np.asarray(reference.displacement_cm))
    diff = np.where(np.isfinite(diff), diff, np.nan)
    big = np.finfo(np.float64).max / 2  # the non-finite stand-in of the checks
    diff = np.where((np.asarray(test.displacement_cm) > big)
                    | (np.asarray(reference.displacement_cm) > big), np.nan, diff)

    def per_dir(f):
        if n == 0:
            return [None] * len(DIRECTIONS)
        with np.errstate(all="ignore"):
            v = f(diff, axis=0)
        return [None if not np.isfinite(x) else float(x) for x in v]

    return {
        "grasps": int(n), "success_agree": int(np.sum(a == b)),
        "success_agreement": float(np.mean(a == b)) if n else None,
        "kappa": cohen_kappa(a, b), "both_success": int(np.sum(a & b)),
        "reference_only": int(np.sum(~a & b)),
        "test_only": int(np.sum(a & ~b)), "both_fail": int(np.sum(~a & ~b)),
        "direction_agreement": float(np.mean(np.asarray(test.held) == np.asarray(
            reference.held))) if n else None,
        "displacement_diff_cm_max": per_dir(np.nanmax),
        "displacement_diff_cm_mean": per_dir(np.nanmean),
        "disagree": np.flatnonzero(a != b).tolist(),
    }


@dataclasses.dataclass(frozen=True)
class SimScene:
    """A compiled hand + object model and the indices the rollouts need.

    Attributes:
      model: the MjModel (object a free body; hand root welded to a mocap body or itself one).
      hand_qposadr: (J,) qpos address of each finger joint, hand joint order.
      root_qposadr: qpos address of the hand root's free joint; -1 when the root is the mocap
        body (``wrist_mount="mocap"``).
      mocap_id: index of the wrist's mocap body in ``mocap_pos`` / ``mocap_quat``.
      object_qposadr: qpos address of the object's free joint.
      object_body: body id of the object.
      object_com: (3,) object centre of mass, internal frame (its body frame origin).
      hand_body: (nbody,) bool, the bodies of the hand (the root's subtree).
      fingertip_bodies: (F,) body ids of the fingertips.
      mjx_model: the same scene adapted to MJX (:func:`mjx_variant`; same bodies, joints,
        actuators and qpos layout, collision geometry as listed there), built when
        ``config.simulator == "mjx"``; else None.
      mjx_spec: the spec ``mjx_model`` was compiled from (for :func:`cull_hand_pairs`).
    """

    model: mujoco.MjModel
    hand_qposadr: np.ndarray
    root_qposadr: int
    mocap_id: int
    object_qposadr: int
    object_body: int
    object_com: np.ndarray
    hand_body: np.ndarray
    fingertip_bodies: np.ndarray
    mjx_model: mujoco.MjModel | None = None
    mjx_spec: mujoco.MjSpec | None = dataclasses.field(default=None, repr=False, compare=False)


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Step counts of the protocol (derived from ``EvalConfig``).

    Attributes:
      grasp_waypoints, grasp_substeps: pregrasp → grasp targets and steps each is held.
      squeeze_waypoints, squeeze_substeps: grasp → squeeze.
      checks, check_steps: pull tests and steps between them (the first after check_steps).
    """

    grasp_waypoints: int
    grasp_substeps: int
    squeeze_waypoints: int
    squeeze_substeps: int
    checks: int
    check_steps: int

    @property
    def close_steps(self) -> int:
        return (self.grasp_waypoints * self.grasp_substeps
                + self.squeeze_waypoints * self.squeeze_substeps)

    @property
    def pull_steps(self) -> int:
        return self.checks * self.check_steps


def schedule(config: EvalConfig) -> Schedule:
    """The protocol's step counts: waypoints × steps per phase, checks × steps of the pull."""
    dt = config.timestep_s

    def phase(time_s):
        if config.close_waypoints is None:
            return max(1, round(time_s / dt)), 1
        w = max(1, int(config.close_waypoints))
        return w, max(1, round(time_s / (dt * w)))

    gw, gs = phase(config.grasp_time_s)
    sw, ss = phase(config.squeeze_time_s)
    if config.check_interval_s is None:
        checks, steps = 1, max(1, round(config.force_time_s / dt))
    else:
        steps = max(1, round(config.check_interval_s / dt))
        checks = max(1, round(config.force_time_s / config.check_interval_s))
    return Schedule(gw, gs, sw, ss, checks, steps)


def object_inertia(mesh_vertices: np.ndarray, mesh_faces: np.ndarray, mass: float,
                   watertight: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre of mass and principal inertia of the solid object of the given mass.

    The solid is the mesh when watertight with positive volume, else its convex hull.

    Returns:
      com (3,), principal moments (3,), principal axes quaternion (4,) wxyz.
    """
    tm = trimesh.Trimesh(mesh_vertices, mesh_faces, process=False)
    if not (watertight and tm.volume > 0):
        tm = tm.convex_hull
    com = np.asarray(tm.center_mass, np.float64)
    inertia = np.asarray(tm.moment_inertia, np.float64) * (mass / tm.mass)
    quat = np.zeros(4)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes).ravel())
    return com, np.maximum(moments, 1e-12), quat


def _enum(kind, prefix: str, name: str):
    return getattr(kind, f"{prefix}{name.upper()}")


def build_scene(
    hand_path: str,
    joint_names: tuple[str, ...],
    parts: list[np.ndarray],
    mesh_vertices: np.ndarray,
    mesh_faces: np.ndarray,
    watertight: bool,
    config: EvalConfig,
    *,
    fingertip_bodies: Sequence[str] | None = None,
) -> SimScene:
    """Builds the simulation model of one object with the hand.

    Args:
      hand_path: MJCF of the hand, with one free joint on its root body (a child of world).
      joint_names: (J,) finger joint names in the grasps' joint order.
      parts: convex collision pieces (V_i,3), internal frame (see ``decompose``).
      mesh_vertices, mesh_faces, watertight: the object mesh (for mass properties).
      config: simulation parameters.
      fingertip_bodies: names of the fingertip bodies; ``None``: the hand bodies whose name
        ends with ``config.fingertip_suffix``.

    Returns:
      the :class:`SimScene`.
    """
    spec = mujoco.MjSpec.from_file(hand_path)
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise ValueError(f"{hand_path}: expected one free joint (the hand root), found {len(free)}")
    root = free[0].parent
    if not root.name:
        root.name = "graspd_hand_root"
    root_name = root.name
    opt = spec.option
    opt.gravity = [0.0, 0.0, 0.0]
    opt.timestep = config.timestep_s
    if config.integrator is not None:
        opt.integrator = _enum(mujoco.mjtIntegrator, "mjINT_", config.integrator)
    if config.cone is not None:
        opt.cone = _enum(mujoco.mjtCone, "mjCONE_", config.cone)
    if config.noslip_iterations is not None:
        opt.noslip_iterations = int(config.noslip_iterations)
    if config.impratio is not None:
        opt.impratio = float(config.impratio)

    friction = [config.friction, config.torsional_friction, config.rolling_friction]
    solref, solimp = None, None
    contype = conaffinity = 0
    for g in spec.geoms:
        g.friction = friction
        g.condim = config.condim
        if config.hand_solref is not None:
            g.solref[:2] = config.hand_solref[:2]
        if config.hand_solimp is not None:
            g.solimp[:3] = config.hand_solimp[:3]
        if g.contype or g.conaffinity:
            solref, solimp = list(g.solref), list(g.solimp)
            contype |= int(g.conaffinity)  # the object collides with every colliding hand geom
            conaffinity |= int(g.contype)
    for p in spec.pairs:
        p.friction = [config.friction, config.friction, config.torsional_friction,
                      config.rolling_friction, config.rolling_friction]
        p.condim = config.condim
    if config.object_solref is not None:
        solref = list(config.object_solref)
    if config.object_solimp is not None:
        solimp = list(config.object_solimp)

    if config.wrist_mount == "mocap":
        spec.delete(free[0])
        root.mocap = True
    else:
        spec.worldbody.add_body(name=MOCAP_BODY, mocap=True)
        eq = spec.add_equality(name="graspd_wrist_weld", type=mujoco.mjtEq.mjEQ_WELD,
                               objtype=mujoco.mjtObj.mjOBJ_BODY, name1=MOCAP_BODY,
                               name2=root_name)
        data = np.zeros(len(eq.data))  # anchor (3), relpose pos (3) + quat (4), torquescale
        data[6], data[10] = 1.0, 1.0  # identity relative pose: root pose = mocap pose
        eq.data = data
        eq.solimp = list(WELD_SOLIMP)

    com, diag, iquat = object_inertia(mesh_vertices, mesh_faces, config.object_mass_kg,
                                      watertight)
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=com)
    body.add_freejoint(name=f"{OBJECT_BODY}_root")
    body.explicitinertial = True
    body.mass = config.object_mass_kg
    body.inertia = diag
    body.ipos = [0.0, 0.0, 0.0]
    body.iquat = iquat
    for i, verts in enumerate(parts):
        spec.add_mesh(name=f"{OBJECT_BODY}_part{i}", uservert=(verts - com).ravel())
        geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{OBJECT_BODY}_part{i}",
                             contype=contype or 1, conaffinity=conaffinity or 1,
                             condim=config.condim, margin=0.0, gap=0.0, friction=friction)
        if solref is not None:
            geom.solref[:2] = solref[:2]
        if solimp is not None:
            geom.solimp[:3] = solimp[:3]
    cylinders = []
    for i, g in enumerate(spec.geoms):
        if g.type == mujoco.mjtGeom.mjGEOM_CYLINDER and (g.contype or g.conaffinity):
            if not g.name:
                g.name = f"graspd_cylinder{i}"
            cylinders.append(g.name)
    mjx_spec = spec.copy() if config.simulator_used == "mjx" else None  # before compiling
    model = spec.compile()
    mjx_model = None if mjx_spec is None else mjx_variant(mjx_spec, model, cylinders, config)

    qposadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in joint_names], np.int64)
    obj = model.body(OBJECT_BODY).id
    root_id = model.body(root_name).id
    if config.wrist_mount == "mocap":
        root_qposadr, mocap_body = -1, root_id
    else:
        root_qposadr = int(model.jnt_qposadr[model.body_jntadr[root_id]])
        mocap_body = model.body(MOCAP_BODY).id
    hand_body = np.asarray(model.body_rootid == root_id)
    names = [model.body(b).name for b in range(model.nbody)]
    if fingertip_bodies is None:
        tips = [b for b in range(model.nbody)
                if hand_body[b] and names[b].endswith(config.fingertip_suffix)]
    else:
        missing = [t for t in fingertip_bodies if t not in names]
        if missing:
            raise ValueError(f"{hand_path}: fingertip bodies {missing} not in the hand")
        tips = [names.index(t) for t in fingertip_bodies]
    return SimScene(model=model, hand_qposadr=qposadr, root_qposadr=root_qposadr,
                    mocap_id=int(model.body_mocapid[mocap_body]),
                    object_qposadr=int(model.jnt_qposadr[model.body_jntadr[obj]]),
                    object_body=obj, object_com=com, hand_body=hand_body,
                    fingertip_bodies=np.asarray(tips, np.int64), mjx_model=mjx_model,
                    mjx_spec=mjx_spec)


def near_hand_pairs(scene: SimScene, model: mujoco.MjModel, joint_sets: Sequence[np.ndarray],
                    margin: float) -> set[tuple[int, int]]:
    """Hand–hand body pairs that come within ``margin`` m at any of the finger configurations.

    Args:
      scene: gives the hand's joint addresses and bodies.
      model: the scene's model to measure on (``scene.model`` or ``scene.mjx_model``).
      joint_sets: arrays (n, J) of finger joints, hand joint order (every row is measured).
      margin: distance, m.

    Returns:
      {(body a, body b)} with a < b, both hand bodies, some of their geoms closer than
      ``margin`` (MuJoCo C's collision with every geom's margin set to ``margin``: its
      broadphase, bit masks and ``<exclude>`` s apply as in the rollouts).
    """
    m = copy.deepcopy(model)
    m.geom_margin[:] = margin
    d = mujoco.MjData(m)
    hand = scene.hand_body
    near: set[tuple[int, int]] = set()
    for joints in joint_sets:
        for q in np.asarray(joints, np.float64):
            mujoco.mj_resetData(m, d)
            d.qpos[scene.hand_qposadr] = q
            a = scene.object_qposadr
            d.qpos[a:a + 3] = 1e3  # the object far away: hand–hand pairs alone
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            for k in range(d.ncon):
                b1, b2 = (int(m.geom_bodyid[g]) for g in (d.contact[k].geom1,
                                                          d.contact[k].geom2))
                if hand[b1] and hand[b2] and b1 != b2:
                    near.add((min(b1, b2), max(b1, b2)))
    return near


def path_joint_sets(pregrasp: np.ndarray, grasp: np.ndarray, squeeze: np.ndarray,
                    samples: int = 4) -> list[np.ndarray]:
    """Finger configurations along the protocol's straight pregrasp → grasp → squeeze path:
    ``samples`` + 1 points of each leg, (n, J) each."""
    u = np.linspace(0.0, 1.0, samples + 1)
    return ([pregrasp + t * (grasp - pregrasp) for t in u]
            + [grasp + t * (squeeze - grasp) for t in u[1:]])


def cull_hand_pairs(scene: SimScene, joint_sets: Sequence[np.ndarray],
                    margin: float) -> mujoco.MjModel:
    """``scene.mjx_model`` with every hand–hand body pair that :func:`near_hand_pairs` does
    not find excluded (``<exclude>``); bodies, joints, qpos layout and every other pair as
    before. The unnamed bodies' pairs stay."""
    if scene.mjx_spec is None:
        raise ValueError("the scene has no MJX spec: build it with simulator='mjx'")
    m = scene.mjx_model
    near = near_hand_pairs(scene, m, joint_sets, margin)
    spec = scene.mjx_spec.copy()
    bodies = [b for b in range(m.nbody) if scene.hand_body[b] and m.body(b).name]
    for i, a in enumerate(bodies):
        for b in bodies[i + 1:]:
            if (a, b) not in near:
                spec.add_exclude(bodyname1=m.body(a).name, bodyname2=m.body(b).name)
    return spec.compile()


def _prism(radius: float, half_length: float, sides: int) -> np.ndarray:
    """(2 sides, 3) vertices of the regular prism inscribed in a z-axis cylinder."""
    a = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    return np.concatenate([np.c_[ring, np.full(sides, -half_length)],
                           np.c_[ring, np.full(sides, half_length)]])


def mjx_variant(spec: mujoco.MjSpec, model: mujoco.MjModel, cylinders: Sequence[str],
                config: EvalConfig) -> mujoco.MjModel:
    """The scene adapted to what MJX's JAX pipeline supports (MuJoCo 3.17), compiled.

    ``spec`` is a copy of the scene's spec taken before it was compiled into ``model`` (it is
    modified here); ``cylinders`` names its colliding cylinder geoms.

    Bodies, joints, actuators, equality, options and the qpos / qvel / ctrl layout are those
    of ``model``; only collision geometry and one option change:

      * every colliding cylinder (MJX has no cylinder–mesh or cylinder–box collision) stops
        colliding and a massless mesh geom, the regular prism of ``config.mjx_cylinder_sides``
        sides inscribed in it (same pose, contact parameters and collision bits), collides in
        its place (the body's inertia is unchanged);
      * every mesh collides through a convex hull of at most ``config.mjx_hull_vertices``
        vertices (MuJoCo's ``maxhullvert``; MJX's mesh–mesh test costs the product of the two
        hulls' edge counts, and the Shadow Hand's fingertip hulls have ~1100 vertices);
      * margins and gaps are zeroed (MJX rejects them on mesh pairs; the protocol's are 0);
      * ``noslip_iterations`` is 0 (MJX has no noslip solver) and ``ls_iterations`` is
        ``config.mjx_ls_iterations`` (when set).
    """
    s = spec
    s.option.noslip_iterations = 0
    if config.mjx_ls_iterations is not None:
        s.option.ls_iterations = int(config.mjx_ls_iterations)
    for name in cylinders:
        g = next(x for x in s.geoms if x.name == name)
        gid = model.geom(name).id
        r, h = model.geom_size[gid, :2]
        mesh = f"{name}_prism"
        s.add_mesh(name=mesh, uservert=_prism(r, h, config.mjx_cylinder_sides).ravel())
        g.parent.add_geom(
            name=f"{name}_mjx", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh,
            pos=model.geom_pos[gid], quat=model.geom_quat[gid], contype=g.contype,
            conaffinity=g.conaffinity, condim=g.condim, friction=list(g.friction),
            solref=list(g.solref), solimp=list(g.solimp), solmix=g.solmix,
            priority=g.priority, group=g.group, density=0.0, mass=0.0)
        g.contype = g.conaffinity = 0
    for m in s.meshes:
        m.maxhullvert = int(config.mjx_hull_vertices)
    for g in s.geoms:
        g.margin = g.gap = 0.0
    return s.compile()


def _sanitize(wrist_pos, wrist_quat, joints_sets):
    """Non-finite grasps → wrist far away, identity rotation, zero joints; finite mask."""
    finite = np.ones(len(wrist_pos[0]), bool)
    for p in wrist_pos:
        finite &= np.all(np.isfinite(p), 1)
    norms = []
    for q in wrist_quat:
        norm = np.linalg.norm(np.nan_to_num(q), axis=1)
        finite &= np.all(np.isfinite(q), 1) & (norm > 1e-9)
        norms.append(norm)
    for j in joints_sets:
        finite &= np.all(np.isfinite(j), 1)
    pos = [np.where(finite[:, None], np.nan_to_num(p), _FAR) for p in wrist_pos]
    quat = [np.where(finite[:, None], np.nan_to_num(q) / np.maximum(n, 1e-9)[:, None],
                     np.array([1.0, 0, 0, 0])) for q, n in zip(wrist_quat, norms)]
    joints_sets = [np.where(finite[:, None], np.nan_to_num(j), 0.0) for j in joints_sets]
    return finite, pos, quat, joints_sets


def place(scene: SimScene, data: mujoco.MjData, pos, quat, joints) -> None:
    """Resets ``data`` to the hand at (wrist pose, finger joints), object at rest at its start
    pose, and runs ``mj_forward`` (contacts included)."""
    m = scene.model
    mujoco.mj_resetData(m, data)
    data.qpos[scene.hand_qposadr] = joints
    if scene.root_qposadr >= 0:
        data.qpos[scene.root_qposadr:scene.root_qposadr + 3] = pos
        data.qpos[scene.root_qposadr + 3:scene.root_qposadr + 7] = quat
    data.mocap_pos[scene.mocap_id] = pos
    data.mocap_quat[scene.mocap_id] = quat
    a = scene.object_qposadr
    data.qpos[a:a + 3] = scene.object_com
    data.qpos[a + 3:a + 7] = [1.0, 0, 0, 0]
    mujoco.mj_forward(m, data)


def contact_depths(scene: SimScene, data: mujoco.MjData) -> tuple[float, float, int]:
    """Penetrations and fingertip contacts of the contacts in ``data`` (after mj_forward).

    Returns:
      (deepest hand–object penetration m, deepest hand–hand penetration m, number of
      fingertip bodies with a contact with the object); depths are >= 0.
    """
    n = data.ncon
    if n == 0:
        return 0.0, 0.0, 0
    geom = np.asarray(data.contact.geom[:n])
    dist = np.asarray(data.contact.dist[:n])
    body = scene.model.geom_bodyid[geom]
    hand = scene.hand_body[body]
    obj = body == scene.object_body
    ho = (hand[:, 0] & obj[:, 1]) | (hand[:, 1] & obj[:, 0])
    hh = hand[:, 0] & hand[:, 1]
    ho_depth = float(max(0.0, np.max(-dist[ho], initial=0.0)))
    hh_depth = float(max(0.0, np.max(-dist[hh], initial=0.0)))
    hand_side = np.where(obj[:, 1], body[:, 0], body[:, 1])[ho]
    tips = int(np.isin(scene.fingertip_bodies, hand_side).sum())
    return ho_depth, hh_depth, tips


def controls(scene: SimScene, data: mujoco.MjData, joints: np.ndarray) -> np.ndarray:
    """Actuator targets at the given finger joints: actuator lengths (joint or tendon
    transmission, e.g. J1 + J2 for a coupling tendon), not clipped (MuJoCo clamps ctrl)."""
    m = scene.model
    out = np.empty((len(joints), m.nu))
    for i, q in enumerate(joints):
        mujoco.mj_resetData(m, data)
        data.qpos[scene.hand_qposadr] = q
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        mujoco.mj_tendon(m, data)
        mujoco.mj_transmission(m, data)
        out[i] = data.actuator_length
    return out


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (wxyz), shortest arc.

    Args:
      q0, q1: (n,4); t: (W,) fractions.

    Returns:
      (n, W, 4) unit quaternions.
    """
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)[:, None]
    sin = np.sin(theta)
    small = sin < 1e-9
    t = np.asarray(t, np.float64)[None, :]
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, sin))
    w1 = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, sin))
    q = w0[..., None] * q0[:, None, :] + w1[..., None] * q1[:, None, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def targets(start, end, waypoints, substeps):
    """(n, waypoints * substeps, k): straight interpolation, waypoint i = (i+1)/waypoints."""
    s = (np.arange(1, waypoints + 1) / waypoints)[None, :, None]
    way = start[:, None, :] + s * (end - start)[:, None, :]
    return np.repeat(way, substeps, axis=1)


def controls_array(model, sch: Schedule, u_pre, u_gra, u_squ, pos_pre, quat_pre, pos, quat,
                    mocap_id, obj_body, force, pulls: bool = True) -> np.ndarray:
    """(n, 6, nstep, ncontrol) open-loop controls (ctrl, xfrc_applied, mocap pos and quat);
    mocap bodies other than the wrist's stay at their model pose. ``pulls=False``: the
    (n, nstep, ncontrol) controls with no force (one rollout a grasp)."""
    n = len(u_pre)
    ncontrol = mujoco.mj_stateSize(model, _CONTROL)
    nclose, nstep = sch.close_steps, sch.close_steps + sch.pull_steps
    c = np.zeros((n, nstep, ncontrol))
    g = sch.grasp_waypoints * sch.grasp_substeps
    c[:, :g, :model.nu] = targets(u_pre, u_gra, sch.grasp_waypoints, sch.grasp_substeps)
    c[:, g:nclose, :model.nu] = targets(u_gra, u_squ, sch.squeeze_waypoints,
                                         sch.squeeze_substeps)
    c[:, nclose:, :model.nu] = u_squ[:, None, :]
    mp_at = model.nu + 6 * model.nbody
    mq_at = mp_at + 3 * model.nmocap
    pos_path = targets(pos_pre, pos, sch.grasp_waypoints, sch.grasp_substeps)
    quat_path = np.repeat(slerp(quat_pre, quat, np.arange(1, sch.grasp_waypoints + 1)
                                / sch.grasp_waypoints), sch.grasp_substeps, axis=1)
    bodies = np.flatnonzero(model.body_mocapid >= 0)
    rest_pos, rest_quat = np.zeros((model.nmocap, 3)), np.zeros((model.nmocap, 4))
    rest_pos[model.body_mocapid[bodies]] = model.body_pos[bodies]
    rest_quat[model.body_mocapid[bodies]] = model.body_quat[bodies]
    c[:, :, mp_at:mq_at] = rest_pos.ravel()
    c[:, :, mq_at:mq_at + 4 * model.nmocap] = rest_quat.ravel()
    wp = slice(mp_at + 3 * mocap_id, mp_at + 3 * mocap_id + 3)
    wq = slice(mq_at + 4 * mocap_id, mq_at + 4 * mocap_id + 4)
    c[:, :g, wp], c[:, g:, wp] = pos_path, pos[:, None, :]
    c[:, :g, wq], c[:, g:, wq] = quat_path, quat[:, None, :]
    if not pulls:
        return c
    out = np.repeat(c[:, None], len(DIRECTIONS), axis=1)
    xfrc = model.nu + 6 * obj_body
    out[:, :, nclose:, xfrc:xfrc + 3] = (force * DIRECTIONS)[None, :, None, :]
    return out


def _rollout_chunk(model, nthread, init, control, check_idx, close_idx, qpos_at):
    """Rollouts of nb grasps × 6 directions.

    Args:
      init: (nb, nstate) start states; control: (nb, 6, nstep, ncontrol).
      check_idx: (K,) step indices whose state is tested; close_idx: step index after the
        squeeze; qpos_at: offset of the object's qpos in the state vector.

    Returns:
      object qpos at the checks (nb, 6, K, 7) and the states after the squeeze (nb, nstate).
    """
    nb = len(init)
    nd = len(DIRECTIONS)
    init6 = np.repeat(init, nd, axis=0)
    ctrl = control.reshape(nb * nd, control.shape[2], control.shape[3])
    datas = [mujoco.MjData(model) for _ in range(max(1, min(nthread, len(init6))))]
    state, _ = mj_rollout.rollout(model, datas, init6, ctrl, control_spec=_CONTROL,
                                  nstep=ctrl.shape[1])
    state = state.reshape(nb, nd, ctrl.shape[1], -1)
    obj = np.array(state[:, :, check_idx, qpos_at:qpos_at + 7])
    return obj, np.array(state[:, 0, close_idx])


_WORKER_MODEL: mujoco.MjModel | None = None


def _worker_init(model_bytes: bytes) -> None:
    global _WORKER_MODEL
    _WORKER_MODEL = pickle.loads(model_bytes)


def _worker_task(args):
    return _rollout_chunk(_WORKER_MODEL, 1, *args)


@dataclasses.dataclass(frozen=True)
class _Start:
    """Sanitised poses (internal frame), start states and actuator targets of n grasps."""

    finite: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    pos_pre: np.ndarray
    quat_pre: np.ndarray
    pre: np.ndarray
    gra: np.ndarray
    squ: np.ndarray
    u_pre: np.ndarray
    u_gra: np.ndarray
    u_squ: np.ndarray
    init: np.ndarray
    pen_pre: np.ndarray
    pen_grasp: np.ndarray
    pen_self: np.ndarray
    data: mujoco.MjData


def _start(scene, wrist_pos, wrist_quat, pregrasp, grasp, squeeze, config,
           pregrasp_wrist_pos, pregrasp_wrist_quat):
    """The protocol's start of every grasp: the hand placed at the grasp (penetrations
    measured), then at the pregrasp (its start state, ``mjSTATE_FULLPHYSICS``)."""
    m = scene.model
    n = len(wrist_pos)
    f64 = [np.asarray(x, np.float64) for x in (wrist_pos, wrist_quat, pregrasp, grasp, squeeze)]
    pos_pre_in = f64[0] if pregrasp_wrist_pos is None else np.asarray(pregrasp_wrist_pos,
                                                                        np.float64)
    quat_pre_in = f64[1] if pregrasp_wrist_quat is None else np.asarray(pregrasp_wrist_quat,
                                                                          np.float64)
    if not config.wrist_from_pregrasp:
        pos_pre_in, quat_pre_in = f64[0], f64[1]
    finite, (pos, pos_pre), (quat, quat_pre), (pre, gra, squ) = _sanitize(
        [f64[0], pos_pre_in], [f64[1], quat_pre_in], f64[2:])
    data = mujoco.MjData(m)
    u_pre, u_gra, u_squ = (controls(scene, data, q) for q in (pre, gra, squ))
    init = np.empty((n, mujoco.mj_stateSize(m, _STATE)))
    pen_pre, pen_grasp, pen_self = np.zeros(n), np.zeros(n), np.zeros(n)
    for i in range(n):
        place(scene, data, pos[i], quat[i], gra[i])
        pen_grasp[i], pen_self[i], _ = contact_depths(scene, data)
        place(scene, data, pos_pre[i], quat_pre[i], pre[i])
        pen_pre[i], _, _ = contact_depths(scene, data)
        mujoco.mj_getState(m, data, init[i], _STATE)
    return _Start(finite, pos, quat, pos_pre, quat_pre, pre, gra, squ, u_pre, u_gra, u_squ, init,
                  pen_pre, pen_grasp, pen_self, data)


def _object_motion(scene: SimScene, obj_qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 7) object qpos -> displacement from its start (cm) and rotation angle (deg);
    non-finite poses -> the largest float and 180 deg."""
    p, q = obj_qpos[..., :3], obj_qpos[..., 3:]
    disp = np.linalg.norm(p - scene.object_com, axis=-1) * 100.0
    w = np.clip(np.abs(q[..., 0]) / np.maximum(np.linalg.norm(q, axis=-1), 1e-12), 0.0, 1.0)
    rot = np.degrees(2.0 * np.arccos(w))
    disp = np.where(np.isfinite(disp), disp, np.finfo(np.float64).max)
    return disp, np.where(np.isfinite(rot), rot, 180.0)


@dataclasses.dataclass(frozen=True)
class ClosingResult:
    """Where the closing alone (pregrasp -> grasp -> squeeze, no pull) leaves the object.

    Attributes:
      drift_cm: (n,) object displacement from its start pose after the squeeze, cm.
      rotation_deg: (n,) its rotation angle, deg.
      fingertips_in_contact: (n,) int, fingertip bodies touching it after the squeeze.
      start_fail: (n,) bool, as ``SimResult.start_fail`` (the pregrasp check).
      finite: (n,) bool, the grasp's poses and joints are finite.
      self_penetration_mm: (n,) deepest hand–hand contact at the grasp pose, as
        ``SimResult.self_penetration_mm``.
    """

    drift_cm: np.ndarray
    rotation_deg: np.ndarray
    fingertips_in_contact: np.ndarray
    start_fail: np.ndarray
    finite: np.ndarray
    self_penetration_mm: np.ndarray


def closing(
    scene: SimScene,
    wrist_pos: np.ndarray,
    wrist_quat: np.ndarray,
    pregrasp: np.ndarray,
    grasp: np.ndarray,
    squeeze: np.ndarray,
    *,
    config: EvalConfig,
    pregrasp_wrist_pos: np.ndarray | None = None,
    pregrasp_wrist_quat: np.ndarray | None = None,
) -> ClosingResult:
    """The protocol's closing phase of every grasp, once, in MuJoCo C (threads): the same
    start, approach and squeeze as :func:`simulate` (arguments as there), then no pull. A
    grasp that the squeeze already pushes away, turns or leaves with few fingertips on the
    object rarely holds (``benchmarks/results/screen.md``). One rollout of the closing's 200
    steps a grasp, where :func:`simulate` runs six of up to 3200 (each pull re-runs the
    closing).
    """
    m = scene.model
    n = len(wrist_pos)
    st = _start(scene, wrist_pos, wrist_quat, pregrasp, grasp, squeeze, config,
                pregrasp_wrist_pos, pregrasp_wrist_quat)
    sch = dataclasses.replace(schedule(config), checks=0)  # the closing's steps only
    nstep = sch.close_steps
    qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME) + scene.object_qposadr
    final = np.zeros((n, st.init.shape[1]))
    per_grasp = nstep * (st.init.shape[1] + mujoco.mj_stateSize(m, _CONTROL)) * 8
    chunk = max(1, _CHUNK_BYTES // per_grasp)
    datas = [mujoco.MjData(m) for _ in range(max(1, min(config.workers, n)))]
    for lo in range(0, n, chunk):
        idx = np.arange(lo, min(lo + chunk, n))
        ctrl = controls_array(m, sch, st.u_pre[idx], st.u_gra[idx], st.u_squ[idx],
                              st.pos_pre[idx], st.quat_pre[idx], st.pos[idx], st.quat[idx],
                              scene.mocap_id, scene.object_body, config.force, pulls=False)
        state, _ = mj_rollout.rollout(m, datas[:len(idx)], st.init[idx], ctrl,
                                      control_spec=_CONTROL, nstep=nstep)
        final[idx] = state[:, -1]
    drift, rot = _object_motion(scene, final[:, qpos_at:qpos_at + 7])
    tips = _tips_touching(scene, st.data, final, st.pos, st.quat)
    return ClosingResult(drift_cm=drift, rotation_deg=rot, fingertips_in_contact=tips,
                         start_fail=_start_fail(st.pen_pre, None, n, config),
                         finite=st.finite, self_penetration_mm=st.pen_self * 1e3)


def _tips_touching(scene: SimScene, data: mujoco.MjData, states: np.ndarray, pos: np.ndarray,
                   quat: np.ndarray) -> np.ndarray:
    """(n,) fingertip bodies touching the object in each state (n, nstate), the wrist mocap
    at (pos, quat)."""
    tips = np.zeros(len(states), np.int64)
    for i, state in enumerate(states):
        mujoco.mj_setState(scene.model, data, state, _STATE)
        data.mocap_pos[scene.mocap_id] = pos[i]
        data.mocap_quat[scene.mocap_id] = quat[i]
        mujoco.mj_forward(scene.model, data)
        _, _, tips[i] = contact_depths(scene, data)
    return tips


def _start_fail(pen_pre: np.ndarray, penetration_mm, n: int, config: EvalConfig) -> np.ndarray:
    """``SimResult.start_fail`` (see ``EvalConfig.start_check``); pen_pre in m."""
    if config.start_check == "pregrasp":
        return pen_pre * 1e3 > config.max_initial_penetration_mm
    if penetration_mm is not None:
        pen = np.asarray(penetration_mm, np.float64)
        return ~(np.isfinite(pen) & (pen <= config.max_initial_penetration_mm))
    return np.zeros(n, bool)


def simulate(
    scene: SimScene,
    wrist_pos: np.ndarray,
    wrist_quat: np.ndarray,
    pregrasp: np.ndarray,
    grasp: np.ndarray,
    squeeze: np.ndarray,
    *,
    config: EvalConfig,
    pregrasp_wrist_pos: np.ndarray | None = None,
    pregrasp_wrist_quat: np.ndarray | None = None,
    penetration_mm: np.ndarray | None = None,
) -> SimResult:
    """Runs the protocol (module docstring) for every grasp.

    Args:
      scene: from :func:`build_scene`.
      wrist_pos: (n,3) grasp wrist position, internal (object) frame, m.
      wrist_quat: (n,4) wxyz.
      pregrasp, grasp, squeeze: (n,J) finger joints, hand joint order.
      config: simulation parameters.
      pregrasp_wrist_pos, pregrasp_wrist_quat: (n,3), (n,4) the wrist pose the approach
        starts from (internal frame); ``None`` (or ``config.wrist_from_pregrasp=False``): the
        grasp wrist pose.
      penetration_mm: (n,) analytic penetration, used by ``start_check="analytic"`` only.

    Returns:
      :class:`SimResult`. Non-finite grasps are simulated without a hand near the object (so
      they fail with large, finite displacement).
    """
    m = scene.model
    n = len(wrist_pos)
    st = _start(scene, wrist_pos, wrist_quat, pregrasp, grasp, squeeze, config,
                pregrasp_wrist_pos, pregrasp_wrist_quat)
    finite, pos, quat, pos_pre, quat_pre = st.finite, st.pos, st.quat, st.pos_pre, st.quat_pre
    pre, gra, squ, init, data = st.pre, st.gra, st.squ, st.init, st.data
    u_pre, u_gra, u_squ = st.u_pre, st.u_gra, st.u_squ
    pen_pre, pen_grasp, pen_self = st.pen_pre, st.pen_grasp, st.pen_self
    sch = schedule(config)
    nstate = init.shape[1]

    nstep = sch.close_steps + sch.pull_steps
    check_idx = sch.close_steps + sch.check_steps * np.arange(1, sch.checks + 1) - 1
    close_idx = sch.close_steps - 1
    qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME) + scene.object_qposadr
    ncontrol = mujoco.mj_stateSize(m, _CONTROL)
    per_grasp = len(DIRECTIONS) * nstep * (nstate + 2 * ncontrol) * 8
    chunk = max(1, _CHUNK_BYTES // per_grasp)
    workers = config.workers
    if config.backend == "rollout":
        groups = [np.arange(i, min(i + chunk, n)) for i in range(0, n, chunk)]
    else:
        groups = [g for g in np.array_split(np.arange(n), max(1, min(n, 4 * workers)))
                  if len(g)]

    def task(idx):
        control = controls_array(m, sch, u_pre[idx], u_gra[idx], u_squ[idx], pos_pre[idx],
                                  quat_pre[idx], pos[idx], quat[idx], scene.mocap_id,
                                  scene.object_body, config.force)
        return init[idx], control, check_idx, close_idx, qpos_at

    if n == 0:
        outs = []
    elif config.simulator_used == "mjx":
        from graspd_jax.evaluate import simulate_mjx  # JAX: only here (workers stay JAX-free)

        mscene = scene
        if not config.mjx_hand_hand:  # no configuration measured: no pair kept
            mscene = dataclasses.replace(scene, mjx_model=cull_hand_pairs(scene, [], 0.0))
        elif config.mjx_self_margin_m is not None:
            mscene = dataclasses.replace(scene, mjx_model=cull_hand_pairs(
                scene, path_joint_sets(pre, gra, squ), config.mjx_self_margin_m))
        outs = [simulate_mjx.rollouts(mscene, sch, init, u_pre, u_gra, u_squ, pos_pre,
                                      quat_pre, pos, quat, config.force, config)]
    elif config.backend == "rollout":
        outs = [_rollout_chunk(m, workers, *task(g)) for g in groups]
    else:
        # forkserver: workers fork from a clean server that imported this module once (no fork
        # of the multithreaded JAX parent, no per-pool re-import as with spawn)
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        with cf.ProcessPoolExecutor(max_workers=min(workers, len(groups)), mp_context=ctx,
                                    initializer=_worker_init,
                                    initargs=(pickle.dumps(m),)) as pool:
            outs = list(pool.map(_worker_task, (task(g) for g in groups)))
    obj = (np.concatenate([o[0] for o in outs]) if outs
           else np.zeros((0, len(DIRECTIONS), sch.checks, 7)))
    closed = np.concatenate([o[1] for o in outs]) if outs else np.zeros((0, nstate))

    tips = _tips_touching(scene, data, closed, pos, quat)

    disp, rot = _object_motion(scene, obj)  # (n, 6, K)
    ok = (disp < config.success_translation_cm) & (rot < config.success_rotation_deg)
    held = np.all(ok, axis=-1)
    at = np.where(held, sch.checks - 1, np.argmin(ok, axis=-1))[..., None]  # first failure
    disp_at = np.take_along_axis(disp, at, axis=-1)[..., 0]
    rot_at = np.take_along_axis(rot, at, axis=-1)[..., 0]

    start_fail = _start_fail(pen_pre, penetration_mm, n, config)
    success = np.all(held, axis=1) & finite & ~start_fail
    result = SimResult(displacement_cm=disp_at, rotation_deg=rot_at, held=held,
                       success=success, start_fail=start_fail,
                       pregrasp_penetration_mm=pen_pre * 1e3, penetration_mm=pen_grasp * 1e3,
                       self_penetration_mm=pen_self * 1e3, fingertips_in_contact=tips)
    if config.simulator_used != "mjx" or config.verify_fraction <= 0 or n == 0:
        return result
    rng = np.random.default_rng(config.verify_seed)
    k = min(n, max(1, int(round(config.verify_fraction * n))))
    idx = np.sort(rng.choice(n, size=k, replace=False))
    reference = simulate(
        scene, *(np.asarray(x)[idx] for x in (wrist_pos, wrist_quat, pregrasp, grasp, squeeze)),
        config=dataclasses.replace(config, simulator="mujoco", verify_fraction=0.0),
        pregrasp_wrist_pos=None if pregrasp_wrist_pos is None else np.asarray(
            pregrasp_wrist_pos)[idx],
        pregrasp_wrist_quat=None if pregrasp_wrist_quat is None else np.asarray(
            pregrasp_wrist_quat)[idx],
        penetration_mm=None if penetration_mm is None else np.asarray(penetration_mm)[idx])
    sub = SimResult(**{f.name: getattr(result, f.name)[idx]
                       for f in dataclasses.fields(SimResult) if f.name != "verification"})
    return dataclasses.replace(result, verification={
        **agreement(sub, reference), "indices": idx.tolist()})
