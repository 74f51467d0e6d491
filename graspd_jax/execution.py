"""How ONE grasp is executed by a position-controlled hand: pregrasp, squeeze, and checks.

A grasp is executed as the field's rollout protocol does it (DESIGN.md): the wrist (a mocap
body) and the finger targets move by straight interpolation pregrasp -> grasp -> squeeze.

* **Pregrasp** (`pregrasp`): the wrist backed off along the palm's outward normal and the
  finger dofs opened so that every sample near the surface backs off along its normal by the
  same distance (least squares; `execution.pregrasp_mode = "normals"`), so that on the
  straight way back they all touch together; or ("open_pose") towards the hand's open pose
  and along the direction that takes the contact samples off the surface. Candidates
  (backoff distance x opening fraction, smallest motion first) are checked by sampling the
  straight path to the grasp; the first whose path keeps every hand sample outside the object
  (before the last stretch, where contact is made) is taken, else the one with the most
  clearance.
* **Squeeze** (`squeeze`): position targets past the grasp chosen so the servos exert the
  planned contact forces: dof targets = grasp + closing + K_p^-1 J^T f (closing: the
  least-squares dof motion that closes the final stage's clearance gap and presses the
  contacts `press_depth` past the surface), with f the
  relaxation's desired forces (mean over the task wrenches: the internal grip they share)
  scaled to a total normal force, J the Jacobian of the contact points w.r.t. the dofs, and
  K_p, moment arms and force ranges read from the hand's MJCF actuators (`actuator_model`).
* **Fingertip contact** (`fingertip_distances`): the closest sample of each fingertip link.

Everything here is for one grasp, unjitted (vmapped by the optimiser's finalisation).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from graspd_jax import constants, kinematics, numerics
from graspd_jax import contact as contact_lib
from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config

CONTACT_BAND_M = constants.CONTACT_THRESHOLD_M
"""A hand sample within this distance of the surface is a contact sample (the evaluator's CA
threshold)."""
ENCLOSURE_BAND_M = 0.005
"""Samples within this distance count for the escape margin (the final stage leaves a
1.5 mm gap that the squeeze closes)."""


def _fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) unit directions spread evenly over the sphere."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


_DIRECTIONS = _fibonacci_directions(2048)


def escape_margin(normals: jax.Array, contact: jax.Array) -> jax.Array:
    """() max over directions v of min over contacts i of -v . n_i (2048 directions, ~4.5 deg apart,
    so it is up to ~0.04 below the exact maximum).

    n_i are the object's outward normals at the contact samples: moving the object along v
    takes it off contact i when v . n_i < 0. A positive margin s means a direction exists in
    which the object leaves every contact at an angle >= asin(s) to its tangent plane: with
    all contact normals in one hemisphere, a squeeze pushes the object out. Negative: the
    contacts surround it. 1 when there is no contact.

    Args:
      normals: (P, 3) unit outward object normals at the hand samples.
      contact: (P,) bool, which samples are contacts.
    """
    v = jnp.asarray(_DIRECTIONS, normals.dtype)
    s = jnp.where(contact[None, :], -(v @ normals.T), jnp.inf)  # (V, P)
    return jnp.minimum(jnp.max(jnp.min(s, axis=1)), 1.0)


# --------------------------------------------------------------------------- hand structure


def coupling(hand: hand_lib.Hand) -> np.ndarray:
    """(J, D) joints = coupling @ dofs (identity for a hand without coupled joints)."""
    c = getattr(hand, "coupling", None)
    return np.eye(hand.num_joints) if c is None else np.asarray(c, np.float64)


class ActuatorModel(NamedTuple):
    """Position servos of the hand, per optimisation dof (static numpy).

    Attributes:
      kp: (D,) position gain of the actuator driving each dof, N*m/rad (or N/m).
      moment: (D,) d(actuator length)/d(dof) (1 for a joint actuator, 2 for a J1+J2 tendon).
      force_limit: (D,) |actuator force| bound (inf when unlimited).
    """

    kp: np.ndarray
    moment: np.ndarray
    force_limit: np.ndarray


@functools.lru_cache(maxsize=8)
def _actuator_model(path: str, joint_names: tuple[str, ...], coupling_key: bytes,
                    num_dofs: int) -> ActuatorModel:
    cpl = np.frombuffer(coupling_key, np.float64).reshape(len(joint_names), num_dofs)
    m = mujoco.MjModel.from_xml_path(path)
    kp = np.zeros(num_dofs)
    moment = np.ones(num_dofs)
    limit = np.full(num_dofs, np.inf)
    index = {n: i for i, n in enumerate(joint_names)}
    for a in range(m.nu):
        if m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE:
            continue  # not a position servo
        gear = float(m.actuator_gear[a, 0])
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            weights = {m.joint(int(m.actuator_trnid[a, 0])).name: gear}
        elif m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_TENDON:
            t = int(m.actuator_trnid[a, 0])
            adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
            weights = {m.joint(int(m.wrap_objid[w])).name: gear * float(m.wrap_prm[w])
                       for w in range(adr, adr + num)
                       if m.wrap_type[w] == mujoco.mjtWrap.mjWRAP_JOINT}
        else:
            continue
        rows = [index[n] for n in weights if n in index]
        if not rows:
            continue
        # d(length)/d(dof) = sum_j w_j * coupling[j, dof]
        arm = np.zeros(num_dofs)
        for n, w in weights.items():
            if n in index:
                arm += w * cpl[index[n]]
        dof = int(np.argmax(np.abs(arm)))
        kp[dof] = float(m.actuator_gainprm[a, 0])
        moment[dof] = float(arm[dof])
        if m.actuator_forcelimited[a]:
            limit[dof] = float(np.max(np.abs(m.actuator_forcerange[a])))
    return ActuatorModel(kp=kp, moment=moment, force_limit=limit)


def actuator_model(hand: hand_lib.Hand) -> ActuatorModel:
    """The hand's position servos per optimisation dof, read from its MJCF (MuJoCo C).

    A dof with no position actuator gets kp 0 (it is not squeezed)."""
    cpl = coupling(hand)
    return _actuator_model(hand.path, tuple(hand.joint_names),
                           np.ascontiguousarray(cpl).tobytes(), cpl.shape[1])


def fingertip_links(hand: hand_lib.Hand) -> tuple[tuple[int, ...], int]:
    """(fingertip link indices, index of the thumb's fingertip within them).

    From the hand description when it names them (`hand.fingertip_links`, `hand.thumb_link`),
    else the last link of each finger chain and, for the thumb, the chain whose first link is
    closest to the wrist in body order of the last chain (Shadow, Allegro, LEAP all list the
    thumb last or first; the description file should name it).
    """
    tips = getattr(hand, "fingertip_links", None)
    if tips is not None:
        tips = tuple(int(t) for t in tips)
        thumb = getattr(hand, "thumb_link", None)
        return tips, (tips.index(int(thumb)) if thumb is not None and int(thumb) in tips
                      else len(tips) - 1)
    fingers = sorted({f for f in hand.finger_of_link if f > 0})
    tips = tuple(max(i for i, f in enumerate(hand.finger_of_link) if f == finger)
                 for finger in fingers)
    names = [hand.link_names[t].lower() for t in tips]
    thumb = next((i for i, n in enumerate(names) if "th" in n.split("_")[-1][:2]), len(tips) - 1)
    return tips, thumb


def palm_normal_local(hand: hand_lib.Hand) -> jax.Array:
    """(3,) outward palm normal in the hand's root frame."""
    return jnp.asarray(hand.palm_normal_local, jnp.float32)


def open_joints(hand: hand_lib.Hand) -> jax.Array:
    """(J,) the hand's relaxed open pose (concrete: call outside jit)."""
    return jnp.asarray(hand.open_joints, jnp.float32)


# --------------------------------------------------------------------------- per grasp


def _dofs(hand: hand_lib.Hand, q: jax.Array) -> jax.Array:
    """(D,) least-squares dofs of joints q (J,)."""
    return jnp.asarray(np.linalg.pinv(coupling(hand)), q.dtype) @ q


def dof_joints(hand: hand_lib.Hand, dofs: jax.Array) -> jax.Array:
    return jnp.asarray(coupling(hand), dofs.dtype) @ dofs


def fingertip_distances(hand: hand_lib.Hand, dist: jax.Array) -> jax.Array:
    """(T,) signed distance of the closest sample of each fingertip link, m.

    Args:
      hand: the hand.
      dist: (P,) object signed distance of every hand sample.
    """
    return dist[fingertip_samples(hand, dist)]


def fingertip_samples(hand: hand_lib.Hand, dist: jax.Array) -> jax.Array:
    """(T,) index of the sample of each fingertip link closest to the object (no gradient).

    Args:
      hand: the hand.
      dist: (P,) object signed distance of every hand sample.
    """
    tips, _ = fingertip_links(hand)
    link = np.asarray(hand.point_link)
    d = jax.lax.stop_gradient(dist)
    return jnp.stack([jnp.asarray(i)[jnp.argmin(d[i])]
                      for i in (np.flatnonzero(link == t) for t in tips)])


def _sample_dist(obj: sdf_lib.ObjectSDF, points: jax.Array) -> jax.Array:
    return jax.vmap(lambda x: sdf_lib.sdf_value(obj, x))(points)


def _points_at(hand: hand_lib.Hand, wrist_pos: jax.Array, rot: jax.Array,
               dofs: jax.Array) -> jax.Array:
    """(P, 3) hand samples with the wrist at (wrist_pos, rot) and the finger dofs (D,)."""
    return losses_lib.hand_state_at(hand, wrist_pos, rot, dof_joints(hand, dofs)).points


class GraspPose(NamedTuple):
    """One forward pass and one reverse-mode product at a grasp, shared by the pregrasp,
    the squeeze and the score features.

    Attributes:
      rot: (3, 3) wrist rotation. q: (J,) joints. dofs: (D,) their dofs.
      points: (P, 3) hand samples. dist: (P,) their object signed distance.
      grad: (P, 3) object SDF gradient at them.
      away: (D,) unit-max dof direction taking the near-contact samples off the surface (the
        gradient of their summed signed distance), zero when nothing is near.
      jt: callable (P, 3) forces -> (D,) generalized forces J^T f at the samples.
      normal_jac: (P, D) a_p = J_p^T n_p: how the dofs move each sample along the object's
        outward normal there, m/rad (one forward-mode Jacobian shared by the pregrasp and
        the squeeze).
    """

    rot: jax.Array
    q: jax.Array
    dofs: jax.Array
    points: jax.Array
    dist: jax.Array
    grad: jax.Array
    away: jax.Array
    jt: object
    normal_jac: jax.Array


def grasp_pose(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF,
               params: params_lib.GraspParams) -> GraspPose:
    """FK of one grasp and its dof Jacobian-transpose products (see `GraspPose`)."""
    rot = params_lib.wrist_matrix(params)
    return _pose_at(hand, obj, params.wrist_pos, rot, _dofs(hand, params_lib.joints(hand, params)))


def _pose_at(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, wrist_pos: jax.Array,
             rot: jax.Array, dofs: jax.Array) -> GraspPose:
    """`grasp_pose` of the wrist (wrist_pos (3,), rot (3, 3)) and the dofs (D,)."""
    q = dof_joints(hand, dofs)

    if kinematics.supports(hand.model):  # analytic Jacobian: a small program to compile
        points, jac_q = hand_lib.samples_and_jacobian(hand, wrist_pos, rot, q)
        jac = jnp.einsum("pkj,jd->pkd", jac_q, jnp.asarray(coupling(hand), dofs.dtype))
        jt = lambda f: jnp.einsum("pk,pkd->d", f, jac)  # noqa: E731
    else:  # autodiff through MJX's kinematics
        points, vjp = jax.vjp(functools.partial(_points_at, hand, wrist_pos, rot), dofs)
        jac = jax.jacfwd(functools.partial(_points_at, hand, wrist_pos, rot))(dofs)
        jt = lambda f: vjp(f)[0]  # noqa: E731
    dist, grad = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj, x))(points)
    near = dist < 2.0 * CONTACT_BAND_M
    g = jt(jnp.where(near[:, None], grad, 0.0))
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    gmax = jnp.max(jnp.abs(g))
    away = jnp.where(gmax > 1e-9, g / jnp.maximum(gmax, 1e-9), 0.0)
    normal_jac = jnp.einsum("pk,pkd->pd", numerics.safe_normalize(grad), jac)
    return GraspPose(rot, q, dofs, points, dist, grad, away, jt, normal_jac)


