"""Optimiser throughput: compile time, steady step time, grasps/s per batch size, and quality.

    python benchmarks/throughput.py                       # CPU defaults
    python benchmarks/throughput.py --batches 16 256 1024 4096 --steps 400 --json out.json

For each batch size n: the chunk function is lowered and compiled once (`compile_s`), one
warm chunk is timed with `block_until_ready` (`step_ms` per optimiser step for the whole
batch), and `grasps_per_s` = n / (steps * step time) is the rate of fully optimised grasps at
the configured step count (compilation excluded; it is paid once per sweep; with
``--final-stage`` the final stage's step is timed too and grasps/s counts both stages' steps).
Memory per grasp: XLA's peak buffer size of the compiled chunk (arguments, outputs and
temporaries) over the batch. ``--set JSON`` overrides the Config (e.g. an optimisation
switched off). A profile of one step's stages (FK, SDF contact, losses, Adam) is printed for
the largest batch. Quality of the optimised grasps (contact area, fingers in contact,
penetration) is reported next to speed for a full run at the first batch size.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import assets, load_hand, load_object
from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config
from graspd_jax.hand import hand_kwargs
from graspd_jax.optim import optimizer as opt


def _time(fn, repeats=3):
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return best


def bench_batch(hand, obj, config: Config, n: int, chunk: int) -> dict:
    keys = jax.random.split(jax.random.key(0), n)
    open_j = jnp.asarray(hand_lib.default_open_joints(hand))
    params, state = opt.init_state(keys, hand, obj.sdf, open_j, config=config)
    valid = jnp.ones((n,), bool)
    start = jnp.asarray(0)
    t = time.perf_counter()
    compiled = opt.run_chunk.lower(
        params, state, valid, start, hand, obj.sdf, config=config, length=chunk
    ).compile()
    compile_s = time.perf_counter() - t
    mem = compiled.memory_analysis()  # XLA's buffers of the compiled chunk, whole batch
    peak = getattr(mem, "peak_memory_in_bytes", 0) or (
        mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes)
    run = lambda: compiled(params, state, valid, start, hand, obj.sdf)  # noqa: E731
    jax.block_until_ready(run())
    chunk_s = _time(run, repeats=2)
    step_s = chunk_s / chunk
    return {
        "batch": n,
        "compile_s": compile_s,
        "step_ms": 1e3 * step_s,
        "grasps_per_s": n / (config.optim.steps * step_s),
        "temp_mib": mem.temp_size_in_bytes / 2**20,
        "memory_per_grasp_kib": peak / n / 2**10,
    }


def stage_profile(hand, obj, config: Config, n: int) -> dict:
    """ms per call of each stage for a batch of n grasps (each jitted on its own)."""
    keys = jax.random.split(jax.random.key(1), n)
    open_j = jnp.asarray(hand_lib.default_open_joints(hand))
    params, _ = opt.init_state(keys, hand, obj.sdf, open_j, config=config)
    sched = losses_lib.schedule(jnp.asarray(0), config)

    fk = jax.jit(jax.vmap(lambda p: losses_lib.hand_state(hand, p).points))
    pts = fk(params)
    sdf_q = jax.jit(jax.vmap(jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj.sdf, x))))

    def loss_one(p):
        terms = losses_lib.grasp_terms(p, hand, obj.sdf, sched, config)
        return losses_lib.total_loss(terms, config)

    loss = jax.jit(jax.vmap(loss_one))
    grad = jax.jit(jax.vmap(jax.value_and_grad(loss_one)))
    out = {}
    for name, fn in (
        ("fk_points", lambda: fk(params)),
        ("sdf_lookup", lambda: sdf_q(pts)),
        ("loss_forward", lambda: loss(params)),
        ("loss_and_grad", lambda: grad(params)),
    ):
        jax.block_until_ready(fn())
        out[name + "_ms"] = 1e3 * _time(fn)
    return out


def quality(hand, obj, config: Config, n: int) -> dict:
    t = time.perf_counter()
    g = opt.optimize(hand, obj, key=0, num_grasps=n, config=config)
    wall = time.perf_counter() - t
    q = jnp.asarray(
        np.concatenate([g.wrist_pos - obj.mesh.offset, g.wrist_quat, g.joints], 1), jnp.float32
    )
    pts = jax.vmap(lambda x: hand_lib.surface_points(hand, x)[0])(q)
    d = np.asarray(jax.vmap(jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x)))(pts))
    near = d < 3e-3
    area = (near * np.asarray(hand.point_area)).sum(1) * 1e4
    fingers = [
        len({hand.finger_of_link[link] for link in hand.point_link[near[i]]} - {0})
        for i in range(n)
    ]
    return {
        "n": n,
        "wall_s_including_compile": wall,
        "contact_area_cm2_mean": float(area.mean()),
        "fingers_in_contact_mean": float(np.mean(fingers)),
        "frac_3plus_links_groups": float(np.mean(np.array(fingers) >= 2)),
        "max_penetration_mm_mean": float(np.maximum(0, -d.min(1)).mean() * 1e3),
        "loss_mean": float(g.loss.mean()),
        "valid": int(g.valid.sum()),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[16, 64, 256])
    ap.add_argument("--steps", type=int, default=None, help="optimiser steps (default: Config)")
    ap.add_argument("--chunk", type=int, default=10, help="steps per timed chunk")
    ap.add_argument("--object", default=None, help="mesh file (default: bundled mug)")
    ap.add_argument("--quality-n", type=int, default=16, help="grasps of the quality run; 0: skip")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--set", default="{}", metavar="JSON",
                    help='Config overrides, e.g. \'{"hand": {"object_in_hand_points": 0}}\'')
    ap.add_argument("--final-stage", action="store_true",
                    help="also time the final stage's step (its own terms and weights)")
    args = ap.parse_args(argv)

    config = Config().replace(**json.loads(args.set))
    if args.steps:
        config = config.replace(optim={"steps": args.steps})
    path = args.object or str(next(p for p in assets.bundled_paths() if "mug" in p.name))
    hand = load_hand(**hand_kwargs(config.hand))
    obj = load_object(path, resolution=config.object.resolution)
    dev = jax.devices()[0]
    print(f"device: {dev.platform} {dev.device_kind} x{len(jax.devices())}; object {path}")
    print(f"P={hand.points_local.shape[0]} hand samples, SDF {config.object.resolution}^3, "
          f"{config.optim.steps} steps per grasp")
    rows = []
    print(f"{'batch':>6} {'compile s':>10} {'step ms':>9} {'grasps/s':>9} {'KiB/grasp':>9}")
    for n in args.batches:
        try:
            r = bench_batch(hand, obj, config, n, args.chunk)
        except Exception as e:  # out of memory on large batches
            print(f"{n:>6} failed: {type(e).__name__}: {str(e).splitlines()[0][:80]}")
            break
        if args.final_stage:
            f = bench_batch(hand, obj, config.final_stage(), n, args.chunk)
            r["final_compile_s"], r["final_step_ms"] = f["compile_s"], f["step_ms"]
            m, k = config.main_steps, config.final_steps
            r["grasps_per_s"] = n / (1e-3 * (m * r["step_ms"] + k * f["step_ms"]))
        rows.append(r)
        final = (f"  final stage: compile {r['final_compile_s']:.1f} s, step "
                 f"{r['final_step_ms']:.2f} ms" if args.final_stage else "")
        print(f"{n:>6} {r['compile_s']:>10.1f} {r['step_ms']:>9.2f} {r['grasps_per_s']:>9.1f} "
              f"{r['memory_per_grasp_kib']:>9.0f}" + final)
    prof = stage_profile(hand, obj, config, rows[-1]["batch"]) if rows else {}
    if prof:
        print(f"stages at batch {rows[-1]['batch']} (ms per call): "
              + ", ".join(f"{k[:-3]} {v:.2f}" for k, v in prof.items()))
    qual = quality(hand, obj, config, args.quality_n) if args.quality_n else {}
    if qual:
        print("quality: " + ", ".join(f"{k} {v:.3g}" for k, v in qual.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "device": f"{dev.platform} {dev.device_kind}",
                    "num_devices": len(jax.devices()),
                    "python": platform.python_version(),
                    "jax": jax.__version__,
                    "config_steps": config.optim.steps,
                    "settings": json.loads(args.set),
                    "batches": rows,
                    "stages": prof,
                    "quality": qual,
                },
                f,
                indent=2,
            )


if __name__ == "__main__":
    main()
