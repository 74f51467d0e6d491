"""Where an MJX step of the evaluation scene spends its time, stage by stage.

    python benchmarks/mjx_step_profile.py --object box --size 0.16 --batch 6

Builds the MJX model that ``EvalConfig(simulator="mjx", mjx_hand_hand=False)`` simulates (the
Shadow Hand and one bundled object), then times, batched over ``--batch`` copies of its
default state, jitted prefixes of ``mjx.forward`` (kinematics to ``factor_m``, + collision,
+ ``make_constraint``, + velocity / actuation / acceleration, + the constraint solver) and a
whole ``mjx.step``, with MJX's own elliptic-cone Newton Hessian and with
:mod:`graspd_jax.evaluate.mjx_solver`'s (compile time and run time apart; run: mean of
``--repeat`` calls). The two solvers' accelerations are compared too.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import collision_driver, constraint, smooth, solver
from mujoco.mjx._src import forward as F
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, core, mjx_solver, simulate

STAGES = ("factor_m", "collision", "make_constraint", "acceleration", "solve")


def prefix(stage: str):
    """``mjx.forward`` up to and including ``stage`` (one of ``STAGES``)."""
    def f(m, d):
        for fn in (smooth.kinematics, smooth.com_pos, smooth.tendon, smooth.crb,
                   smooth.tendon_armature, smooth.factor_m):
            d = fn(m, d)
        if stage == "factor_m":
            return d
        d = collision_driver.collision(m, d)
        if stage == "collision":
            return d
        d = constraint.make_constraint(m, d)
        if stage == "make_constraint":
            return d
        d = smooth.transmission(m, d)
        d = F.fwd_acceleration(m, F.fwd_actuation(m, F.fwd_velocity(m, d)))
        if stage == "acceleration":
            return d
        return solver.solve(m, d)
    return f


def timed(fn, mx, d, repeat: int, patch: bool):
    """(compile + first call s, mean run s, output) of ``jit(vmap(fn))``."""
    f = jax.jit(jax.vmap(fn, in_axes=(None, 0)))
    t = time.perf_counter()
    if patch:
        with mjx_solver.patched():
            out = jax.block_until_ready(f(mx, d))
    else:
        out = jax.block_until_ready(f(mx, d))
    first = time.perf_counter() - t
    t = time.perf_counter()
    for _ in range(repeat):
        jax.block_until_ready(f(mx, d))
    return first, (time.perf_counter() - t) / repeat, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--object", default="box")
    ap.add_argument("--size", type=float, default=0.16, help="bounding-box diagonal, m")
    ap.add_argument("--batch", type=int, default=6)
    ap.add_argument("--step-batches", default="", metavar="B1,B2,...",
                    help="also time the block-Hessian mjx.step at these batch sizes")
    ap.add_argument("--no-stages", action="store_true",
                    help="skip the stage prefixes and MJX's own Hessian (GPU scaling runs)")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    cfg = Config()
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    paths = {p.stem: p for p in assets.bundled_paths()}
    obj = load_sized(paths[a.object], a.size, **objects.object_kwargs(cfg.object))
    conf = dataclasses.replace(EvalConfig(), simulator="mjx", mjx_hand_hand=False)
    scene = simulate.build_scene(hand.path, hand.joint_names, obj.collision_parts,
                                 obj.mesh.vertices, obj.mesh.faces, obj.mesh.watertight, conf,
                                 fingertip_bodies=core.fingertip_names(hand))
    m = simulate.cull_hand_pairs(scene, [], 0.0)  # as mjx_hand_hand=False
    mx = mjx.put_model(m)
    d0 = mjx.make_data(mx)
    d = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (a.batch, *x.shape)), d0)
    print(f"{a.object} {a.size:.2f} m, {jax.devices()[0]}: batch {a.batch}, contacts "
          f"{d0._impl.ncon}, constraint rows {d0._impl.nefc}, nv {m.nv}", flush=True)
    print(f"{'stage (cumulative)':<28} {'compile s':>10} {'run ms':>9}")
    for b in [int(x) for x in a.step_batches.split(",") if x]:
        db = jax.tree_util.tree_map(lambda x, b=b: jnp.broadcast_to(x, (b, *x.shape)), d0)
        first, run, _ = timed(mjx.step, mx, db, a.repeat, True)
        print(f"{f'mjx.step, block, batch {b}':<28} {first:>10.1f} {1e3 * run:>9.1f}  "
              f"({b / run:.0f} rollout-steps/s)", flush=True)
    if a.no_stages:
        return
    for stage in STAGES:
        first, run, _ = timed(prefix(stage), mx, d, a.repeat, False)
        print(f"{'... ' + stage:<28} {first:>10.1f} {1e3 * run:>9.1f}", flush=True)
    outs = {}
    for name, fn, patch in (("solve, block Hessian", prefix("solve"), True),
                            ("mjx.step, MJX Hessian", mjx.step, False),
                            ("mjx.step, block Hessian", mjx.step, True)):
        first, run, outs[name] = timed(fn, mx, d, a.repeat, patch)
        print(f"{name:<28} {first:>10.1f} {1e3 * run:>9.1f}", flush=True)
    q0, q1 = (np.asarray(outs[k].qacc) for k in ("mjx.step, MJX Hessian",
                                                 "mjx.step, block Hessian"))
    print(f"qacc: max |block - MJX| {np.abs(q1 - q0).max():.3g} (max |qacc| "
          f"{np.abs(q0).max():.3g})")


if __name__ == "__main__":
    main()
