"""The rollout protocol of :mod:`graspd_jax.evaluate.simulate`, batched in MJX (JAX pipeline).

``EvalConfig(simulator="mjx")`` runs the rollouts of every (grasp, direction) pair of an object
in one compiled call (or ``mjx_batch`` grasps per call): the same start states (hand placed at
the pregrasp, ``mj_forward`` in MuJoCo C), the same open-loop targets (the approach's wrist
mocap path and finger targets, the squeeze, then six pulls with the force on the object's
centre of mass, targets held at squeeze), the same check times and the same success test on
the object's pose at the checks. The start check, the penetrations and the fingertip contacts
after the squeeze are measured by MuJoCo C on the reference geometry, the last one on the
state MJX reached after the squeeze, so :class:`~graspd_jax.evaluate.simulate.SimResult` has
the same fields either way.

The closing phase runs once per grasp and its full MJX state (the solver's warm start
included) is copied into the six pulls, which is the same as running the six identical
closings as the C path does (MJX is deterministic), at less than half the steps.

Deviations from the MuJoCo C rollouts (the reference):
  * geometry (:func:`~graspd_jax.evaluate.simulate.mjx_variant`): cylinders collide as inscribed
    prisms (``mjx_cylinder_sides`` sides), meshes through hulls of at most
    ``mjx_hull_vertices`` vertices, margins zeroed;
  * no noslip iterations (MJX has no noslip solver; the protocol's C rollouts use 2);
  * MJX's collision functions give up to 4 contacts per convex pair (a contact manifold), where
    MuJoCo C's convex–convex test gives one (no multiccd); every pair is tested at every
    step (no broadphase), so the cost grows with hand geoms × object pieces;
  * float32 unless ``mjx_float64`` (MuJoCo C is float64);
  * everything else (Newton solver, its iterations and tolerance, elliptic cones, condim 4,
    impratio, implicitfast, the weld, actuators, solref / solimp, friction) is the same model.
"""

from __future__ import annotations

import contextlib
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from graspd_jax.evaluate import simulate as S


@functools.partial(jax.jit, static_argnames=("checks", "check_steps", "mocap_id", "obj_body",
                                             "obj_adr"))
def _run(mx, d0, ctrl, mpos, mquat, u_squ, pos, quat, forces, *, checks, check_steps,
         mocap_id, obj_body, obj_adr):
    """Closing (scan over the per-step targets) then the pulls (B grasps x D directions).

    Args:
      d0: batched mjx.Data (B,); ctrl (B, T, nu), mpos (B, T, 3), mquat (B, T, 4): closing
        targets and wrist mocap pose per step; u_squ (B, nu), pos (B, 3), quat (B, 4): held
        during the pulls; forces (D, 3).

    Returns:
      object qpos at the checks (B, D, K, 7), the batched Data after the closing.
    """
    step = jax.vmap(mjx.step, in_axes=(None, 0))

    def close(d, x):
        c, p, q = x
        d = d.replace(ctrl=c, mocap_pos=d.mocap_pos.at[:, mocap_id].set(p),
                      mocap_quat=d.mocap_quat.at[:, mocap_id].set(q))
        return step(mx, d), None

    time_major = (jnp.swapaxes(ctrl, 0, 1), jnp.swapaxes(mpos, 0, 1), jnp.swapaxes(mquat, 0, 1))
    closed, _ = jax.lax.scan(close, d0, time_major)
    b, nd = ctrl.shape[0], forces.shape[0]

    def rep(x):
        return jnp.repeat(x, nd, axis=0)  # grasp-major: row = grasp * D + direction

    d = jax.tree_util.tree_map(rep, closed)
    xfrc = jnp.zeros_like(d.xfrc_applied).at[:, obj_body, :3].set(jnp.tile(forces, (b, 1)))
    d = d.replace(ctrl=rep(u_squ), xfrc_applied=xfrc,
                  mocap_pos=d.mocap_pos.at[:, mocap_id].set(rep(pos)),
                  mocap_quat=d.mocap_quat.at[:, mocap_id].set(rep(quat)))

    def pull(d, _):
        d = jax.lax.fori_loop(0, check_steps, lambda i, d: step(mx, d), d)
        return d, d.qpos[:, obj_adr:obj_adr + 7]

    _, obj = jax.lax.scan(pull, d, None, length=checks)  # (K, B*D, 7)
    obj = jnp.swapaxes(obj, 0, 1).reshape(b, nd, checks, 7)
    return obj, closed


_MODELS: dict[int, tuple] = {}


