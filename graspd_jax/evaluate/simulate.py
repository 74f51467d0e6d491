"""MuJoCo CPU rollouts of grasps: the DexGraspBench / BODex force-closure test.

Protocol (one object, one model for all its grasps):
  * the hand's free root joint is removed and its root body made a mocap body, so the wrist is
    held fixed at the grasp pose; gravity is off;
  * the object is a free body (mass ``object_mass_kg``, inertia of its solid mesh, body frame at
    its centre of mass) colliding through its convex hull if convex, else through its CoACD
    parts; hand and object share sliding friction ``friction``;
  * the fingers start at ``pregrasp``; their position targets ramp linearly to ``grasp`` over
    ``grasp_time_s`` and then to ``squeeze`` over ``squeeze_time_s``;
  * from that state, six rollouts: a constant force of ``force`` N (default the object's weight)
    on the object's centre of mass along +x, -x, +y, -y, +z, -z (object frame axes) for
    ``force_time_s``, targets held at ``squeeze``;
  * displacement / rotation: object pose at the end of each rollout against its pose before the
    fingers closed; success when every direction stays within the translation and rotation
    bounds and the grasp's initial penetration is at most ``max_initial_penetration_mm``.

Rollouts run on all cores, either through ``mujoco.rollout`` (C threads) or worker processes.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import pickle
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
from mujoco import rollout as mj_rollout

from graspd_jax.evaluate.config import EvalConfig

DIRECTIONS = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
"""(6,3) directions of the external force, in this order."""

OBJECT_BODY = "graspd_object"
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
# rollout's initial state is FULLPHYSICS (no mocap): the wrist pose travels with the controls.
_CONTROL = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
            | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
_FAR = 100.0  # m: where the wrist of a non-finite grasp is put (no hand near the object)
_CHUNK = 16  # grasps per rollout call (bounds the (6 * chunk, nstep, nstate) output)


@dataclass(frozen=True)
class SimResult:
    """Rollout outcomes of n grasps.

    Attributes:
      displacement_cm: (n, 6) object displacement per force direction (``DIRECTIONS`` order).
      rotation_deg: (n, 6) object rotation angle per direction.
      success: (n,) bool.
    """

    displacement_cm: np.ndarray
    rotation_deg: np.ndarray
    success: np.ndarray


@dataclass(frozen=True)
class SimScene:
    """A compiled hand + object model and the indices the rollouts need.

    Attributes:
      model: the MjModel (hand root as mocap body 0, object a free body).
      hand_qposadr: (J,) qpos address of each finger joint, hand joint order.
      object_qposadr: qpos address of the object's free joint.
      object_body: body id of the object.
      object_com: (3,) object centre of mass, internal frame (its body frame origin).
    """

    model: mujoco.MjModel
    hand_qposadr: np.ndarray
    object_qposadr: int
    object_body: int
    object_com: np.ndarray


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
    diag = np.zeros(3)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.eye(3).ravel())
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes).ravel())
    diag[:] = np.maximum(moments, 1e-12)
    return com, diag, quat


def build_scene(
    hand_path: str,
    joint_names: tuple[str, ...],
    parts: list[np.ndarray],
    mesh_vertices: np.ndarray,
    mesh_faces: np.ndarray,
    watertight: bool,
    config: EvalConfig,
) -> SimScene:
    """Builds the simulation model of one object with the hand.

    Args:
      hand_path: MJCF of the hand, with one free joint on its root body (a child of world).
      joint_names: (J,) finger joint names in the grasps' joint order.
      parts: convex collision pieces (V_i,3), internal frame (see ``decompose``).
      mesh_vertices, mesh_faces, watertight: the object mesh (for mass properties).
      config: simulation parameters.

    Returns:
      the :class:`SimScene`.
    """
    spec = mujoco.MjSpec.from_file(hand_path)
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise ValueError(f"{hand_path}: expected one free joint (the hand root), found {len(free)}")
    root = free[0].parent
    spec.delete(free[0])
    root.mocap = True
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = config.timestep_s
    solref, solimp = None, None
    for g in spec.geoms:
        if g.contype or g.conaffinity:
            g.friction = [config.friction, g.friction[1], g.friction[2]]
            solref, solimp = list(g.solref), list(g.solimp)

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
                             contype=1, conaffinity=1, condim=3, margin=0.0, gap=0.0,
                             friction=[config.friction, 0.005, 0.0001])
        if solref is not None:
            geom.solref, geom.solimp = solref, solimp
    model = spec.compile()
    qposadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in joint_names], np.int64)
    obj = model.body(OBJECT_BODY).id
    return SimScene(model=model, hand_qposadr=qposadr,
                    object_qposadr=int(model.jnt_qposadr[model.body_jntadr[obj]]),
                    object_body=obj, object_com=com)


def _sanitize(wrist_pos, wrist_quat, joints_sets):
    """Non-finite grasps → wrist far away, identity rotation, zero joints; finite mask."""
    finite = np.all(np.isfinite(wrist_pos), 1) & np.all(np.isfinite(wrist_quat), 1)
    for j in joints_sets:
        finite &= np.all(np.isfinite(j), 1)
    norm = np.linalg.norm(np.nan_to_num(wrist_quat), axis=1)
    finite &= norm > 1e-9
    pos = np.where(finite[:, None], np.nan_to_num(wrist_pos), _FAR)
    quat = np.where(finite[:, None], np.nan_to_num(wrist_quat) / np.maximum(norm, 1e-9)[:, None],
                    np.array([1.0, 0, 0, 0]))
    joints_sets = [np.where(finite[:, None], np.nan_to_num(j), 0.0) for j in joints_sets]
    return finite, pos, quat, joints_sets


def _controls(scene: SimScene, data: mujoco.MjData, joints: np.ndarray) -> np.ndarray:
    """Actuator targets (position actuators: actuator lengths) at the given finger joints."""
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
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    limited = m.actuator_ctrllimited.astype(bool)
    return np.where(limited, np.clip(out, lo, hi), out)


def _initial_states(scene, data, wrist_pos, wrist_quat, pregrasp) -> np.ndarray:
    m = scene.model
    out = np.empty((len(pregrasp), mujoco.mj_stateSize(m, _STATE)))
    for i in range(len(pregrasp)):
        mujoco.mj_resetData(m, data)
        data.qpos[scene.hand_qposadr] = pregrasp[i]
        a = scene.object_qposadr
        data.qpos[a:a + 3] = scene.object_com
        data.qpos[a + 3:a + 7] = [1.0, 0, 0, 0]
        data.mocap_pos[0] = wrist_pos[i]
        data.mocap_quat[0] = wrist_quat[i]
        mujoco.mj_getState(m, data, out[i], _STATE)
    return out


def _run(model, nthread, init, control, nstep) -> np.ndarray:
    """Final full-physics states of rollouts, (B, nstate)."""
    datas = [mujoco.MjData(model) for _ in range(max(1, min(nthread, len(init))))]
    state, _ = mj_rollout.rollout(model, datas, init, control, control_spec=_CONTROL,
                                  nstep=nstep)
    return np.array(state[:, -1, :])


def _rollout_chunk(model, nthread, init, mocap, close_ctrl, squeeze_ctrl, obj_body, force,
                   n_force):
    """Closing phase then six force rollouts; returns (B, 6, nstate) final states.

    ``mocap`` is (B, 7): wrist position and quaternion (control layout: ctrl, xfrc_applied,
    mocap_pos, mocap_quat).
    """
    nb = len(init)
    ncontrol = mujoco.mj_stateSize(model, _CONTROL)
    nsteps_close = close_ctrl.shape[1]
    mocap_at = model.nu + 6 * model.nbody
    c1 = np.zeros((nb, nsteps_close, ncontrol))
    c1[:, :, :model.nu] = close_ctrl
    c1[:, :, mocap_at:mocap_at + 7] = mocap[:, None, :]
    closed = _run(model, nthread, init, c1, nsteps_close)
    init2 = np.repeat(closed, len(DIRECTIONS), axis=0)
    c2 = np.zeros((nb, len(DIRECTIONS), 1, ncontrol))
    c2[:, :, 0, :model.nu] = squeeze_ctrl[:, None, :]
    xfrc = model.nu + 6 * obj_body
    c2[:, :, 0, xfrc:xfrc + 3] = force * DIRECTIONS[None, :, :]
    c2[:, :, 0, mocap_at:mocap_at + 7] = mocap[:, None, :]
    final = _run(model, nthread, init2, c2.reshape(nb * len(DIRECTIONS), 1, ncontrol), n_force)
    return final.reshape(nb, len(DIRECTIONS), -1)


_WORKER_MODEL: mujoco.MjModel | None = None


def _worker_init(model_bytes: bytes) -> None:
    global _WORKER_MODEL
    _WORKER_MODEL = pickle.loads(model_bytes)


def _worker_task(args):
    return _rollout_chunk(_WORKER_MODEL, 1, *args)


def _object_poses(scene: SimScene, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object position (…,3) and quaternion (…,4) from full-physics states (…, nstate)."""
    m = scene.model
    data = mujoco.MjData(m)
    flat = states.reshape(-1, states.shape[-1])
    pos = np.empty((len(flat), 3))
    quat = np.empty((len(flat), 4))
    a = scene.object_qposadr
    for i, s in enumerate(flat):
        mujoco.mj_setState(m, data, s, _STATE)
        pos[i] = data.qpos[a:a + 3]
        quat[i] = data.qpos[a + 3:a + 7]
    lead = states.shape[:-1]
    return pos.reshape(*lead, 3), quat.reshape(*lead, 4)


