"""Forward kinematics of a hand's kinematic tree, level by level (what `mj_kinematics` does).

MJX's ``kinematics`` is general (every joint type, mocap bodies, sites, cameras, lights) and
traces thousands of operations for a 25-body hand; every loss, the pregrasp path and the
squeeze call it, so it dominated tracing and compile time (``benchmarks/compile_time.py``).
This computes only what a hand needs: body and geom poses for free, hinge and slide joints,
bodies of one tree depth at once (about 8 levels for the Shadow Hand). A model with another
joint type (ball) is handled by `supports` returning False; `hand.geom_poses` then falls back
to MJX.

The arithmetic is MuJoCo's (``engine_core_smooth.c``, ``mj_kinematics``): a body's frame is
its parent's composed with ``body_pos``/``body_quat``; a hinge rotates it by
``qpos - qpos0`` about ``jnt_axis`` through ``jnt_pos``; a slide translates it along the axis;
a free joint sets it from qpos (quaternion normalised). Frames are rotation matrices rather
than MuJoCo's quaternions (equal to float32 rounding). Checked against MuJoCo C in
``tests/test_kinematics.py``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import rotations

FREE, BALL, SLIDE, HINGE = 0, 1, 2, 3  # mjtJoint


class Level(NamedTuple):
    """The bodies of one tree depth: ids (B,), parent ids (B,), and per joint slot k the
    joint ids (B,) of each body's k-th joint, -1 where it has fewer (static numpy)."""

    bodies: np.ndarray
    parents: np.ndarray
    joints: tuple[np.ndarray, ...]


def supports(model) -> bool:
    """True when every joint is free, hinge or slide, and a free joint is its body's only one."""
    jtype = np.asarray(model.jnt_type)
    if np.any(jtype == BALL):
        return False
    for b in np.flatnonzero(np.asarray(model.body_jntnum) > 1):
        adr, num = int(model.body_jntadr[b]), int(model.body_jntnum[b])
        if np.any(jtype[adr:adr + num] == FREE):
            return False
    return True


@functools.lru_cache(maxsize=16)
def _levels(parent: tuple[int, ...], jntadr: tuple[int, ...], jntnum: tuple[int, ...]
            ) -> tuple[Level, ...]:
    depth = [0] * len(parent)
    for b in range(1, len(parent)):  # MuJoCo orders bodies so a parent precedes its children
        depth[b] = depth[parent[b]] + 1
    levels = []
    for d in range(1, max(depth, default=0) + 1):
        bodies = np.array([b for b in range(len(parent)) if depth[b] == d], np.int32)
        slots = max((jntnum[b] for b in bodies), default=0)
        joints = tuple(np.array([jntadr[b] + k if k < jntnum[b] else -1 for b in bodies],
                                np.int32) for k in range(slots))
        levels.append(Level(bodies, np.array([parent[b] for b in bodies], np.int32), joints))
    return tuple(levels)


def levels(model) -> tuple[Level, ...]:
    """The tree's levels, depth 1 first (world is body 0)."""
    as_tuple = lambda a: tuple(int(x) for x in np.asarray(a))  # noqa: E731
    return _levels(as_tuple(model.body_parentid), as_tuple(model.body_jntadr),
                   as_tuple(model.body_jntnum))


_quat_to_mat = jax.vmap(rotations.quat_to_mat)  # (N, 4) -> (N, 3, 3), normalised first


_LEVI_CIVITA = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI_CIVITA[_i, _j, _k], _LEVI_CIVITA[_i, _k, _j] = 1.0, -1.0


def _put(new: jax.Array, old: jax.Array, rows: np.ndarray) -> jax.Array:
    """new where the static (B,) mask ``rows`` is True, else old (leading axis B)."""
    if rows.all():
        return new
    return jnp.where(jnp.asarray(rows).reshape((-1,) + (1,) * (new.ndim - 1)), new, old)