class Pregrasp(NamedTuple):
    """The chosen pregrasp of one grasp.

    Attributes:
      wrist_pos: (3,) m, internal frame. joints: (J,) rad.
      clearance: () smallest signed distance of any hand sample along the checked path, m.
      clear: () bool, clearance >= the required path clearance.
      backoff: () m, wrist backoff used. opening: () the opening fraction used.
    """

    wrist_pos: jax.Array
    joints: jax.Array
    clearance: jax.Array
    clear: jax.Array
    backoff: jax.Array
    opening: jax.Array


def path_clearance(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, rot: jax.Array,
                   start_pos: jax.Array, start_q: jax.Array, end_pos: jax.Array,
                   end_q: jax.Array, config: Config) -> jax.Array:
    """() the hand's smallest signed distance on the straight path start -> end (wrist
    position and joints interpolated linearly, fixed rotation), at `path_samples` points of
    the path's first `1 - path_contact_frac`: of its samples, and with `path_probes` of its
    clearance probes (`hand.clearance_probes`: the collision geoms' gaps to ~0.1-0.5 mm,
    where the samples read a fingertip pad's up to ~3 mm long)."""
    e = config.execution
    s = jnp.linspace(0.0, 1.0 - e.path_contact_frac, e.path_samples)

    def at(si):
        hs = losses_lib.hand_state_at(hand, start_pos + si * (end_pos - start_pos), rot,
                                      start_q + si * (end_q - start_q))
        gap = jnp.min(_sample_dist(obj, hs.points))
        if not e.path_probes:
            return gap
        probes, radius = hand_lib.clearance_probes(hand, hs.geom_pos, hs.geom_mat)
        return jnp.minimum(gap, jnp.min(_sample_dist(obj, probes) - radius))

    return jnp.min(jax.vmap(at)(s))


