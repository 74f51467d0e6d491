"""The Grasp'D contact model: dilated SDF, leaky normal-force gradient, friction cones.

For each hand sample point p (world = object frame):

    d      = sdf(p) - r                        dilated signed distance (r -> 0 over the run)
    n      = grad sdf(p) / |grad sdf(p)|       object outward normal
    f_n    = k_n * max(0, -d)                  normal force magnitude (pushes the object along -n)

`max(0, -d)` is `leaky_penetration`, a custom_vjp whose backward pass is the true derivative
(-1) where d < 0 and `-alpha` where d >= 0: inactive contacts still pass `alpha * k_n * dd/dq`
(the "leaky gradient"), so contacts that do not exist yet still pull the hand.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from graspd_jax import sdf as sdf_lib
from graspd_jax.numerics import safe_normalize, tangent_basis


@jax.custom_vjp
def leaky_penetration(d: jax.Array, alpha: jax.Array) -> jax.Array:
    """max(0, -d) with a leaky gradient.

    Args:
      d: (...) dilated signed distances, m.
      alpha: () leak coefficient in [0, 1].

    Returns:
      (...) penetration depths, m. d/dd is -1 where d < 0 and -alpha elsewhere; no gradient
      flows to alpha.
    """
    return jnp.maximum(0.0, -d)


def _leaky_fwd(d, alpha):
    return jnp.maximum(0.0, -d), (d, alpha)


def _leaky_bwd(res, g):
    d, alpha = res
    slope = jnp.where(d < 0.0, -1.0, -alpha).astype(d.dtype)
    return (g * slope, jnp.zeros_like(alpha))


leaky_penetration.defvjp(_leaky_fwd, _leaky_bwd)


class Contacts(NamedTuple):
    """Contact state of one grasp's P hand sample points.

    Attributes:
      points: (P, 3) world positions, m.
      hand_normals: (P, 3) outward hand-surface normals.
      dist: (P,) true signed distance to the object (no dilation), m.
      normals: (P, 3) object outward unit normals at the points (SDF gradient direction).
      penetration: (P,) max(0, -(dist - r)) with the leaky gradient, m.
      force: (P,) normal force magnitude k_n * penetration, N.
    """

    points: jax.Array
    hand_normals: jax.Array
    dist: jax.Array
    normals: jax.Array
    penetration: jax.Array
    force: jax.Array


def contacts(
    obj: sdf_lib.ObjectSDF,
    points: jax.Array,
    hand_normals: jax.Array,
    *,
    dilation: jax.Array,
    leak: jax.Array,
    stiffness: float,
) -> Contacts:
    """Evaluates the contact model at hand sample points.

    Args:
      obj: the object's SDF.
      points: (P, 3) hand sample points in the object frame.
      hand_normals: (P, 3) their outward normals.
      dilation: () r, m.
      leak: () alpha.
      stiffness: k_n, N/m.
    """
    with jax.named_scope("contact"):
        dist, grad = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj, x))(points)
        normals = safe_normalize(grad)
        pen = leaky_penetration(dist - dilation, leak)
        return Contacts(points, hand_normals, dist, normals, pen, stiffness * pen)


def desired_forces(
    normals: jax.Array, normal_logits: jax.Array, tangent_vars: jax.Array, *, mu: float
) -> tuple[jax.Array, jax.Array]:
    """Desired contact forces on the object, inside the friction cone by construction.

    f = f_n * (-n) + mu * f_n * (b1 t1 + b2 t2) / sqrt(1 + |b|^2), f_n = softplus(logit).

    Args:
      normals: (P, 3) object outward normals.
      normal_logits: (W, P) desired normal-force logits.
      tangent_vars: (W, P, 2) tangential variables b.
      mu: friction coefficient.

    Returns:
      (forces (W, P, 3) N, magnitudes f_n (W, P) N).
    """
    fn = jax.nn.softplus(normal_logits)
    t1, t2 = tangent_basis(normals)
    b = tangent_vars
    shrink = mu / jnp.sqrt(1.0 + jnp.sum(b * b, axis=-1))
    tang = (b[..., 0:1] * t1 + b[..., 1:2] * t2) * shrink[..., None]
    forces = fn[..., None] * (-normals + tang)
    return forces, fn


def task_wrenches(
    mass: float, gravity: float, *, torques: bool, torque: float, dtype=jnp.float32
) -> jax.Array:
    """(W, 6) external wrenches the grasp must resist: the object's weight along +-x, +-y, +-z
    (and, when `torques`, a torque of magnitude `torque` about each of +-x, +-y, +-z)."""
    eye = jnp.eye(3, dtype=dtype)
    dirs = jnp.concatenate([eye, -eye], axis=0)
    forces = jnp.concatenate([mass * gravity * dirs, jnp.zeros((6, 3), dtype)], axis=1)
    if not torques:
        return forces
    tq = jnp.concatenate([jnp.zeros((6, 3), dtype), torque * dirs], axis=1)
    return jnp.concatenate([forces, tq], axis=0)


def net_wrench(points: jax.Array, forces: jax.Array, center: jax.Array) -> jax.Array:
    """(..., 6) total force and torque about `center` of contact forces (..., P, 3) at
    points (P, 3)."""
    f = jnp.sum(forces, axis=-2)
    tau = jnp.sum(jnp.cross(points - center, forces), axis=-2)
    return jnp.concatenate([f, tau], axis=-1)
