"""End-to-end throughput of a sweep: optimised, evaluated and sim-validated grasps per second.

    python benchmarks/pipeline.py                          # small CPU settings, bundled objects
    python benchmarks/pipeline.py --objects 13 --grasps 8 --candidates 4 --steps 300 \\
        --mjx 2 --json benchmarks/results/pipeline_cpu.json
    python benchmarks/pipeline.py --objects 13 --grasps 64 --candidates 1 --steps 400 \\
        --collision-every 4 --no-deterministic          # a GPU, XLA's default (fast) flags

What it prints, on the bundled objects (the first ``--objects`` by name):

1. **optimiser** on the first object, exactly as the sweep calls it
   (``batching.optimize_in_batches``, grasps x candidates in one batch): the first call's wall
   time minus the second's is the compile time; the second gives optimised grasps/s (every
   candidate counts: it was optimised).
2. **evaluation** of those grasps: analytic metrics alone, then with the rollouts of each
   simulator: ``mujoco`` (MuJoCo C, CPU threads) on all of them, ``mjx`` on ``--mjx`` of them
   (0: skipped; MJX on a CPU runs a few rollouts a second), first call (compile) and second
   call (run) apart.
3. **sweep**: ``python -m graspd_jax.sweep`` in this process (the optimiser is compiled by then:
   the sweep's wall time is run time; the figure "with compile" adds step 1's compile time),
   pipelined and, with ``--sequential-too``, sequential. With both, a warm-up sweep (sequential,
   not reported) runs first: the first sweep of a process also pays the evaluation's
   compilations (one per object shape) and fills its in-process object caches, which would
   favour whichever mode runs second. Sim-validated grasps/s = grasps that held in simulation /
   wall seconds from the sweep's start to its summary. The busy fraction of every stage is the
   sweep's own (``run.json`` ``stages``).

The machine's load average at the start and end is printed: figures taken while other work
runs on the same cores are slower than the machine can do.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from graspd_jax import assets, batching, determinism, results, sweep
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, evaluate
from graspd_jax.hand import hand_kwargs, load_hand
from graspd_jax.objects import load_object


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def bench_optimizer(hand, obj, config: Config, grasps: int, candidates: int) -> tuple:
    """(grasps, figures): compile and run time of one object's optimisation."""
    n = grasps * candidates
    plan = batching.plan_batches(hand, obj, n, config)

    def once():
        return batching.optimize_in_batches(hand, obj, key=0, num_grasps=grasps, config=config,
                                            plan=plan, candidates=candidates)

    _, first_s = _timed(once)
    g, run_s = _timed(once)
    return g, {"optimised": n, "kept": grasps, "steps": config.optim.steps,
               "first_call_s": first_s, "run_s": run_s,
               "compile_s": max(first_s - run_s, 0.0),
               "optimised_grasps_per_s": n / run_s, "batch_plan": plan.describe()}


def bench_evaluate(hand, obj, grasps, mjx_grasps: int) -> dict:
    """Evaluated grasps/s: analytic metrics alone and with each simulator's rollouts."""
    out = {}
    analytic = EvalConfig(simulate=False)
    evaluate(hand, obj, grasps, config=analytic)  # compiles the analytic batch
    _, a_s = _timed(lambda: evaluate(hand, obj, grasps, config=analytic))
    out["analytic"] = {"grasps": len(grasps), "run_s": a_s, "grasps_per_s": len(grasps) / a_s}
    m, c_s = _timed(lambda: evaluate(hand, obj, grasps, config=EvalConfig(simulator="mujoco")))
    out["mujoco"] = {"grasps": len(grasps), "run_s": c_s, "grasps_per_s": len(grasps) / c_s,
                     "rollout_s": c_s - a_s, "held": int(np.sum(m.sim_success)),
                     "workers": EvalConfig().workers}
    if mjx_grasps > 0:
        few = grasps.take(np.arange(min(mjx_grasps, len(grasps))))
        cfg = EvalConfig(simulator="mjx")
        _, first_s = _timed(lambda: evaluate(hand, obj, few, config=cfg))
        mm, run_s = _timed(lambda: evaluate(hand, obj, few, config=cfg))
        out["mjx"] = {"grasps": len(few), "first_call_s": first_s, "run_s": run_s,
                      "compile_s": max(first_s - run_s, 0.0),
                      "grasps_per_s": len(few) / run_s,
                      "held": int(np.sum(mm.sim_success)),
                      "held_mujoco": int(np.sum(m.sim_success[: len(few)]))}
    return out