def pregrasp(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, params: params_lib.GraspParams,
             config: Config, open_q: jax.Array, pose: GraspPose | None = None) -> Pregrasp:
    """The pregrasp of one grasp (see the module docstring), internal frame.

    Args:
      hand, obj, params, config: the grasp and the run's settings (`execution` section).
      open_q: (J,) the hand's open pose (`open_joints(hand)`, computed outside jit).
      pose: `grasp_pose(hand, obj, params)` when the caller has it.
    """
    e = config.execution
    pose = grasp_pose(hand, obj, params) if pose is None else pose
    rot, q, dofs = pose.rot, pose.q, pose.dofs
    lower, upper = _dofs(hand, hand.lower), _dofs(hand, hand.upper)
    approach = rot @ palm_normal_local(hand)  # palm outward normal, towards the object
    target = _dofs(hand, open_q)
    backoff = jnp.asarray(e.backoff, q.dtype)
    opening = jnp.asarray(e.open, q.dtype)
    bb, oo = (x.ravel() for x in jnp.meshgrid(backoff, opening, indexing="ij"))
    # smallest motion first: backoff and opening, each relative to its largest value
    motion = bb / jnp.maximum(jnp.max(backoff), 1e-9) + oo / jnp.maximum(jnp.max(opening), 1e-9)
    order = jnp.argsort(motion)
    bb, oo = bb[order], oo[order]

    if e.pregrasp_mode == "normals":
        # every near-contact sample backed off its surface normal by the same distance, so
        # that on the straight path back they all arrive together (one early fingertip kicks
        # the free object out of the hand before the others touch it)
        full = _normal_motion(pose, pose.dist < CLOSING_BAND_M,
                              jnp.full_like(pose.dist, e.open_distance), _MAX_OPENING)
    else:
        full = target - dofs + 0.3 * pose.away

    def candidate(b, o):
        pos = params.wrist_pos - b * approach
        d = jnp.clip(dofs + o * full, lower, upper)
        qc = dof_joints(hand, d)
        return pos, qc, path_clearance(hand, obj, rot, pos, qc, params.wrist_pos, q, config)

    pos, qc, clr = jax.vmap(candidate)(bb, oo)
    ok = clr >= e.path_clearance
    pick = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(clr))
    return Pregrasp(wrist_pos=pos[pick], joints=qc[pick], clearance=clr[pick], clear=ok[pick],
                    backoff=bb[pick], opening=oo[pick])


