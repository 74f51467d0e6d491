"""Initial grasps for ONE optimisation run: wrist poses spread around the object.

An approach direction u is drawn uniformly on the sphere; the first surface point hit by a ray
from outside the object towards its centre along -u is found by sphere tracing the SDF. The
palm is placed `distance` off the surface along the blend of the surface normal and u, facing
it (tilted by a random jitter), with a random roll about the approach axis (or, with
`init.roll = "narrow"`, the roll that puts the hand's thumb-fingers axis along the object's
narrowest width across the approach). With `init.approach = "compact"` u favours the
directions across which the object is least wide (its ends). Fingers start near the hand's
relaxed open posture. Different keys give different starts, hence varied grasps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import hand as hand_lib
from graspd_jax import params as params_lib
from graspd_jax import rotations
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config
from graspd_jax.numerics import safe_normalize, sphere_trace

_TRACE_STEPS = 48
# softplus(-7) ~ 1e-3 N per sample and task: all P samples together ~ the object's weight.
INITIAL_FORCE_LOGIT = -7.0


def _surface_hit(obj: sdf_lib.ObjectSDF, u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """First surface point (3,) along the ray from far outside towards the centre along -u,
    and the object normal (3,) there."""
    start = jnp.sqrt(jnp.max(jnp.sum(obj.surface**2, axis=-1))) + 0.05
    t = sphere_trace(lambda x: sdf_lib.sdf_value(obj, x), u, start, _TRACE_STEPS)
    x = t * u
    _, g = sdf_lib.sdf_value_and_grad(obj, x)
    n = safe_normalize(g)
    n = jnp.where(jnp.sum(n * n) > 0.5, n, u)
    return x, n


def _frame_with_axis(axis: jax.Array, ref: jax.Array) -> jax.Array:
    """(3, 3) rotation whose columns (a, b, c) have c == axis and a in the plane of `ref`."""
    c = axis
    a = safe_normalize(ref - jnp.dot(ref, c) * c)
    b = jnp.cross(c, a)
    return jnp.stack([a, b, c], axis=1)


def opposition_axis(hand: hand_lib.Hand, open_joints: jax.Array) -> jax.Array:
    """(3,) unit axis, wrist frame, in the palm plane, from the mean of the two non-thumb
    fingertips nearest the thumb's to the thumb's (sample centroids of each fingertip link)
    with the fingers at `open_joints` (J,): the span a pinch closes."""
    from graspd_jax import execution

    qpos = hand_lib.qpos_from(jnp.zeros(3), jnp.array([1.0, 0.0, 0.0, 0.0]), open_joints)
    points, _ = hand_lib.surface_points(hand, qpos)
    tips, thumb = execution.fingertip_links(hand)
    link = np.asarray(hand.point_link)
    centre = jnp.stack([jnp.mean(points[link == t], axis=0) for t in tips])  # (T, 3)
    n = safe_normalize(jnp.asarray(hand.palm_normal_local, jnp.float32))
    if len(tips) < 2:
        return _frame_with_axis(n, jnp.array([0.0, 0.0, 1.0]))[:, 0]
    others = jnp.delete(centre, thumb, axis=0)
    near = jnp.argsort(jnp.sum((others - centre[thumb]) ** 2, axis=-1))[:2]
    axis = centre[thumb] - jnp.mean(others[near], axis=0)
    return safe_normalize(axis - jnp.dot(axis, n) * n)


def _widths_across(obj: sdf_lib.ObjectSDF, u: jax.Array, rolls: int,
                   offset: jax.Array | float) -> tuple[jax.Array, jax.Array]:
    """(R, 3) the `rolls` directions perpendicular to u (3,), evenly spaced over a half turn
    from `offset` (a fraction of one spacing), and (R,) the object's extent along each (m, its
    surface samples)."""
    e1 = _frame_with_axis(u, jnp.array([0.3, 0.5, 0.8]))[:, 0]
    e2 = jnp.cross(u, e1)
    ang = (jnp.arange(rolls) + offset) * (jnp.pi / rolls)
    v = jnp.cos(ang)[:, None] * e1 + jnp.sin(ang)[:, None] * e2  # (R, 3)
    proj = obj.surface @ v.T  # (K, R)
    return v, jnp.max(proj, axis=0) - jnp.min(proj, axis=0)


def _narrow_direction(obj: sdf_lib.ObjectSDF, approach: jax.Array, key: jax.Array,
                      config: Config) -> jax.Array:
    """(3,) unit direction perpendicular to `approach` along which the object is narrowest
    (its surface samples' extent), chosen at random among the `init.roll_candidates` evenly
    spaced directions within `init.roll_width_jitter` of the narrowest, random sign."""
    ic = config.init
    k_off, k_pick, k_sign = jax.random.split(key, 3)
    v, width = _widths_across(obj, approach, ic.roll_candidates, jax.random.uniform(k_off))
    ok = width <= jnp.min(width) + ic.roll_width_jitter
    pick = jnp.argmax(jnp.where(ok, jax.random.uniform(k_pick, width.shape), -1.0))
    sign = jnp.where(jax.random.bernoulli(k_sign), 1.0, -1.0)
    return sign * v[pick]


def _cross_widths(obj: sdf_lib.ObjectSDF, u: jax.Array, rolls: int) -> jax.Array:
    """() the object's narrowest plus widest extent (m, its surface samples) across the
    direction u (3,), over `rolls` evenly spaced directions perpendicular to it."""
    _, width = _widths_across(obj, u, rolls, 0.0)
    return jnp.min(width) + jnp.max(width)


def approach_direction(obj: sdf_lib.ObjectSDF, key: jax.Array, config: Config) -> jax.Array:
    """(3,) unit direction the start's ray comes from: uniform on the sphere, or with
    `init.approach = "compact"` one of `approach_candidates` uniform directions drawn with
    probability ~ exp(-(w - w_min) / approach_softness), w = `_cross_widths`."""
    ic = config.init
    if ic.approach != "compact":
        return safe_normalize(jax.random.normal(key, (3,)))
    k_dir, k_pick = jax.random.split(key)
    u = jax.vmap(safe_normalize)(jax.random.normal(k_dir, (ic.approach_candidates, 3)))
    w = jax.vmap(lambda x: _cross_widths(obj, x, ic.roll_candidates))(u)
    logits = -(w - jnp.min(w)) / max(ic.approach_softness, 1e-6)
    return u[jax.random.categorical(k_pick, logits)]


def sample_initial(
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    key: jax.Array,
    config: Config,
    num_tasks: int,
    open_joints: jax.Array,
) -> params_lib.GraspParams:
    """One initial GraspParams.

    Args:
      hand: the hand.
      obj: the object SDF (internal, centred frame).
      key: PRNG key of this grasp.
      config: run configuration (its `init` section).
      num_tasks: W, number of task wrenches (desired-force sets).
      open_joints: (J,) relaxed open posture (`hand.open_joints`), jittered here (then
        projected onto the DoF by `params.joint_logits_from`).

    Returns:
      GraspParams with force_normal (W, P) and force_tangent (W, P, 2).
    """
    ic = config.init
    k_dir, k_tilt, k_roll, k_pos, k_joint = jax.random.split(key, 5)
    u = approach_direction(obj, k_dir, config)
    surf, n = _surface_hit(obj, u)
    approach = safe_normalize(n + u)
    tilt = ic.jitter_angle * jax.random.normal(k_tilt, (3,))
    approach = safe_normalize(approach + jnp.cross(tilt, approach))
    palm_target = surf + ic.distance * approach + ic.jitter_pos * jax.random.normal(k_pos, (3,))

    # Wrist rotation R maps the palm's outward normal (wrist frame) to -approach.
    roll = jax.random.uniform(k_roll, (), minval=0.0, maxval=2.0 * jnp.pi)
    ref = jnp.array([jnp.cos(roll), jnp.sin(roll), 0.3])
    ref = jnp.where(jnp.abs(approach[2]) > 0.9, jnp.array([jnp.cos(roll), 0.3, jnp.sin(roll)]), ref)
    palm_n = jnp.asarray(hand.palm_normal_local, jnp.float32)
    if ic.roll == "narrow":  # the thumb-fingers axis along the narrowest width
        world = _frame_with_axis(-approach, _narrow_direction(obj, approach, k_roll, config))
        local = _frame_with_axis(palm_n, opposition_axis(hand, open_joints))
    else:
        world = _frame_with_axis(-approach, ref)  # columns: world images of the local frame
        local = _frame_with_axis(palm_n, jnp.array([0.0, 0.0, 1.0]))
    rot = world @ local.T
    wrist_pos = palm_target - rot @ jnp.asarray(hand.palm_center_local, jnp.float32)

    q0 = open_joints + ic.joint_jitter * jax.random.normal(k_joint, open_joints.shape)
    p = hand.points_local.shape[0]
    return params_lib.GraspParams(
        wrist_pos=wrist_pos,
        wrist_rot6d=rotations.mat_to_rot6d(rot),
        joint_logits=params_lib.joint_logits_from(hand, q0),
        force_normal=jnp.full((num_tasks, p), INITIAL_FORCE_LOGIT, jnp.float32),
        force_tangent=jnp.zeros((num_tasks, p, 2)),
    )
