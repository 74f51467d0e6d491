"""Self-penetration at the grasp pose, MuJoCo C against our self-collision model, and what a
setting does to it, without the rollouts (fast enough for 64 grasps on a 2-core CPU).

    python benchmarks/self_at_grasp.py --object bowl --size 0.16 --grasps 64 --steps 600 \
        [--set '{"hand": {"self_collision_margin": 0.0003}}']

Optimises the grasps (seed 0, no screen), places each at its grasp pose in the simulated scene
(Menagerie hand, hand–hand contacts on) and prints: MuJoCo's deepest hand–hand contact
(p50/p95/max, how many over 0.3 and 0.5 mm), our model's (the ``self_penetration_mm``
feature), MuJoCo's hand–object depth p95, our max penetration p95, and the closing screen's
factor (mean, how many pass), a cheap stand-in for whether the setting costs holding.
"""

from __future__ import annotations

import argparse
import json

import mujoco
import numpy as np
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, core, screening, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="bowl", help="a bundled object's name")
    ap.add_argument("--size", type=float, default=0.16, help="bounding-box diagonal, m")
    ap.add_argument("--grasps", type=int, default=64)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--preset", default="graspd")
    ap.add_argument("--set", default="{}", help="settings over the preset, JSON of Config")
    a = ap.parse_args()
    cfg = Config.preset_named(a.preset).replace(optim={"steps": a.steps}, **json.loads(a.set))
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    path = next(p for p in assets.bundled_paths() if p.stem == a.object)
    obj = load_sized(path, a.size, **objects.object_kwargs(cfg.object))
    g = gj.optimize(hand, obj, key=0, num_grasps=a.grasps, config=cfg)

    ev = EvalConfig()
    _, pos, quat, _, _, (_, grasp, _) = core.internal_poses(g, hand, obj.mesh.offset)
    scene = core.sim_scene(hand, obj, ev)
    data = mujoco.MjData(scene.model)
    depth = np.zeros((len(g), 2))  # (hand-object, hand-hand) m
    for i in range(len(g)):
        simulate.place(scene, data, pos[i], quat[i], grasp[i])
        depth[i] = simulate.contact_depths(scene, data)[:2]
    mj_self, mj_obj = depth[:, 1] * 1e3, depth[:, 0] * 1e3
    ours = np.asarray(g.features["self_penetration_mm"])
    pen = np.asarray(g.features["max_penetration_mm"])
    f = screening.closing_factor(screening.closing_of(hand, obj, g, ev))
    p = np.percentile
    print(f"{a.object} {a.size} x {len(g)}, {a.steps} steps, set {a.set}")
    print(f"  MuJoCo self mm p50 {p(mj_self, 50):.2f} p95 {p(mj_self, 95):.2f} max "
          f"{mj_self.max():.2f}, over 0.3 {(mj_self > 0.3).sum()}, "
          f"over 0.5 {(mj_self > 0.5).sum()}")
    print(f"  ours p95 {p(ours, 95):.2f}, over 0.3 {(ours > 0.3).sum()}")
    print(f"  MuJoCo hand-object depth p95 {p(mj_obj, 95):.2f} mm; our max penetration p95 "
          f"{p(pen, 95):.2f} mm")
    print(f"  closing factor mean {f.mean():.3f}, passing {(f >= screening.PASS_FACTOR).sum()}"
          f"/{len(f)}")


if __name__ == "__main__":
    main()