def planned_forces(params: params_lib.GraspParams, config: Config,
                   pose: GraspPose) -> jax.Array:
    """(P, 3) planned forces on the object at the hand samples: the relaxation's desired
    forces averaged over the task wrenches (their shared internal grip), zero away from the
    surface, scaled so the total normal force is `execution.squeeze_force` N."""
    n = numerics.safe_normalize(pose.grad)
    fhat, _ = contact_lib.desired_forces(n, params.force_normal, params.force_tangent,
                                         mu=config.contact.friction)
    if config.execution.squeeze_plan == "balanced":
        f, _ = balanced_forces(pose.points, n, pose.dist < CLOSING_BAND_M,
                               config.contact.friction, config.execution.squeeze_force)
        return f
    f = jnp.mean(fhat, axis=0)  # (P, 3)
    near = pose.dist < CONTACT_BAND_M
    f = jnp.where(near[:, None], f, 0.0)
    normal = jnp.sum(jnp.maximum(0.0, -jnp.sum(f * n, axis=-1)))
    scale = jnp.where(normal > 1e-9, config.execution.squeeze_force / jnp.maximum(normal, 1e-9),
                      0.0)
    return f * scale


_CONE_EDGES = 4  # friction-cone edges per contact sample of the balanced squeeze
_BALANCE_ITERS = 500