def simulate(
    scene: SimScene,
    wrist_pos: np.ndarray,
    wrist_quat: np.ndarray,
    pregrasp: np.ndarray,
    grasp: np.ndarray,
    squeeze: np.ndarray,
    *,
    config: EvalConfig,
    penetration_mm: np.ndarray | None = None,
) -> SimResult:
    """Runs the six force rollouts of every grasp.

    Args:
      scene: from :func:`build_scene`.
      wrist_pos: (n,3) wrist position, internal (object) frame, m.
      wrist_quat: (n,4) wxyz.
      pregrasp, grasp, squeeze: (n,J) finger joints, hand joint order.
      config: simulation parameters.
      penetration_mm: (n,) initial penetration; above ``max_initial_penetration_mm`` fails.

    Returns:
      :class:`SimResult`. Non-finite grasps are simulated without a hand near the object (so
      they fail with large, finite displacement).
    """
    n = len(wrist_pos)
    m = scene.model
    finite, pos, quat, (pre, gra, squ) = _sanitize(
        np.asarray(wrist_pos, np.float64), np.asarray(wrist_quat, np.float64),
        [np.asarray(x, np.float64) for x in (pregrasp, grasp, squeeze)])
    data = mujoco.MjData(m)
    u_pre, u_gra, u_squ = (_controls(scene, data, q) for q in (pre, gra, squ))
    init = _initial_states(scene, data, pos, quat, pre)

    n1 = max(1, round(config.grasp_time_s / config.timestep_s))
    n2 = max(1, round(config.squeeze_time_s / config.timestep_s))
    n3 = max(1, round(config.force_time_s / config.timestep_s))
    s1 = (np.arange(1, n1 + 1) / n1)[None, :, None]
    s2 = (np.arange(1, n2 + 1) / n2)[None, :, None]
    close = np.concatenate([u_pre[:, None] + s1 * (u_gra - u_pre)[:, None],
                            u_gra[:, None] + s2 * (u_squ - u_gra)[:, None]], axis=1)

    chunks = [slice(i, min(i + _CHUNK, n)) for i in range(0, n, _CHUNK)]
    mocap = np.concatenate([pos, quat], axis=1)
    tasks = [(init[c], mocap[c], close[c], u_squ[c], scene.object_body, config.force, n3)
             for c in chunks]
    workers = config.workers
    if n == 0:
        finals = np.zeros((0, len(DIRECTIONS), init.shape[1]))
    elif config.backend == "rollout":
        finals = np.concatenate([_rollout_chunk(m, workers, *t) for t in tasks])
    elif config.backend == "process":
        split = np.array_split(np.arange(n), min(n, 4 * workers))
        small = [(init[i], mocap[i], close[i], u_squ[i], scene.object_body, config.force, n3)
                 for i in split]
        # forkserver: workers fork from a clean server that imported this module once (no fork
        # of the multithreaded JAX parent, no per-pool re-import as with spawn)
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        with cf.ProcessPoolExecutor(max_workers=min(workers, n), mp_context=ctx,
                                    initializer=_worker_init,
                                    initargs=(pickle.dumps(m),)) as pool:
            finals = np.concatenate(list(pool.map(_worker_task, small)))
    else:
        raise ValueError(f"unknown backend {config.backend!r} (rollout | process)")

    p, q = _object_poses(scene, finals)
    disp = np.linalg.norm(p - scene.object_com, axis=-1) * 100.0
    w = np.clip(np.abs(q[..., 0]) / np.maximum(np.linalg.norm(q, axis=-1), 1e-12), 0.0, 1.0)
    rot = np.degrees(2.0 * np.arccos(w))
    disp = np.where(np.isfinite(disp), disp, np.finfo(np.float64).max)
    rot = np.where(np.isfinite(rot), rot, 180.0)
    ok = (np.all(disp < config.success_translation_cm, axis=1)
          & np.all(rot < config.success_rotation_deg, axis=1) & finite)
    if penetration_mm is not None:
        pen = np.asarray(penetration_mm, np.float64)
        ok &= np.isfinite(pen) & (pen <= config.max_initial_penetration_mm)
    return SimResult(displacement_cm=disp, rotation_deg=rot, success=ok)