def forward(model, qpos: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """World positions (nbody, 3) and rotation matrices (nbody, 3, 3) of every body, and every
    joint's world anchor (njnt, 3) and axis (njnt, 3), as MuJoCo's
    ``xanchor``/``xaxis``: where and about (along) what the joint moves its body at this
    configuration (a free joint's rows are its body's position and zero).

    Frames are composed as rotation matrices (a hinge's by Rodrigues' formula with its
    constant axis): a few dozen operations a tree level, which keeps every program that
    differentiates or vmaps the kinematics small to trace and compile."""
    dtype = qpos.dtype
    jtype = np.asarray(model.jnt_type)
    qadr = np.asarray(model.jnt_qposadr)
    njnt = int(jtype.size)
    body_pos = jnp.asarray(model.body_pos, dtype)
    body_mat = _quat_to_mat(jnp.asarray(model.body_quat, dtype))
    jnt_axis = jnp.asarray(model.jnt_axis, dtype)
    jnt_pos = jnp.asarray(model.jnt_pos, dtype)
    qpos0 = jnp.asarray(model.qpos0, dtype)
    skew = jnp.einsum("ijk,nj->nik", jnp.asarray(_LEVI_CIVITA, dtype), jnt_axis)  # a x v = K v
    skew2 = skew @ skew
    eye = jnp.eye(3, dtype=dtype)
    xanchor = jnp.zeros((njnt, 3), dtype)
    xaxis = jnp.zeros((njnt, 3), dtype)
    pos, mat = jnp.zeros((1, 3), dtype), eye[None]  # the world body
    prev = np.zeros(1, np.int32)
    out_pos, out_mat = [pos], [mat]
    tree = levels(model)
    for lv in tree:
        row = {int(b): i for i, b in enumerate(prev)}  # a parent lies one level up
        at = np.array([row[int(p)] for p in lv.parents], np.int32)
        pmat = mat[at]
        pos = pos[at] + jnp.einsum("bij,bj->bi", pmat, body_pos[lv.bodies])
        mat = pmat @ body_mat[lv.bodies]
        for slot in lv.joints:
            j = np.maximum(slot, 0)
            t = np.where(slot >= 0, jtype[j], -1)
            free, hinge, slide = t == FREE, t == HINGE, t == SLIDE
            if free.any():
                rows, a = np.flatnonzero(free), qadr[j[free]]
                pos = pos.at[rows].set(qpos[a[:, None] + np.arange(3)])
                mat = mat.at[rows].set(_quat_to_mat(qpos[a[:, None] + 3 + np.arange(4)]))
                xanchor = xanchor.at[j[free]].set(pos[rows])
            moving = hinge | slide
            if not moving.any():
                continue
            value = qpos[qadr[j]] - qpos0[qadr[j]]
            anchor = pos + jnp.einsum("bij,bj->bi", mat, jnt_pos[j])
            axis = jnp.einsum("bij,bj->bi", mat, jnt_axis[j])
            xanchor = xanchor.at[j[moving]].set(anchor[moving] if not moving.all() else anchor)
            xaxis = xaxis.at[j[moving]].set(axis[moving] if not moving.all() else axis)
            if hinge.any():
                angle = value[:, None, None]
                local = eye + jnp.sin(angle) * skew[j] + (1.0 - jnp.cos(angle)) * skew2[j]
                rotated = mat @ local
                moved = anchor - jnp.einsum("bij,bj->bi", rotated, jnt_pos[j])
                pos, mat = _put(moved, pos, hinge), _put(rotated, mat, hinge)
            if slide.any():
                pos = _put(pos + axis * value[:, None], pos, slide)
        out_pos.append(pos)
        out_mat.append(mat)
        prev = lv.bodies
    order = np.concatenate([np.zeros(1, np.int32)] + [lv.bodies for lv in tree])
    inverse = np.argsort(order)
    return (jnp.concatenate(out_pos)[inverse], jnp.concatenate(out_mat)[inverse],
            xanchor, xaxis)


def ancestor_joints(model) -> np.ndarray:
    """(nbody, njnt) bool, True where joint j moves body b (its body is b or an ancestor)."""
    parent = np.asarray(model.body_parentid)
    jbody = np.asarray(model.jnt_bodyid)
    out = np.zeros((parent.size, jbody.size), bool)
    for b in range(parent.size):
        a = b
        while True:
            out[b] |= jbody == a
            if a == 0:
                break
            a = int(parent[a])
    return out


def point_jacobian(model, xanchor: jax.Array, xaxis: jax.Array, points: jax.Array,
                   point_body: np.ndarray, columns: np.ndarray) -> jax.Array:
    """(P, 3, K) d points / d qpos[columns]: the Jacobian of world points (P, 3) fixed to the
    bodies ``point_body`` (P,) with respect to the hinge and slide coordinates at the qpos
    addresses ``columns`` (K,): axis x (p - anchor) for a hinge, the axis for a slide, zero
    for a joint that does not move the point's body (MuJoCo's ``mj_jac``). ``xanchor``,
    ``xaxis``: (njnt, 3) from `forward` at the points' configuration. Static numpy
    ``point_body`` and ``columns``; ``columns`` must not address a free joint."""
    jtype = np.asarray(model.jnt_type)
    joint_of = {int(a): j for j, a in enumerate(np.asarray(model.jnt_qposadr))
                if jtype[j] in (HINGE, SLIDE)}
    if any(int(c) not in joint_of for c in columns):
        raise ValueError(f"columns {list(columns)} must each address a hinge or slide joint")
    jnt = np.array([joint_of[int(c)] for c in columns], np.int32)
    mask = ancestor_joints(model)[np.asarray(point_body)][:, jnt]  # (P, K)
    axis, anchor = xaxis[jnt], xanchor[jnt]  # (K, 3)
    rot = jnp.cross(axis[None], points[:, None, :] - anchor[None])  # (P, K, 3)
    col = jnp.where(jnp.asarray(jtype[jnt] == HINGE)[None, :, None], rot, axis[None])
    return jnp.moveaxis(jnp.where(mask[..., None], col, 0.0), 1, 2)


def geom_poses(model, qpos: jax.Array, geom_ids: np.ndarray) -> tuple[jax.Array, jax.Array]:
    """World positions (G, 3) and rotation matrices (G, 3, 3) of the geoms ``geom_ids``."""
    xpos, xmat, _, _ = forward(model, qpos)
    return geom_poses_of(model, xpos, xmat, geom_ids)


def geom_poses_of(model, xpos: jax.Array, xmat: jax.Array, geom_ids: np.ndarray
                  ) -> tuple[jax.Array, jax.Array]:
    """`geom_poses` from the body poses xpos (nbody, 3), xmat (nbody, 3, 3) of `forward`."""
    body = np.asarray(model.geom_bodyid)[geom_ids]
    gpos = jnp.asarray(model.geom_pos, xpos.dtype)[geom_ids]
    gmat = _quat_to_mat(jnp.asarray(model.geom_quat, xpos.dtype)[geom_ids])
    bmat = xmat[body]
    return xpos[body] + jnp.einsum("gij,gj->gi", bmat, gpos), bmat @ gmat