def _project_simplex(v: jax.Array, active: jax.Array) -> jax.Array:
    """(N,) Euclidean projection of v onto {x >= 0, sum x = 1, x = 0 off `active` (N,)}."""
    v = jnp.where(active, v, -1e9)
    u = jnp.sort(v)[::-1]
    css = jnp.cumsum(u) - 1.0
    k = jnp.arange(1, v.shape[0] + 1, dtype=v.dtype)
    rho = jnp.sum((u - css / k) > 0)
    tau = css[jnp.maximum(rho - 1, 0)] / jnp.maximum(rho, 1).astype(v.dtype)
    return jnp.where(active, jnp.maximum(v - tau, 0.0), 0.0)


def balanced_forces(points: jax.Array, normals: jax.Array, contact: jax.Array, mu: float,
                    total: float) -> tuple[jax.Array, jax.Array]:
    """The most balanced grip the contacts allow: forces on the object at the contact samples,
    inside their friction cones, total normal force `total` N, whose net wrench is smallest.

    The forces are a convex combination of the cones' edge forces (`_CONE_EDGES` per sample,
    unit normal part) scaled to `total`: lambda = argmin |W lambda|^2 over the simplex (W the
    edge wrenches, torques about the object's origin over the contacts' RMS radius), by
    accelerated projected gradient (FISTA, `_BALANCE_ITERS` steps). The residual |W lambda|
    is 0 when the contacts can squeeze the free object without moving it (force closure
    within the cones), ~1 when every contact pushes the same way.

    Args:
      points: (P, 3) hand samples, object frame (origin at the object's centre), m.
      normals: (P, 3) unit outward object normals there.
      contact: (P,) bool, the samples that may carry force.
      mu: friction coefficient of the cones.
      total: N, total normal force.

    Returns:
      forces (P, 3) N (zero off `contact`), residual () the net wrench per unit normal force.
    """
    dtype = points.dtype
    t1, t2 = numerics.tangent_basis(normals)
    ang = 2.0 * np.pi * np.arange(_CONE_EDGES) / _CONE_EDGES
    edges = (-normals[:, None, :] + mu * (np.cos(ang)[None, :, None] * t1[:, None, :]
                                          + np.sin(ang)[None, :, None] * t2[:, None, :]))
    w = contact.astype(dtype)
    radius = jnp.sqrt(jnp.sum(w * jnp.sum(points**2, -1)) / jnp.maximum(jnp.sum(w), 1.0))
    radius = jnp.maximum(radius, 1e-3)
    torque = jnp.cross(points[:, None, :], edges) / radius
    wrench = jnp.concatenate([edges, torque], -1).reshape(-1, 6)  # (P * E, 6)
    active = jnp.repeat(contact, _CONE_EDGES)
    wa = jnp.where(active[:, None], wrench, 0.0)
    # step 1 / L, L the largest eigenvalue of the (6, 6) Gram matrix (= that of W W^T)
    step = 1.0 / jnp.maximum(jnp.linalg.eigvalsh(wa.T @ wa)[-1], 1e-12)
    lam0 = active.astype(dtype) / jnp.maximum(jnp.sum(active), 1).astype(dtype)

    def body(i, state):  # FISTA: accelerated projected gradient
        lam, y, t = state
        nxt = _project_simplex(y - step * (wa @ (wa.T @ y)), active)
        t_next = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * t * t))
        return nxt, nxt + ((t - 1.0) / t_next) * (nxt - lam), t_next

    lam, _, _ = jax.lax.fori_loop(0, _BALANCE_ITERS, body,
                                  (lam0, lam0, jnp.asarray(1.0, dtype)))
    residual = jnp.where(jnp.any(contact), jnp.linalg.norm(wrench.T @ lam), 1.0)
    forces = total * jnp.sum(lam.reshape(-1, _CONE_EDGES, 1) * edges, axis=1)
    return forces, residual


