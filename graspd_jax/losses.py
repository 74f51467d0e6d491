"""The loss of ONE grasp: pure functions of (params, hand, object SDF, schedule).

`grasp_terms` computes, for one grasp, the terms registered by the methods'
modules (`graspd_jax.objectives`: `graspd` for Grasp'D, `liu2020` for Liu et al. 2020) whose
weight in `config.weights` is non-zero (a zero weight means the term is not even computed);
`total_loss` is their weighted sum. `schedule` anneals Grasp'D's dilation and leak over the
run; `hand_state` is the forward kinematics every term starts from.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from graspd_jax import hand as hand_lib
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config
from graspd_jax.objectives import registry


class Schedule(NamedTuple):
    """Annealed quantities at one step: dilation r (m) and leak alpha."""

    dilation: jax.Array
    leak: jax.Array


def schedule(step: jax.Array, config: Config) -> Schedule:
    """r goes linearly from `dilation_start` to 0 over the first `dilation_end_frac` of the
    run and is held at 0 after; alpha goes linearly from `leak_start` to `leak_end`."""
    c = config.contact
    steps = max(config.optim.steps - 1, 1)
    frac = jnp.clip(step / steps, 0.0, 1.0)
    r = c.dilation_start * jnp.clip(1.0 - frac / max(c.dilation_end_frac, 1e-6), 0.0, 1.0)
    leak = c.leak_start + (c.leak_end - c.leak_start) * frac
    return Schedule(dilation=r, leak=leak)


class HandState(NamedTuple):
    """FK of one grasp in the object frame.

    Attributes:
      joints: (J,) rad. geom_pos: (G, 3). geom_mat: (G, 3, 3).
      points: (P, 3) hand samples. normals: (P, 3) their outward normals.
    """

    joints: jax.Array
    geom_pos: jax.Array
    geom_mat: jax.Array
    points: jax.Array
    normals: jax.Array


def hand_state(hand: hand_lib.Hand, params: params_lib.GraspParams) -> HandState:
    """Forward kinematics: MJX kinematics of the fingers in the wrist frame, then the wrist."""
    return hand_state_at(
        hand, params.wrist_pos, params_lib.wrist_matrix(params), params_lib.joints(hand, params)
    )


def hand_state_at(
    hand: hand_lib.Hand, wrist_pos: jax.Array, wrist_rot: jax.Array, q: jax.Array
) -> HandState:
    """Forward kinematics at a wrist position (3,), rotation (3, 3) and joints (J,)."""
    with jax.named_scope("fk"):
        dtype = q.dtype
        local = hand_lib.qpos_from(
            jnp.zeros(3, dtype), jnp.array([1.0, 0.0, 0.0, 0.0], dtype), q
        )
        gpos, gmat = hand_lib.geom_poses(hand, local)
        gpos_w = gpos @ wrist_rot.T + wrist_pos
        gmat_w = jnp.einsum("ij,gjk->gik", wrist_rot, gmat)
        points, normals = hand_lib.surface_points_from_poses(hand, gpos_w, gmat_w)
        return HandState(q, gpos_w, gmat_w, points, normals)


def grasp_terms(
    params: params_lib.GraspParams,
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    sched: Schedule,
    config: Config,
    selection: dict[str, jax.Array] | None = None,
) -> dict[str, jax.Array]:
    """Every registered loss term (`objectives.registry`) with a non-zero weight in
    `config.weights` (and available for the hand), each a () scalar, in registration order.
    `selection`: the object samples `object_in_hand` / `object_edges` test exactly, by term
    name ((k,) indices, `selected_samples`); without it they rank their own."""
    active = registry.active(config, hand)
    ctx = registry.Context(params, hand, obj, sched, config, hand_state(hand, params),
                           uses_contacts=any(t.contacts for t in active), selection=selection)
    terms: dict[str, jax.Array] = {}
    for t in active:
        with jax.named_scope(t.name):
            terms[t.name] = t.fn(ctx)
    return terms


def total_loss(terms: dict[str, jax.Array], config: Config) -> jax.Array:
    """() weighted sum of `terms` with the weights of `config.weights`."""
    return sum(getattr(config.weights, k) * v for k, v in terms.items())


SELECTED_TERMS = ("object_in_hand", "object_edges")
"""The terms whose object samples `optim.select_every` ranks only every k steps."""


def selected_samples(params: params_lib.GraspParams, hand: hand_lib.Hand,
                     obj: sdf_lib.ObjectSDF, config: Config) -> dict[str, jax.Array]:
    """The object samples of each `SELECTED_TERMS` term on (weight > 0) that it would test
    exactly at this pose: the `config.hand.object_in_hand_points` deepest in the hand
    (`hand.deepest_indices`), by term name; a term that tests every sample is left out."""
    k = config.hand.object_in_hand_points
    hs = hand_state(hand, params)
    points = {"object_in_hand": obj.surface, "object_edges": obj.edges}
    return {name: hand_lib.deepest_indices(hand, hs.geom_pos, hs.geom_mat, points[name], k)
            for name in SELECTED_TERMS
            if getattr(config.weights, name) and 0 < k < points[name].shape[0]}