def bench_sweep(paths, out: Path, args, sequential: bool) -> dict:
    """One sweep in this process; its wall time, successes and stage busy fractions."""
    argv = [*map(str, paths), "--out", str(out), "--grasps", str(args.grasps),
            "--candidates", str(args.candidates), "--steps", str(args.steps), "--no-report"]
    argv += ["--sequential"] if sequential else []
    argv += ["--collision-every", str(args.collision_every)]
    argv += ["--held-terms", args.held_terms] if args.held_terms else []
    argv += ["--select-every", str(args.select_every)]
    argv += ["--size", args.size] if args.size else []
    argv += [] if args.deterministic else ["--no-deterministic"]
    if args.prefetch is not None and not sequential:
        argv += ["--prefetch", str(args.prefetch)]
    stdout = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stdout(stdout):
        code = sweep.main(argv)
    wall = time.perf_counter() - t
    run = json.loads((out / "run.json").read_text())
    held = kept = 0
    for r in results.iter_results(out):
        held += int(np.sum(r["sim_success"]))
        kept += len(r)
    stats = run["stats"]
    return {"mode": "sequential" if sequential else "pipelined", "exit": code,
            "objects": stats["succeeded"], "grasps": kept, "held": held,
            "sweep_wall_s": stats["wall_s"], "call_wall_s": wall,
            "optimize_s": stats["optimize_s"], "evaluate_s": stats["evaluate_s"],
            "optimizer_traces": run["optimizer_traces"], "stages": run["stages"],
            "prefetch_processes": run["pipeline"]["prefetch_processes"],
            "stage_line": sweep.format_stages(run["stages"], stats["wall_s"]),
            "sim_validated_per_s": held / stats["wall_s"],
            "evaluated_per_s": kept / stats["wall_s"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--objects", type=int, default=13, help="bundled objects (by name)")
    p.add_argument("--grasps", type=int, default=2, help="grasps kept per object")
    p.add_argument("--candidates", type=int, default=2, help="candidates per grasp kept")
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--mjx", type=int, default=0, metavar="M",
                   help="grasps evaluated with the MJX simulator (0: skip; slow on a CPU)")
    p.add_argument("--prefetch", type=int, default=None, help="the sweep's --prefetch")
    p.add_argument("--sequential-too", action="store_true",
                   help="also run the sweep with --sequential (no overlap) for comparison")
    p.add_argument("--collision-every", type=int, default=1, metavar="K",
                   help="the sweep's --collision-every (optim and final collision_every)")
    p.add_argument("--held-terms", default="", metavar="NAMES",
                   help="the sweep's --held-terms (default: the sweep's, all three)")
    p.add_argument("--select-every", type=int, default=1, metavar="K",
                   help="the sweep's --select-every (optim and final select_every)")
    p.add_argument("--size", default="", metavar="D1,D2,...",
                   help="the sweep's --size: every object once per size (e.g. 0.12,0.2: "
                        "26 (object, size) pairs of the 13 bundled objects)")
    p.add_argument("--deterministic", action=argparse.BooleanOptionalAction, default=True,
                   help="the sweep's --deterministic: on a GPU, XLA's deterministic flags, set "
                        "here before JAX starts (the sweep in this process needs them from the "
                        "first computation on); --no-deterministic: XLA's defaults")
    p.add_argument("--json", metavar="FILE", help="write the figures here")
    args = p.parse_args(argv)
    if args.deterministic:  # before the first computation (XLA reads its flags once)
        determinism.deterministic_gpu()

    import jax

    load0 = os.getloadavg()
    t_all = time.perf_counter()
    paths = sorted(assets.bundled_paths(), key=lambda q: q.stem)[: args.objects]
    every = {"collision_every": args.collision_every, "select_every": args.select_every}
    held = ({"held_terms": tuple(args.held_terms.split(","))} if args.held_terms else {})
    config = Config().replace(optim={"steps": args.steps, **every, **held}, final=every)
    hand = load_hand(**hand_kwargs(config.hand))
    obj = load_object(paths[0], 1.0, resolution=config.object.resolution,
                      num_surface=config.object.num_surface)
    device = f"{jax.default_backend()} ({os.cpu_count()} CPU cores, {platform.processor()})"
    print(f"device: {device}; load average at start {load0[0]:.2f} (1 min)", flush=True)
    print(f"settings: {len(paths)} bundled objects, {args.grasps} grasps kept of "
          f"{args.grasps * args.candidates} optimised per object, {args.steps} steps", flush=True)

    grasps, opt = bench_optimizer(hand, obj, config, args.grasps * args.candidates, 1)
    print(f"optimiser ({paths[0].stem}, {opt['optimised']} grasps x {args.steps} steps, "
          f"{opt['batch_plan']}): compile {opt['compile_s']:.1f} s, run {opt['run_s']:.2f} s "
          f"-> {opt['optimised_grasps_per_s']:.2f} optimised grasps/s", flush=True)
    ev = bench_evaluate(hand, obj, grasps, args.mjx)
    print(f"evaluation ({paths[0].stem}, {len(grasps)} grasps): analytic "
          f"{ev['analytic']['grasps_per_s']:.2f} grasps/s; mujoco (C, "
          f"{ev['mujoco']['workers']} threads) {ev['mujoco']['grasps_per_s']:.2f} grasps/s "
          f"(rollouts {ev['mujoco']['rollout_s']:.2f} s, {ev['mujoco']['held']} held)",
          flush=True)
    if "mjx" in ev:
        x = ev["mjx"]
        print(f"evaluation mjx ({x['grasps']} grasps): compile {x['compile_s']:.1f} s, run "
              f"{x['run_s']:.2f} s -> {x['grasps_per_s']:.3f} grasps/s ({x['held']} held; "
              f"MuJoCo C: {x['held_mujoco']})", flush=True)
    else:
        print("evaluation mjx: skipped (--mjx M to run it on M grasps)", flush=True)

    sweeps = []
    work = Path(tempfile.mkdtemp(prefix="pipeline_bench_"))
    try:
        if args.sequential_too:
            w = bench_sweep(paths, work / "warmup", args, True)
            print(f"warm-up sweep (sequential, not compared): {w['sweep_wall_s']:.1f} s",
                  flush=True)
        for sequential in ([False, True] if args.sequential_too else [False]):
            s = bench_sweep(paths, work / ("seq" if sequential else "pipe"), args, sequential)
            s["sim_validated_per_s_with_compile"] = s["held"] / (s["sweep_wall_s"]
                                                                 + opt["compile_s"])
            sweeps.append(s)
            print(f"sweep {s['mode']}: {s['objects']} objects, {s['held']} of {s['grasps']} "
                  f"held, {s['sweep_wall_s']:.1f} s start to summary (optimiser compiled "
                  f"before; {s['optimizer_traces']} traces) -> {s['evaluated_per_s']:.3f} "
                  f"evaluated grasps/s, {s['sim_validated_per_s']:.3f} sim-validated grasps/s "
                  f"({s['sim_validated_per_s_with_compile']:.3f} with the "
                  f"{opt['compile_s']:.0f} s compile)", flush=True)
            print(f"  {s['stage_line']}", flush=True)
        if len(sweeps) == 2:
            a, b = sweeps
            same = all(
                np.array_equal(ra[f], rb[f])
                for ra, rb in zip(results.iter_results(work / "pipe"),
                                  results.iter_results(work / "seq"))
                for f in ("joints", "wrist_pos", "sim_success", "sim_displacement_cm_mean"))
            print(f"pipelined / sequential wall: {a['sweep_wall_s']:.1f} / "
                  f"{b['sweep_wall_s']:.1f} s = {a['sweep_wall_s'] / b['sweep_wall_s']:.2f}; "
                  f"same grasps and outcomes: {same}", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    load1 = os.getloadavg()
    total = time.perf_counter() - t_all
    print(f"load average at end {load1[0]:.2f} (1 min); benchmark wall {total:.0f} s",
          flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"device": device, "python": sys.version.split()[0], "jax": jax.__version__,
             "args": vars(args), "load_average_start": load0, "load_average_end": load1,
             "optimizer": opt, "evaluate": ev, "sweeps": sweeps, "wall_s": total},
            indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