class SqueezeDeltas(NamedTuple):
    """The two parts of a squeeze, (D,) dof increments from the grasp.

    Attributes:
      closing: closes the gap the final stage leaves (`final.clearance`): the least-squares
        dof motion that brings every sample carrying planned force `execution.press_depth`
        past the surface.
      pressing: K_p^-1 J^T f past the surface, the servo offset that exerts the planned forces.
    """

    closing: jax.Array
    pressing: jax.Array


def squeeze_deltas(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, params: params_lib.GraspParams,
                   config: Config, pose: GraspPose | None = None) -> SqueezeDeltas:
    """The closing and pressing parts of the squeeze of one grasp (see `squeeze`)."""
    act = actuator_model(hand)
    pose = grasp_pose(hand, obj, params) if pose is None else pose
    f = jax.lax.stop_gradient(planned_forces(params, config, pose))
    tau = pose.jt(f)  # J^T f
    dtype = pose.q.dtype
    kp = jnp.asarray(act.kp, dtype)
    m = jnp.asarray(act.moment, dtype)
    limit = jnp.asarray(act.force_limit, dtype)
    force = jnp.clip(tau / m, -limit, limit)
    pressing = jnp.where(kp > 0, force / jnp.maximum(kp, 1e-9) / m, 0.0)
    has_force = jnp.sum(jnp.abs(f)) > 0
    pressing = jnp.where(has_force, pressing, -0.05 * pose.away)
    closing = jnp.zeros_like(pressing)
    if config.execution.close_gap:
        extra = None
        if config.execution.close_tips:
            extra = opposed_tip_samples(hand, pose.dist, config.contact.opposition_fingers)
        closing = jnp.where(has_force, _gap_closing(pose, f, config.execution.press_depth,
                                                    extra), 0.0)
    return SqueezeDeltas(closing=jax.lax.stop_gradient(closing), pressing=pressing)


