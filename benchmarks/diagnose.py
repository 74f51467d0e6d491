"""Per-grasp diagnosis of one bundled object: what the optimiser sees next to what MuJoCo does.

    python benchmarks/diagnose.py --object sphere --grasps 8 --steps 300
    python benchmarks/diagnose.py --object mug --set '{"final": {"clearance": 0.0005}}'

For every grasp: the gap (mm) of each fingertip's closest probe (`hand.tip_probes`, its
pad's hull vertices) in the optimiser's SDF, its deepest sample, the links within 3 mm; then
the rollout protocol's verdict (MuJoCo C): success, directions held, fingertips touching after
the squeeze, MuJoCo's hand-object and hand-hand contact depth at the grasp pose, the largest
object displacement.
"""

from __future__ import annotations

import argparse
import functools
import json
import pickle
import time

import jax
import jax.numpy as jnp
import numpy as np
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, execution, objects
from graspd_jax import hand as hand_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig
from graspd_jax.optim import optimizer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--object", default="sphere")
    ap.add_argument("--size", type=float, default=0.16, help="bounding-box diagonal, m")
    ap.add_argument("--grasps", type=int, default=8)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--points", type=int, default=384, help="hand samples")
    ap.add_argument("--set", default="{}", help="Config sections as JSON, over the defaults")
    ap.add_argument("--save", default=None, help="write the grasps here (a pickled Grasps)")
    ap.add_argument("--variants", default="[]",
                    help="JSON list of Config sections: the same optimised grasps finalised "
                         "(pregrasp, squeeze) with each and evaluated again")
    a = ap.parse_args()
    cfg = Config().replace(optim={"steps": a.steps}, hand={"num_points": a.points})
    cfg = cfg.replace(**json.loads(a.set))
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    path = next(p for p in assets.bundled_paths() if p.stem == a.object)
    obj = load_sized(path, a.size, **objects.object_kwargs(cfg.object))
    t0 = time.perf_counter()
    last = {}
    g = gj.optimize(hand, obj, key=0, num_grasps=a.grasps, config=cfg,
                    on_chunk=lambda done, p, loss: last.update(params=p))
    t1 = time.perf_counter()
    if a.save:
        with open(a.save, "wb") as f:
            pickle.dump(g, f)
    m = gj.evaluate(hand, obj, g, config=EvalConfig())
    t2 = time.perf_counter()
    q = np.concatenate([g.wrist_pos - obj.mesh.offset, g.wrist_quat, g.joints], 1)
    pts = jax.vmap(lambda x: hand_lib.surface_points(hand, x)[0])(jnp.asarray(q, jnp.float32))
    d = np.asarray(jax.vmap(jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x)))(pts))

    def tip_gaps(x):  # each fingertip's closest probe (its pad's hull vertices): exact gaps
        probes = hand_lib.tip_probes(hand, *hand_lib.geom_poses(hand, x))
        d = jax.vmap(lambda p: sdf_lib.sdf_value(obj.sdf, p))(probes)
        s = hand.probe_tip_start
        return jnp.stack([jnp.min(d[a:b]) for a, b in zip(s[:-1], s[1:])])

    tips = np.asarray(jax.vmap(tip_gaps)(jnp.asarray(q, jnp.float32)))
    link = np.asarray(hand.point_link)
    print(f"{a.object} {a.size:.2f} m, {a.grasps} grasps x {a.steps} steps, {a.points} samples; "
          f"optimise {t1 - t0:.1f} s, evaluate {t2 - t1:.1f} s; settings {a.set}")
    print("fingertip gaps (mm) in the order", [hand.link_names[t] for t in
                                               execution.fingertip_links(hand)[0]])
    for i in range(len(g)):
        near = sorted({hand.link_names[k].removeprefix("rh_") for k in link[d[i] < 3e-3]})
        print(f"g{i} tips {np.round(tips[i] * 1e3, 1)} deepest {max(0.0, -d[i].min()) * 1e3:.2f}"
              f" mm, {len(near)} links near {near} | success {bool(m.sim_success[i])} held "
              f"{m.sim_directions_held[i]:.0f}/6 tips-touching {m.fingertips_in_contact[i]:.0f}"
              f" mujoco depth {m.sim_penetration_mm[i]:.2f} self {m.self_penetration_mm[i]:.2f}"
              f" mm, displacement {m.sim_displacement_cm_max[i]:.1f} cm")
    print(f"overall: success {np.mean(m.sim_success):.3f}, pregrasp touching in MuJoCo "
          f"{int(np.sum(m.pregrasp_penetration_mm > 0))}/{len(g)}, >= 3 fingertips touching "
          f"{np.mean(m.fingertips_in_contact >= 3):.3f}, directions held "
          f"{np.mean(m.sim_directions_held):.2f}/6, mujoco depth p50/p95 "
          f"{np.percentile(m.sim_penetration_mm, 50):.2f}/"
          f"{np.percentile(m.sim_penetration_mm, 95):.2f} mm, self p50/p95 "
          f"{np.percentile(m.self_penetration_mm, 50):.2f}/"
          f"{np.percentile(m.self_penetration_mm, 95):.2f} mm")
    # where the relaxation puts its desired forces: share of the desired normal force (mean
    # over the task wrenches) carried by samples within 5 mm of the surface, and how many
    # samples carry 90 % of it
    fn = np.asarray(jax.nn.softplus(last["params"].force_normal)).mean(axis=1)  # (n, P)
    for i in range(len(g)):
        share = fn[i][d[i] < 5e-3].sum() / max(fn[i].sum(), 1e-12)
        top = np.sort(fn[i])[::-1]
        k90 = int(np.searchsorted(np.cumsum(top), 0.9 * top.sum()) + 1)
        far = np.round(np.percentile(d[i][np.argsort(fn[i])[::-1][:k90]], [50, 90]) * 1e3, 1)
        print(f"g{i} desired force {fn[i].sum():.2f} N, {share:.0%} within 5 mm; 90 % on "
              f"{k90} samples, their distance p50/p90 {far.tolist()} mm; task "
              f"{g.terms['task'][i]:.3f}")
    # is the squeeze's plan balanced? net force and net torque of the planned forces (on the
    # object, about its centre) over their total normal force; 0 is an internal grip, 1 a push
    def balance(p, c):
        pose = execution.grasp_pose(hand, obj.sdf, p)
        f = execution.planned_forces(p, c, pose)
        total = jnp.maximum(jnp.sum(jnp.linalg.norm(f, axis=-1)), 1e-9)
        torque = jnp.sum(jnp.cross(pose.points, f), axis=0)
        return (jnp.linalg.norm(jnp.sum(f, axis=0)) / total,
                jnp.linalg.norm(torque) / total / 0.05)

    for plan in ("relaxation", "balanced"):
        c = cfg.replace(execution={"squeeze_plan": plan})
        net_f, net_t = (np.asarray(x) for x in jax.vmap(functools.partial(balance, c=c))(
            last["params"]))
        print(f"{plan} squeeze plan: net force / total", np.round(net_f, 2).tolist())
        print(f"{plan} squeeze plan: net torque / (total x 5 cm)", np.round(net_t, 2).tolist())
    for v in json.loads(a.variants):
        gv = optimizer.grasps_from_params(hand, obj, last["params"], config=cfg.replace(**v))
        mv = gj.evaluate(hand, obj, gv, config=EvalConfig())
        print(f"variant {json.dumps(v)}: success {np.mean(mv.sim_success):.3f} "
              f"({int(np.sum(mv.sim_success))}/{len(gv)}), pregrasp touching in MuJoCo "
              f"{int(np.sum(mv.pregrasp_penetration_mm > 0))}/{len(gv)}, held "
              f"{np.asarray(mv.sim_directions_held, int).tolist()}, tips-touching "
              f"{np.asarray(mv.fingertips_in_contact, int).tolist()}")


if __name__ == "__main__":
    main()