def _put(model: mujoco.MjModel, float64: bool):
    """mjx.put_model, memoised for the last few models (by identity)."""
    key = (id(model), float64)
    hit = _MODELS.get(key)
    if hit is None or hit[0] is not model:
        if len(_MODELS) >= 4:
            _MODELS.pop(next(iter(_MODELS)))
        hit = (model, mjx.put_model(model))
        _MODELS[key] = hit
    return hit[1]


def rollouts(scene: S.SimScene, sch: S.Schedule, init: np.ndarray, u_pre, u_gra, u_squ,
             pos_pre, quat_pre, pos, quat, force: float, config) -> tuple[np.ndarray, np.ndarray]:
    """The protocol's rollouts of n grasps in MJX.

    Args:
      scene: with ``mjx_model`` (``build_scene`` under ``simulator="mjx"``).
      init: (n, nstate) MuJoCo C start states (``mjSTATE_FULLPHYSICS``).
      u_pre, u_gra, u_squ: (n, nu) actuator targets; pos_pre, quat_pre, pos, quat: wrist poses.
      force: pull magnitude, N.

    Returns:
      object qpos at the checks (n, 6, K, 7) and the MuJoCo C state vectors after the squeeze
      (n, nstate; time, qpos, qvel, act), as the C path's ``_rollout_chunk``.
    """
    m = scene.mjx_model
    if m is None:
        raise ValueError("the scene has no MJX model: build it with simulator='mjx'")
    n = len(init)
    nq, nv, na = m.nq, m.nv, m.na
    nstate = init.shape[1]
    g = sch.grasp_waypoints * sch.grasp_substeps
    ctrl = np.concatenate([S._targets(u_pre, u_gra, sch.grasp_waypoints, sch.grasp_substeps),
                           S._targets(u_gra, u_squ, sch.squeeze_waypoints,
                                      sch.squeeze_substeps)], axis=1)
    t = ctrl.shape[1]
    mpos = np.empty((n, t, 3))
    mquat = np.empty((n, t, 4))
    mpos[:, :g] = S._targets(pos_pre, pos, sch.grasp_waypoints, sch.grasp_substeps)
    mquat[:, :g] = np.repeat(S.slerp(quat_pre, quat, np.arange(1, sch.grasp_waypoints + 1)
                                     / sch.grasp_waypoints), sch.grasp_substeps, axis=1)
    mpos[:, g:], mquat[:, g:] = pos[:, None], quat[:, None]
    forces = force * S.DIRECTIONS
    batch = n if not config.mjx_batch else min(n, int(config.mjx_batch))
    obj_out = np.zeros((n, len(S.DIRECTIONS), sch.checks, 7))
    closed_out = np.zeros((n, nstate))
    if n == 0:
        return obj_out, closed_out
    x64 = jax.enable_x64(True) if config.mjx_float64 else contextlib.nullcontext()
    with x64:
        mx = _put(m, bool(config.mjx_float64))
        d = mjx.make_data(mx)
        ftype = d.qpos.dtype
        for lo in range(0, n, batch):
            idx = np.arange(lo, lo + batch)
            idx = np.minimum(idx, n - 1)  # pad the last chunk (one compiled shape)
            d0 = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), d)
            d0 = d0.replace(time=jnp.asarray(init[idx, 0], ftype),
                            qpos=jnp.asarray(init[idx, 1:1 + nq], ftype),
                            qvel=jnp.asarray(init[idx, 1 + nq:1 + nq + nv], ftype),
                            act=jnp.asarray(init[idx, 1 + nq + nv:1 + nq + nv + na], ftype))
            obj, closed = _run(
                mx, d0, *(jnp.asarray(a[idx], ftype) for a in (ctrl, mpos, mquat, u_squ, pos,
                                                               quat)),
                jnp.asarray(forces, ftype), checks=sch.checks, check_steps=sch.check_steps,
                mocap_id=scene.mocap_id, obj_body=scene.object_body,
                obj_adr=scene.object_qposadr)
            keep = slice(0, min(batch, n - lo))
            obj_out[lo:lo + batch][keep] = np.asarray(obj, np.float64)[keep]
            state = np.zeros((batch, nstate))
            state[:, 0] = np.asarray(closed.time)
            state[:, 1:1 + nq] = np.asarray(closed.qpos)
            state[:, 1 + nq:1 + nq + nv] = np.asarray(closed.qvel)
            state[:, 1 + nq + nv:1 + nq + nv + na] = np.asarray(closed.act)
            closed_out[lo:lo + batch][keep] = state[keep]
    return obj_out, closed_out