CLOSING_BAND_M = 0.004
"""Samples within this distance of the surface are closed and pressed by the squeeze."""
_CLOSING_LAMBDA = 1e-5  # m^2: a dof moving no contact (|a| << 3 mm/rad) stays put
_MAX_CLOSING = 0.3  # rad
TOUCH_ITERATIONS = 3  # Gauss-Newton steps of `touching_joints`
INSIDE_WEIGHT = 10.0  # of a sample `touching_joints` has pressed in, against 1 for a gap
_MAX_OPENING = 1.0  # rad


def _normal_motion(pose: GraspPose, mask: jax.Array, target: jax.Array,
                   limit: float) -> jax.Array:
    """(D,) argmin_x sum_c w_c (a_c . x - t_c)^2 + _CLOSING_LAMBDA |x|^2 over the samples c
    in `mask` (P,) (bool, or the weights w_c), a_c = J_c^T n_c (`pose.normal_jac`: how the
    dofs move sample c along its outward normal, m/rad), t_c = `target` (P,) the wanted
    outward motion, m; clipped to +-`limit` rad."""
    a = pose.normal_jac
    w = jnp.asarray(mask).astype(a.dtype)
    lhs = (a * w[:, None]).T @ a + _CLOSING_LAMBDA * jnp.eye(a.shape[1], dtype=a.dtype)
    rhs = (a * w[:, None]).T @ target
    x = jnp.linalg.solve(lhs, rhs)
    return jnp.clip(jnp.where(jnp.isfinite(x), x, 0.0), -limit, limit)


def opposed_tip_samples(hand: hand_lib.Hand, dist: jax.Array, others: int) -> jax.Array:
    """(P,) bool: the closest sample of the thumb's fingertip and of the `others` fingertips
    closest to the object (dist (P,) the samples' signed distances; no gradient)."""
    tips, thumb = fingertip_links(hand)
    best = fingertip_samples(hand, dist)  # (T,)
    gap = jnp.where(jnp.arange(len(tips)) == thumb, -jnp.inf, jax.lax.stop_gradient(dist[best]))
    chosen = best[jnp.argsort(gap)[: min(others, len(tips) - 1) + 1]]
    return jnp.zeros(dist.shape, bool).at[chosen].set(True)


def _closing_mask(pose: GraspPose, f: jax.Array) -> jax.Array:
    """(P,) bool: the samples a closing moves, those carrying planned force f (P, 3) or within
    `CLOSING_BAND_M` of the surface."""
    return (jnp.sum(jnp.abs(f), axis=-1) > 0) | (pose.dist < CLOSING_BAND_M)


