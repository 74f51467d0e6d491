"""The rollout protocol of :mod:`graspd_jax.evaluate.simulate`, batched in MJX (JAX pipeline).

``EvalConfig(simulator="mjx")`` runs the rollouts of an object's grasps batched in one
compiled function: the same start states (hand placed at
the pregrasp, ``mj_forward`` in MuJoCo C), the same open-loop targets (the approach's wrist
mocap path and finger targets, the squeeze, then six pulls with the force on the object's
centre of mass, targets held at squeeze), the same check times and the same success test on
the object's pose at the checks. The start check, the penetrations and the fingertip contacts
after the squeeze are measured by MuJoCo C on the reference geometry, the last one on the
state MJX reached after the squeeze, so :class:`~graspd_jax.evaluate.simulate.SimResult` has
the same fields either way.

The closing phase runs once per grasp and its MJX state (time, qpos, qvel, act and the
solver's warm start: all a step carries over) is copied into the six pulls, which is the same
as running the six identical closings as the C path does (MJX is deterministic), at less than
half the steps. One function is compiled per object: ``gcd(closing steps, check steps)``
steps of N rollouts (N = ``mjx_batch`` rounded up to a multiple of 6; by default 6 x the
object's grasp count on a GPU, the grasp count elsewhere), called for the closings of N
grasps at a time (padded past the last grasp), then for the pulls of N / 6 grasps x 6
directions, from Python between chunks of steps (compilation, not the dispatch,
dominates on a CPU: ~100 s for the test cage on 2 busy cores).

Deviations from the MuJoCo C rollouts (the reference):
  * geometry (:func:`~graspd_jax.evaluate.simulate.mjx_variant`): cylinders collide as inscribed
    prisms (``mjx_cylinder_sides`` sides), meshes through hulls of at most
    ``mjx_hull_vertices`` vertices, margins zeroed;
  * no noslip iterations (MJX has no noslip solver; the protocol's C rollouts use 2);
  * with ``mjx_ls_iterations`` set, that many linesearch iterations at most (C: 50, which it
    rarely reaches, while MJX under ``vmap`` computes all of them at every solver iteration);
  * MJX's collision functions give up to 4 contacts per convex pair (a contact manifold, by
    separating axes and face clipping), MuJoCo C's its own (libccd / native CCD, multiccd on
    by default in 3.17; turning it off changed none of 12 cone verdicts); every pair is
    tested at every step (no broadphase), so the cost grows with hand geoms × object pieces;
  * hand–hand body pairs that stay farther apart than ``mjx_self_margin_m`` (1 cm) at every
    sampled configuration of the grasps' paths are excluded
    (:func:`~graspd_jax.evaluate.simulate.cull_hand_pairs`; on the Shadow Hand 1167 → ~370
    contact slots), or every hand–hand pair with ``mjx_hand_hand=False`` (~115 slots left):
    the hand–hand mesh pairs (pads, prisms) dominate MJX's compilation and step time;
  * float32 unless ``mjx_float64`` (MuJoCo C is float64);
  * the Newton solver's elliptic-cone Hessian is assembled by blocks
    (:mod:`~graspd_jax.evaluate.mjx_solver`: the same matrix, ~29x faster a step);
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

from graspd_jax.evaluate import mjx_solver
from graspd_jax.evaluate import simulate as S


@functools.partial(jax.jit, static_argnames=("mocap_id",))
def _steps(mx, d, ctrl, mpos, mquat, xfrc, *, mocap_id):
    """L steps of N rollouts (the one compiled function: closing and pulls alike).

    Args:
      d: batched mjx.Data (N,); ctrl (L, N, nu), mpos (L, N, 3), mquat (L, N, 4): targets and
        wrist mocap pose per step; xfrc (N, nbody, 6): applied forces, held.
    """
    step = jax.vmap(mjx.step, in_axes=(None, 0))

    def body(d, x):
        c, p, q = x
        d = d.replace(ctrl=c, xfrc_applied=xfrc, mocap_pos=d.mocap_pos.at[:, mocap_id].set(p),
                      mocap_quat=d.mocap_quat.at[:, mocap_id].set(q))
        return step(mx, d), None

    d, _ = jax.lax.scan(body, d, (ctrl, mpos, mquat))
    return d


def pull_grasps_per_call(n: int, mjx_batch: int | None, gpu: bool) -> int:
    """Grasps whose six pulls run in one call (6 x that: the rollouts of every call).

    ``mjx_batch`` rollouts rounded up to a multiple of 6, at most six per grasp; ``None``:
    every pull of the ``n`` grasps on a GPU, ``n`` rollouts elsewhere.
    """
    nd = len(S.DIRECTIONS)
    per_call = mjx_batch or (nd * n if gpu else n)
    return max(1, -(-min(nd * n, int(per_call)) // nd))


_STATE = ("time", "qpos", "qvel", "act", "qacc_warmstart")
"""What an MJX step carries from one step to the next (everything else is recomputed)."""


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
    ctrl = np.concatenate([S.targets(u_pre, u_gra, sch.grasp_waypoints, sch.grasp_substeps),
                           S.targets(u_gra, u_squ, sch.squeeze_waypoints,
                                      sch.squeeze_substeps)], axis=1)
    t = ctrl.shape[1]
    mpos = np.empty((n, t, 3))
    mquat = np.empty((n, t, 4))
    mpos[:, :g] = S.targets(pos_pre, pos, sch.grasp_waypoints, sch.grasp_substeps)
    mquat[:, :g] = np.repeat(S.slerp(quat_pre, quat, np.arange(1, sch.grasp_waypoints + 1)
                                     / sch.grasp_waypoints), sch.grasp_substeps, axis=1)
    mpos[:, g:], mquat[:, g:] = pos[:, None], quat[:, None]
    nd = len(S.DIRECTIONS)
    forces = force * S.DIRECTIONS
    b = pull_grasps_per_call(n, config.mjx_batch, jax.default_backend() == "gpu")
    rows = nd * b  # rollouts per call: the closings of `rows` grasps, the pulls of b x 6
    chunk = int(np.gcd(t, sch.check_steps))  # steps per call: one compiled shape throughout
    obj_out = np.zeros((n, nd, sch.checks, 7))
    closed_out = np.zeros((n, nstate))
    if n == 0:
        return obj_out, closed_out
    x64 = jax.enable_x64(True) if config.mjx_float64 else contextlib.nullcontext()
    with x64, mjx_solver.patched():  # traced inside: the compiled steps keep the block Hessian
        mx = _put(m, bool(config.mjx_float64))
        d = mjx.make_data(mx)
        f = d.qpos.dtype
        blank = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (rows, *x.shape)), d)
        zero_xfrc = jnp.zeros((rows, m.nbody, 6), f)

        def run(dd, c, p, q, xfrc, steps):
            for lo in range(0, steps, chunk):
                dd = _steps(mx, dd, *(jnp.asarray(np.swapaxes(a[:, lo:lo + chunk], 0, 1), f)
                                      for a in (c, p, q)), xfrc, mocap_id=scene.mocap_id)
            return dd

        # closing: rows grasps at a time (each closing once; the C path runs it six times)
        closed = {k: np.zeros((n, *getattr(d, k).shape)) for k in _STATE}
        for lo in range(0, n, rows):
            idx = np.minimum(np.arange(lo, lo + rows), n - 1)  # pad: one compiled shape
            d0 = blank.replace(time=jnp.asarray(init[idx, 0], f),
                               qpos=jnp.asarray(init[idx, 1:1 + nq], f),
                               qvel=jnp.asarray(init[idx, 1 + nq:1 + nq + nv], f),
                               act=jnp.asarray(init[idx, 1 + nq + nv:1 + nq + nv + na], f))
            dd = run(d0, ctrl[idx], mpos[idx], mquat[idx], zero_xfrc, t)
            keep = slice(0, min(rows, n - lo))
            for k in _STATE:
                closed[k][lo:lo + rows] = np.asarray(getattr(dd, k), np.float64)[keep]
        closed_out[:, 0] = closed["time"]
        closed_out[:, 1:1 + nq] = closed["qpos"]
        closed_out[:, 1 + nq:1 + nq + nv] = closed["qvel"]
        closed_out[:, 1 + nq + nv:1 + nq + nv + na] = closed["act"]

        # pulls: b grasps x 6 directions, from the closed state (warm start included)
        xfrc = np.zeros((rows, m.nbody, 6))
        xfrc[:, scene.object_body, :3] = np.tile(forces, (b, 1))
        xfrc = jnp.asarray(xfrc, f)
        cs, adr = sch.check_steps, scene.object_qposadr
        for lo in range(0, n, b):
            g = np.repeat(np.minimum(np.arange(lo, lo + b), n - 1), nd)  # grasp-major rows
            dd = blank.replace(**{k: jnp.asarray(closed[k][g], f) for k in _STATE})
            hold = [np.broadcast_to(a[g][:, None], (rows, cs, a.shape[1]))
                    for a in (u_squ, pos, quat)]
            out = np.zeros((rows, sch.checks, 7))
            for k in range(sch.checks):
                dd = run(dd, *hold, xfrc, cs)
                out[:, k] = np.asarray(dd.qpos[:, adr:adr + 7], np.float64)
            keep = min(b, n - lo)
            obj_out[lo:lo + keep] = out.reshape(b, nd, sch.checks, 7)[:keep]
    return obj_out, closed_out
