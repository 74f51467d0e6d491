"""Self-collision models: cost and agreement with MuJoCo C's hand-hand contact depth.

    python benchmarks/self_collision.py [--batch 64] [--configs 48]
    python benchmarks/self_collision.py --per-pair 3000     # where the spheres miss, per pair

Prints, for the spheres inscribed in the geoms (`graspd_jax.self_collision`, the default) and
for surface samples (every 4th, every one): compile time and run time of value + gradient
of the summed depth over a batch of hand poses, and on random joint vectors (within limits)
the deepest overlap each model reports beside MuJoCo's deepest hand-hand contact.

With ``--per-pair N``: on N random joint vectors, every MuJoCo hand-hand contact 0-3 mm deep
beside the spheres' deepest overlap of the same two geoms, and per geom pair the p95 and the
largest of (MuJoCo - spheres): which pairs the inscribed spheres under-read.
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
    ap.add_argument("--per-pair", type=int, default=0, metavar="N")
    a = ap.parse_args()
    hand = gj.load_hand(num_points=a.num_points)
    if a.per_pair:
        return per_pair(hand, a.per_pair)
    print(f"jax {jax.__version__} {jax.devices()[0].device_kind}; {hand.sphere_geom.size} "
          f"spheres, {hand.self_pair_sphere.size} sphere-geom pairs; {a.num_points} samples x "
          f"{len(hand.geom_ids)} geoms")
    rng = np.random.default_rng(0)

    def poses(n):
        return random_poses(hand, n, rng)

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


def random_poses(hand, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 7 + J) qpos: the wrist at the origin, joints uniform within their limits."""
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)
    wrist = np.tile([0, 0, 0, 1, 0, 0, 0], (n, 1))
    return np.concatenate([wrist, rng.uniform(lo, hi, (n, lo.size))], 1)


def per_pair(hand, n: int, max_depth: float = 3e-3) -> None:
    """MuJoCo C's hand-hand contact depth against the spheres' (`pair_depths`, exact: no
    ``mesh_nearest``) per geom pair, on n random joint vectors within the limits."""
    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    gid = np.asarray(hand.geom_ids)
    ours_of = {int(g): k for k, g in enumerate(gid)}
    name = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in gid]
    ps, pg = np.asarray(hand.self_pair_sphere), np.asarray(hand.self_pair_geom)
    sg = np.asarray(hand.sphere_geom)[ps]
    q = random_poses(hand, n, np.random.default_rng(0))
    depth = np.asarray(jax.jit(jax.vmap(lambda x: sc.pair_depths(hand, *hl.geom_poses(hand, x))))(
        jnp.asarray(q, jnp.float32)))
    miss: dict[tuple[str, str], list[float]] = {}
    for i in range(n):
        d.qpos[:] = q[i]
        mujoco.mj_forward(m, d)
        for c in d.contact[: d.ncon]:
            a, b = ours_of[int(c.geom[0])], ours_of[int(c.geom[1])]
            if not 0.0 < -c.dist <= max_depth:
                continue
            pair = ((sg == a) & (pg == b)) | ((sg == b) & (pg == a))
            key = tuple(sorted((name[a], name[b])))
            miss.setdefault(key, []).append(-c.dist - depth[i][pair].max(initial=0.0))
    rows = sorted(((np.percentile(v, 95), np.max(v), len(v), k) for k, v in miss.items()),
                  reverse=True)
    print(f"{n} random poses, MuJoCo hand-hand contacts 0-{max_depth * 1e3:g} mm deep; "
          "MuJoCo - spheres per geom pair, mm:")
    for p95, top, count, (ga, gb) in rows[:25]:
        print(f"  {ga:>18} {gb:>18}  contacts {count:5d}  p95 {p95 * 1e3:5.2f}  "
              f"max {top * 1e3:5.2f}")
    every = np.concatenate([np.asarray(v) for v in miss.values()]) * 1e3
    print(f"all {every.size} contacts: p95 {np.percentile(every, 95):.2f} mm, max {every.max():.2f}"
          f" mm, {np.sum(every > 0.3)} over 0.3 mm")


if __name__ == "__main__":
    main()