def _gap_closing(pose: GraspPose, f: jax.Array, depth: float = 0.0,
                 extra: jax.Array | None = None) -> jax.Array:
    """(D,) the `_normal_motion` that brings every sample carrying planned force or within
    `CLOSING_BAND_M` of the surface (or in `extra` (P,) bool) `depth` (m) past it
    (t_c = -(gap_c + depth)), clipped to +-_MAX_CLOSING rad."""
    # every sample near the surface, not only those the plan loads: a link that touches
    # without planned force would otherwise stay put while the others press (on MuJoCo's
    # geometry, pressing all links within 4 mm held 3 of 8 bottle grasps, the loaded ones 2)
    mask = _closing_mask(pose, f)
    if extra is not None:
        mask = mask | extra
    gap = jnp.maximum(pose.dist, 0.0) + depth
    return _normal_motion(pose, mask, -gap, _MAX_CLOSING)


def touching_joints(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF,
                    params: params_lib.GraspParams, config: Config,
                    pose: GraspPose | None = None) -> jax.Array:
    """(J,) the grasp's joints with the gap the final stage leaves closed: the squeeze's
    closing motion (`_gap_closing`) with no press, so every sample it closes touches the
    surface. With `execution.touch_grasp` this is the grasp that is executed: the approach
    ends with the contacts touching together (the pregrasp backs them off alike), and the
    squeeze only presses, where a 1.5 mm gap closed in the squeeze lets the first finger
    that arrives push the free object alone.

    The closing is linear in the dofs; `TOUCH_ITERATIONS` Gauss-Newton steps re-read the
    samples' distances at the new joints, each bringing the closed samples (those the first
    closes) to the surface, or where they were if already inside it, a sample it has pressed
    in weighed `INSIDE_WEIGHT` times a gap: on a 4 cm ball, 11 samples 1.4-4 mm off it, one
    linear step left one 2.6 mm inside (the others 1.1 mm off on average), these 0.9 mm
    (0.7 mm)."""
    pose = grasp_pose(hand, obj, params) if pose is None else pose
    f = jax.lax.stop_gradient(planned_forces(params, config, pose))
    has_force = jnp.sum(jnp.abs(f)) > 0
    mask = _closing_mask(pose, f)
    floor = jax.lax.stop_gradient(jnp.minimum(pose.dist, 0.0))  # the depth a sample keeps
    lower, upper = _dofs(hand, hand.lower), _dofs(hand, hand.upper)
    start = jax.lax.stop_gradient(pose.dofs)

    def step(p, dofs):
        inside = p.dist < floor - 1e-4  # pressed past where it was: weighed to come out first
        weight = jnp.where(mask, jnp.where(inside, INSIDE_WEIGHT, 1.0), 0.0)
        x = dofs + _normal_motion(p, weight, -(p.dist - floor), _MAX_CLOSING)
        return jnp.clip(start + jnp.clip(x - start, -_MAX_CLOSING, _MAX_CLOSING), lower, upper)

    dofs = step(pose, start)  # the first from the pose given, the others re-read at theirs
    dofs = jax.lax.fori_loop(1, TOUCH_ITERATIONS, lambda _, d: step(
        _pose_at(hand, obj, params.wrist_pos, pose.rot, d), d), dofs)
    return dof_joints(hand, jax.lax.stop_gradient(jnp.where(has_force, dofs, start)))


def squeeze(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, params: params_lib.GraspParams,
            config: Config, pose: GraspPose | None = None) -> jax.Array:
    """(J,) squeeze joints: position targets at which the servos exert the planned forces.

    dof target = dof + closing + clip(tau / m, +-force_limit) / (kp * m): `closing` brings
    the samples that carry planned force onto the surface (`squeeze_deltas`; off with
    `execution.close_gap = False`), tau = J^T f the generalized force the planned forces f (on
    the object) need, m the actuator's moment arm on the dof. Dofs without a position actuator
    keep the grasp value. A grasp with no planned force closes each dof slightly (0.05 rad)
    against its opening direction instead.
    """
    pose = grasp_pose(hand, obj, params) if pose is None else pose
    d = squeeze_deltas(hand, obj, params, config, pose)
    target = dof_joints(hand, pose.dofs + d.closing + d.pressing)
    return jnp.clip(target, hand.lower, hand.upper)
