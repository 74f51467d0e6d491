"""The optimisation variables of ONE grasp and their maps to hand configurations.

The finger variables are the hand's D actuated degrees of freedom (`Hand.dof_names`; the
Shadow Hand's tendon-coupled J1 + J2 is one), reparameterised as
`dof_lower + (dof_upper - dof_lower) * sigmoid(z)` (Liu et al. 2020, §F), so the hand never
leaves its limits while the gradient never vanishes at a limit; the J joints are
`coupling @ dof`. The wrist rotation is a 6D rotation (first two matrix columns, Zhou et al.
2019). The Grasp'D relaxation adds desired contact-force variables per task wrench and per
hand sample point.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import pytree, rotations
from graspd_jax.hand import Hand


@pytree.dataclass
class GraspParams:
    """Unconstrained variables of one grasp (object frame = the internal, centred frame).

    Attributes:
      wrist_pos: (3,) root (wrist) position, m.
      wrist_rot6d: (6,) root rotation, first two columns of the rotation matrix.
      joint_logits: (D,) z of `l + (u - l) * sigmoid(z)` per DoF (`Hand.dof_names`).
      force_normal: (W, P) desired normal-force logits; force = scale * softplus(logit), N.
      force_tangent: (W, P, 2) desired tangential-force variables (inside the cone by
        construction, see `contact.desired_forces`).
    """

    wrist_pos: jax.Array
    wrist_rot6d: jax.Array
    joint_logits: jax.Array
    force_normal: jax.Array
    force_tangent: jax.Array


def dofs(hand: Hand, params: GraspParams) -> jax.Array:
    """(D,) DoF values in radians, strictly inside their limits."""
    frac = jax.nn.sigmoid(params.joint_logits)
    return hand.dof_lower + (hand.dof_upper - hand.dof_lower) * frac


def joints(hand: Hand, params: GraspParams) -> jax.Array:
    """(J,) joint angles in radians, `coupling @ dofs`: inside the limits, coupled joints
    equal."""
    d = dofs(hand, params)
    return jnp.asarray(hand.coupling, d.dtype) @ d


def joint_logits_from(hand: Hand, q: jax.Array, margin: float = 1e-3) -> jax.Array:
    """(D,) logits z with `joints(z) ~= q`.

    The DoF are the least-squares solution of `coupling @ dof = q` (a coupled DoF: the mean
    of its joints), clipped `margin` of the range inside the DoF limits.

    Args:
      hand: the hand.
      q: (J,) joint angles, rad.
      margin: fraction of each DoF range kept off its limits.
    """
    dof = jnp.asarray(np.linalg.pinv(hand.coupling), q.dtype) @ q
    frac = (dof - hand.dof_lower) / (hand.dof_upper - hand.dof_lower)
    frac = jnp.clip(frac, margin, 1.0 - margin)
    return jnp.log(frac) - jnp.log1p(-frac)


def wrist_matrix(params: GraspParams) -> jax.Array:
    """(3, 3) wrist rotation."""
    return rotations.rot6d_to_mat(params.wrist_rot6d)


def wrist_quat(params: GraspParams) -> jax.Array:
    """(4,) wrist rotation as a unit quaternion, wxyz."""
    return rotations.mat_to_quat(wrist_matrix(params))


def qpos(hand: Hand, params: GraspParams) -> jax.Array:
    """(7 + J,) MuJoCo qpos: [wrist_pos, wrist_quat (wxyz), joints]."""
    from graspd_jax.hand import qpos_from

    return qpos_from(params.wrist_pos, wrist_quat(params), joints(hand, params))
