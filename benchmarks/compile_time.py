"""Tracing (lowering) and XLA compile time of each compiled program of `gj.optimize`.

    python benchmarks/compile_time.py                          # CPU, batch 8
    python benchmarks/compile_time.py --batch 256 --parts      # + _finalize's pieces

A sweep pays these once per process (the steps are shared by every object of a sweep), the
test suite once per module, and `make run` once from a fresh clone; on the GPU a slow one
held a 64-grasp pipeline run for 504 s (`benchmarks/results/pipeline34_gpu.log`). Printed for
each program: the time to trace and lower it to StableHLO, the time XLA takes to compile it,
and the StableHLO size (lines). Programs: ``init_state``, the main stage's ``run_chunk``, the
final stage's, ``_finalize``; with ``--parts`` the pieces of ``_finalize`` (loss terms, grasp
pose, pregrasp, squeeze, score features, and each reduction of the score features with the
grasp pose it reads: ``feature_self`` etc.) jitted alone. Nothing is cached (no persistent
compilation cache is read). With ``--concurrent N`` the four programs are then lowered again
and compiled N at a time in threads (XLA compiles without the GIL), and the wall time of
that is printed beside the sequential sum: what compiling them ahead, together, would save.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import platform
import time

import jax
import jax.numpy as jnp

import graspd_jax as gj
from graspd_jax import assets, execution, numerics, self_collision
from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax import params as params_lib
from graspd_jax.config import Config
from graspd_jax.optim import optimizer as opt


def measure(name: str, lower) -> dict:
    """lower: () -> jax.stages.Lowered. Times lowering and compiling it."""
    t = time.perf_counter()
    lowered = lower()
    t1 = time.perf_counter()
    lowered.compile()
    t2 = time.perf_counter()
    row = {"program": name, "lower_s": t1 - t, "compile_s": t2 - t1,
           "hlo_lines": lowered.as_text().count("\n")}
    print(f"{name:22s} lower {row['lower_s']:7.1f} s  compile {row['compile_s']:7.1f} s  "
          f"StableHLO {row['hlo_lines']:7d} lines", flush=True)
    return row


def concurrent_compile(programs: dict, workers: int) -> dict:
    """Lowers every program (one after the other: tracing holds the GIL), then compiles them
    ``workers`` at a time in threads. Returns the wall times of the two phases."""
    t = time.perf_counter()
    lowered = {k: f() for k, f in programs.items()}
    t1 = time.perf_counter()
    with cf.ThreadPoolExecutor(workers) as pool:
        list(pool.map(lambda lo: lo.compile(), lowered.values()))
    t2 = time.perf_counter()
    row = {"workers": workers, "lower_s": t1 - t, "compile_wall_s": t2 - t1}
    print(f"concurrent ({workers} threads): lower {row['lower_s']:.1f} s, compile wall "
          f"{row['compile_wall_s']:.1f} s", flush=True)
    return row


def part_programs(hand, sdf, params, config: Config) -> dict:
    """_finalize's pieces, each a function of the batched params."""
    sched = losses_lib.schedule(jnp.asarray(config.optim.steps - 1), config)
    open_q = execution.open_joints(hand)

    def terms(p):
        return losses_lib.total_loss(losses_lib.grasp_terms(p, hand, sdf, sched, config), config)

    def pose(p):
        return execution.grasp_pose(hand, sdf, p).dist

    def pregrasp(p):
        return execution.pregrasp(hand, sdf, p, config, open_q,
                                  execution.grasp_pose(hand, sdf, p)).joints

    def squeeze(p):
        return execution.squeeze(hand, sdf, p, config, execution.grasp_pose(hand, sdf, p))

    def features(p):
        pose_ = execution.grasp_pose(hand, sdf, p)
        pre = execution.pregrasp(hand, sdf, p, config, open_q, pose_)
        t = losses_lib.grasp_terms(p, hand, sdf, sched, config)
        return opt.grasp_features(hand, sdf, p, pose_, pre, t, config.contact.friction)

    def feature(name):  # one of grasp_features' reductions, with the grasp pose it reads
        def f(p):
            pose_ = execution.grasp_pose(hand, sdf, p)
            xpos, xmat = hand_lib.geom_poses(hand, params_lib.qpos(hand, p))
            normals = numerics.safe_normalize(pose_.grad)
            if name == "self":
                return jnp.max(hand_lib.other_link_depth(hand, xpos, xmat, pose_.points,
                                                         hand.point_link, hand.link_exclusion))
            if name == "edges":
                return jnp.min(hand_lib.hand_sdf(hand, xpos, xmat, sdf.edges))
            if name == "pairs":
                return jnp.max(self_collision.pair_depths(hand, xpos, xmat))
            if name == "spheres":
                return jnp.max(self_collision.object_depths(hand, sdf, xpos, xmat))
            if name == "escape":
                return execution.escape_margin(normals, pose_.dist < execution.ENCLOSURE_BAND_M)
            return execution.balanced_forces(pose_.points, normals,
                                             pose_.dist < execution.CLOSING_BAND_M, 0.6, 1.0)[1]
        return f

    fns = dict(terms=terms, pose=pose, pregrasp=pregrasp, squeeze=squeeze, features=features)
    fns.update({f"feature_{k}": feature(k)
                for k in ("self", "edges", "pairs", "spheres", "escape", "balance")})
    return {k: (lambda f=f: jax.jit(jax.vmap(f)).lower(params)) for k, f in fns.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--object", default="banana")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--length", type=int, default=2, help="steps of each run_chunk (a scan)")
    ap.add_argument("--parts", action="store_true", help="also _finalize's pieces alone")
    ap.add_argument("--only", default="", help="comma-separated program names")
    ap.add_argument("--concurrent", type=int, default=0,
                    help="then compile the four programs again, this many at a time in threads")
    ap.add_argument("--set", default="{}", metavar="JSON",
                    help='Config overrides, e.g. \'{"optim": {"collision_every": 4}}\'')
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    dev = jax.devices()[0]
    print(f"device: {dev.platform} {getattr(dev, 'device_kind', '')}; jax {jax.__version__}; "
          f"{platform.node()}", flush=True)
    config = Config().replace(**json.loads(a.set))
    hand = gj.load_hand()
    path = next(p for p in assets.bundled_paths() if p.stem == a.object)
    sdf = gj.load_object(path).sdf
    n = a.batch
    keys = jax.random.split(jax.random.key(0), n)
    open_j = jnp.asarray(hand_lib.default_open_joints(hand))
    only = [s for s in a.only.split(",") if s]
    rows = [measure("init_state", lambda: opt.init_state.lower(keys, hand, sdf, open_j,
                                                              config=config))]
    params, state = opt.init_state(keys, hand, sdf, open_j, config=config)
    valid, start = jnp.ones((n,), bool), jnp.asarray(0)
    programs = {
        "main_chunk": lambda: opt.run_chunk.lower(params, state, valid, start, hand, sdf,
                                                  config=config, length=a.length),
        "final_chunk": lambda: opt.run_chunk.lower(params, state, valid, start, hand, sdf,
                                                   config=config.final_stage(),
                                                   length=a.length),
        "finalize": lambda: opt._finalize.lower(params, hand, sdf, execution.open_joints(hand),
                                                config=config),
    }
    if a.parts:
        programs.update(part_programs(hand, sdf, params, config))
    rows += [measure(k, f) for k, f in programs.items() if not only or k in only]
    total = sum(r["lower_s"] + r["compile_s"] for r in rows
                if r["program"] in ("init_state", "main_chunk", "final_chunk", "finalize"))
    print(f"optimize's programs together: {total:.1f} s (batch {n})", flush=True)
    out = {"device": dev.platform, "batch": n, "rows": rows, "sequential_s": total}
    if a.concurrent:
        jax.clear_caches()
        four = {"init_state": lambda: opt.init_state.lower(keys, hand, sdf, open_j,
                                                           config=config)}
        four.update({k: programs[k] for k in ("main_chunk", "final_chunk", "finalize")})
        out["concurrent"] = concurrent_compile(four, a.concurrent)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
