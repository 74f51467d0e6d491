"""Self-collision models: cost and agreement with MuJoCo C's hand-hand contact depth.

    python benchmarks/self_collision.py [--batch 64] [--configs 48]

Prints, for the spheres inscribed in the geoms (`graspd_jax.self_collision`, the default) and
for surface samples (every 4th, every one): compile time and run time of value + gradient
of the summed depth over a batch of hand poses, and on random joint vectors (within limits)
the deepest overlap each model reports beside MuJoCo's deepest hand-hand contact.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import graspd_jax as gj
from graspd_jax import hand as hl
from graspd_jax import self_collision as sc
from graspd_jax.objectives import liu2020


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--configs", type=int, default=48)
    ap.add_argument("--num-points", type=int, default=768)
    a = ap.parse_args()
    hand = gj.load_hand(num_points=a.num_points)
    print(f"jax {jax.__version__} {jax.devices()[0].device_kind}; {hand.sphere_geom.size} "
          f"spheres, {hand.self_pair_sphere.size} sphere-geom pairs; {a.num_points} samples x "
          f"{len(hand.geom_ids)} geoms")
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)

    def poses(n):
        wrist = np.tile([0, 0, 0, 1, 0, 0, 0], (n, 1))
        return np.concatenate([wrist, rng.uniform(lo, hi, (n, lo.size))], 1)

    def spheres(q):
        xp, xm = hl.geom_poses(hand, q)
        return sc.pair_depths(hand, xp, xm)

    def points(k):
        def f(q):
            xp, xm = hl.geom_poses(hand, q)
            p, _ = hl.surface_points_from_poses(hand, xp, xm)
            d = hl.link_sdf(hand, xp, xm, p[::k])
            excluded = jnp.asarray(liu2020.link_exclusion_mask(hand))[hand.point_link[::k]]
            return jnp.where(excluded, 0.0, jnp.maximum(0.0, -d)).ravel()
        return f

    models = {"spheres": spheres, "points/4": points(4), "points/1": points(1)}
    q = jnp.asarray(poses(a.batch), jnp.float32)
    for name, f in models.items():
        g = jax.jit(jax.vmap(jax.value_and_grad(lambda x, f=f: jnp.sum(f(x)))))
        t = time.perf_counter()
        jax.block_until_ready(g(q))
        c = time.perf_counter() - t
        t = time.perf_counter()
        for _ in range(10):
            jax.block_until_ready(g(q))
        r = (time.perf_counter() - t) / 10
        print(f"{name:9s} compile {c:6.1f} s   value+grad {r * 1e3:8.1f} ms per batch of "
              f"{a.batch} ({r / a.batch * 1e6:.0f} us a pose)")

    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    jitted = {k: jax.jit(f) for k, f in models.items()}
    rows = []
    for qq in poses(a.configs):
        d.qpos[:] = qq
        mujoco.mj_forward(m, d)
        mj = max([-c.dist for c in d.contact[: d.ncon]] + [0.0])
        x = jnp.asarray(qq, jnp.float32)
        rows.append([mj] + [float(jnp.max(f(x), initial=0.0)) for f in jitted.values()])
    rows = np.asarray(rows) * 1e3
    err = np.abs(rows[:, 1:] - rows[:, :1])
    print(f"\n{a.configs} random poses: deepest hand-hand overlap, mm (MuJoCo C: mean "
          f"{rows[:, 0].mean():.2f}, max {rows[:, 0].max():.2f}; {np.sum(rows[:, 0] > 1)} "
          "poses over 1 mm)")
    for j, name in enumerate(models):
        missed = np.sum((rows[:, 0] > 1.0) & (rows[:, j + 1] < 0.5 * rows[:, 0]))
        print(f"{name:9s} |ours - MuJoCo| mean {err[:, j].mean():.2f} p95 "
              f"{np.percentile(err[:, j], 95):.2f} max {err[:, j].max():.2f};  poses over 1 mm "
              f"read under half: {missed}")


if __name__ == "__main__":
    main()
