"""MJX rollouts against MuJoCo C (the reference) on the same optimised grasps.

    python benchmarks/mjx_agreement.py --objects sphere,box,mug --sizes 0.16 --grasps 4 \\
        --steps 100 --out mjx_cpu.json                                     # CPU, small
    python benchmarks/mjx_agreement.py --objects all --sizes 0.12,0.16,0.2,0.24 --grasps 32 \\
        --out mjx_gpu.json                                                 # GPU, >= 1000

For every (object, size) — the bundled object rescaled so its bounding-box diagonal is the
size — grasps are optimised (seed 0, default settings, ``--steps`` optimiser steps, best of
``--candidates``) and the protocol's rollouts run twice on the same start states and targets:
MuJoCo C (``EvalConfig(simulator="mujoco")``, all cores) and MJX (``simulator="mjx"``, JAX's
default device, all (grasp, direction) rollouts of the object in one compiled call, or
``--mjx-batch`` grasps per call). Printed: the confusion table of the success flags (C rows,
MJX columns), the agreement, the grasps where they disagree, the per-direction agreement of the
held flags and |displacement difference| per direction (mean / p95 / max over grasps), and
rollouts/s of each simulator (MJX with and without its first call's compilation: with
``--warm`` every object's MJX rollouts run twice and the second is timed). ``--quick`` uses
a short schedule (phases of 0.08 / 0.2 s, 0.4 s of pull) for a smoke test. The JSON (``--out``)
has every grasp's flags and displacements and the totals.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import numpy as np
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, core, simulate

DIRS = ("+x", "-x", "+y", "-y", "+z", "-z")


def _grasps(hand, obj, n, steps, candidates, seed):
    cfg = Config().replace(optim={"steps": steps})
    return gj.optimize(hand, obj, key=jax.random.key(seed), num_grasps=n, config=cfg,
                       candidates=candidates)


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="sphere,box,mug",
                    help="comma-separated bundled object names, or 'all'")
    ap.add_argument("--sizes", default="0.16", help="comma-separated bounding-box diagonals, m")
    ap.add_argument("--grasps", type=int, default=4, help="grasps per (object, size)")
    ap.add_argument("--candidates", type=int, default=1, help="optimise K x grasps, keep best")
    ap.add_argument("--steps", type=int, default=400, help="optimiser steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mjx-batch", type=int, default=None, help="grasps per MJX call")
    ap.add_argument("--float64", action="store_true", help="MJX in float64")
    ap.add_argument("--hull-vertices", type=int, default=None,
                    help="EvalConfig.mjx_hull_vertices (default: its default)")
    ap.add_argument("--quick", action="store_true", help="short protocol (smoke test)")
    ap.add_argument("--warm", action="store_true",
                    help="run MJX twice per object and time the second (no compilation)")
    ap.add_argument("--out", default="mjx_agreement.json", help="JSON output")
    a = ap.parse_args()

    paths = {p.stem: p for p in assets.bundled_paths()}
    names = sorted(paths) if a.objects == "all" else a.objects.split(",")
    sizes = [float(s) for s in a.sizes.split(",")]
    base = EvalConfig()
    if a.quick:
        base = dataclasses.replace(base, grasp_time_s=0.08, squeeze_time_s=0.2,
                                   force_time_s=0.4)
    extra = {} if a.hull_vertices is None else {"mjx_hull_vertices": a.hull_vertices}
    c_cfg = base
    x_cfg = dataclasses.replace(base, simulator="mjx", mjx_batch=a.mjx_batch,
                                mjx_float64=a.float64, **extra)
    cfg = Config()
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    print(f"devices: {jax.devices()}  protocol: {'quick' if a.quick else 'full'}")
    rows, per_object = [], []
    tot = dict(c_s=0.0, x_s=0.0, x_warm_s=0.0, x_compile_s=0.0, rollouts=0, warm_rollouts=0)
    for name in names:
        for size in sizes:
            obj = load_sized(paths[name], size, **objects.object_kwargs(cfg.object))
            t0 = time.perf_counter()
            g = _grasps(hand, obj, a.grasps, a.steps, a.candidates, a.seed)
            opt_s = time.perf_counter() - t0
            _, pos, quat, pre_pos, pre_quat, (pre, gra, squ) = core.internal_poses(
                g, hand, obj.mesh.offset)
            scene = simulate.build_scene(hand.path, hand.joint_names, obj.collision_parts,
                                         obj.mesh.vertices, obj.mesh.faces,
                                         obj.mesh.watertight, x_cfg,
                                         fingertip_bodies=core.fingertip_names(hand))

            def run(config, scene=scene, pos=pos, quat=quat, pre=pre, gra=gra, squ=squ,
                    pre_pos=pre_pos, pre_quat=pre_quat):
                return simulate.simulate(scene, pos, quat, pre, gra, squ, config=config,
                                         pregrasp_wrist_pos=pre_pos,
                                         pregrasp_wrist_quat=pre_quat)

            print(f"{name} {size:.2f}: optimised {len(pos)} grasps in {opt_s:.1f} s; "
                  f"{len(obj.collision_parts)} collision parts", flush=True)
            c, c_s = _timed(lambda: run(c_cfg))
            print(f"  MuJoCo C: {c_s:.1f} s", flush=True)
            x, x_s = _timed(lambda: run(x_cfg))
            print(f"  MJX: {x_s:.1f} s", flush=True)
            warm_s = None
            if a.warm:
                x2, warm_s = _timed(lambda: run(x_cfg))
                assert np.array_equal(x2.success, x.success)
            n = len(pos)
            ag = simulate.agreement(x, c)
            tot["c_s"] += c_s
            tot["x_s"] += x_s
            tot["rollouts"] += 6 * n
            if warm_s is not None:
                tot["x_warm_s"] += warm_s
                tot["warm_rollouts"] += 6 * n
                tot["x_compile_s"] += max(0.0, x_s - warm_s)
            per_object.append(dict(object=name, size=size, grasps=n, optimize_s=opt_s,
                                   mujoco_s=c_s, mjx_s=x_s, mjx_warm_s=warm_s,
                                   collision_parts=len(obj.collision_parts), **ag))
            print(f"{name} {size:.2f}: {n} grasps, C {int(c.success.sum())} held, MJX "
                  f"{int(x.success.sum())} held, agree {ag['success_agree']}/{n}; "
                  f"C {c_s:.1f} s, MJX {x_s:.1f} s"
                  + (f" ({warm_s:.1f} s warm)" if warm_s is not None else ""), flush=True)
            for i in range(n):
                rows.append(dict(
                    object=name, size=size, grasp=i, mujoco_success=bool(c.success[i]),
                    mjx_success=bool(x.success[i]), start_fail=bool(c.start_fail[i]),
                    mujoco_held=c.held[i].tolist(), mjx_held=x.held[i].tolist(),
                    mujoco_displacement_cm=np.round(c.displacement_cm[i], 4).tolist(),
                    mjx_displacement_cm=np.round(x.displacement_cm[i], 4).tolist(),
                    mujoco_rotation_deg=np.round(c.rotation_deg[i], 3).tolist(),
                    mjx_rotation_deg=np.round(x.rotation_deg[i], 3).tolist()))

    cs = np.array([r["mujoco_success"] for r in rows], bool)
    xs = np.array([r["mjx_success"] for r in rows], bool)
    ch = np.array([r["mujoco_held"] for r in rows], bool).reshape(-1, 6)
    xh = np.array([r["mjx_held"] for r in rows], bool).reshape(-1, 6)
    cd = np.array([r["mujoco_displacement_cm"] for r in rows]).reshape(-1, 6)
    xd = np.array([r["mjx_displacement_cm"] for r in rows]).reshape(-1, 6)
    n = len(rows)
    confusion = {"C held, MJX held": int(np.sum(cs & xs)), "C held, MJX failed":
                 int(np.sum(cs & ~xs)), "C failed, MJX held": int(np.sum(~cs & xs)),
                 "C failed, MJX failed": int(np.sum(~cs & ~xs))}
    diff = np.abs(xd - cd)
    # failed directions record where the object was at the failing check: compare the
    # displacement where both held (the quantity that decides the verdict near threshold)
    both = ch & xh
    per_dir = []
    for k, d in enumerate(DIRS):
        v, w = diff[:, k], diff[both[:, k], k]
        per_dir.append(dict(direction=d, held_agreement=float(np.mean(ch[:, k] == xh[:, k]))
                            if n else None,
                            diff_cm_mean=float(v.mean()) if n else None,
                            diff_cm_p95=float(np.percentile(v, 95)) if n else None,
                            diff_cm_max=float(v.max()) if n else None,
                            both_held=int(both[:, k].sum()),
                            diff_cm_mean_both_held=float(w.mean()) if len(w) else None,
                            diff_cm_max_both_held=float(w.max()) if len(w) else None))
    summary = dict(
        grasps=n, objects=len(per_object), agreement=float(np.mean(cs == xs)) if n else None,
        confusion=confusion, mujoco_success=int(cs.sum()), mjx_success=int(xs.sum()),
        disagree=[{k: r[k] for k in ("object", "size", "grasp", "mujoco_success",
                                     "mjx_success", "mujoco_held", "mjx_held")}
                  for r in rows if r["mujoco_success"] != r["mjx_success"]],
        per_direction=per_dir,
        mujoco_rollouts_per_s=tot["rollouts"] / tot["c_s"] if tot["c_s"] else None,
        mjx_rollouts_per_s_incl_compile=tot["rollouts"] / tot["x_s"] if tot["x_s"] else None,
        mjx_rollouts_per_s_warm=(tot["warm_rollouts"] / tot["x_warm_s"]
                                 if tot["x_warm_s"] else None),
        mjx_compile_s_total=tot["x_compile_s"] if a.warm else None,
        mujoco_s=tot["c_s"], mjx_s=tot["x_s"], devices=[str(d) for d in jax.devices()],
        protocol="quick" if a.quick else "full", mjx_config={
            k: getattr(x_cfg, k) for k in ("mjx_hull_vertices", "mjx_cylinder_sides",
                                           "mjx_batch", "mjx_float64")},
        command=vars(a))
    print(f"\nsuccess flags, {n} grasps on {len(per_object)} (object, size):")
    print(f"{'':>12} {'MJX held':>9} {'MJX failed':>11}")
    print(f"{'C held':>12} {confusion['C held, MJX held']:>9} "
          f"{confusion['C held, MJX failed']:>11}")
    print(f"{'C failed':>12} {confusion['C failed, MJX held']:>9} "
          f"{confusion['C failed, MJX failed']:>11}")
    if n:
        print(f"agreement {100 * summary['agreement']:.1f} % (C held {int(cs.sum())}, MJX held "
              f"{int(xs.sum())})")
    for r in summary["disagree"]:
        print(f"  disagree: {r['object']} {r['size']:.2f} grasp {r['grasp']}: C held "
              f"{''.join('1' if h else '0' for h in r['mujoco_held'])}, MJX held "
              f"{''.join('1' if h else '0' for h in r['mjx_held'])} (+x -x +y -y +z -z)")
    print("direction  held-agree  |dd| mean / p95 / max cm   (both held: n, mean / max)")
    for p in per_dir:
        if n:
            both_s = (f"{p['both_held']}, {p['diff_cm_mean_both_held']:.3f} / "
                      f"{p['diff_cm_max_both_held']:.3f}" if p["both_held"] else "0")
            print(f"{p['direction']:>9}  {100 * p['held_agreement']:9.1f} %  "
                  f"{p['diff_cm_mean']:.3f} / {p['diff_cm_p95']:.3f} / {p['diff_cm_max']:.3f}"
                  f"   ({both_s})")
    def fmt(v):
        return "-" if v is None else f"{v:.2f}"

    print(f"rollouts/s: MuJoCo C {fmt(summary['mujoco_rollouts_per_s'])}, MJX "
          f"{fmt(summary['mjx_rollouts_per_s_incl_compile'])} incl. compilation, "
          f"{fmt(summary['mjx_rollouts_per_s_warm'])} warm")
    with open(a.out, "w") as f:
        json.dump(dict(summary=summary, objects=per_object, grasps=rows), f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
