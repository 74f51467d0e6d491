"""What the deterministic-GPU flags cost the optimiser step, flag by flag.

    python benchmarks/determinism_cost.py --batch 256 --steps 400 --json det.json     # on a GPU
    python benchmarks/determinism_cost.py --batch 8 --steps 20 --chunk 10               # CPU check

`graspd_jax.determinism` sets two XLA flags (same seed, same grasps on a GPU); on one H200 a
round of 256 grasps x 800 steps took ~34 s with both against ~5 s without
(`benchmarks/results/quality43.md`). Here each variant of XLA_FLAGS runs
`benchmarks/throughput.py` (main and final stage steps of the bundled mug, compiled and
timed; no quality run) in its own process, since XLA reads its flags once a process:

  none           XLA's defaults
  deterministic  --xla_gpu_deterministic_ops=true alone (`_finalize` does not compile with it
                 on jax 0.11.2, the main and final steps do)
  no_triton_gemm --xla_gpu_enable_triton_gemm=false alone
  both           the two (what the sweep sets)

Printed per variant: compile s, main and final step ms, grasps/s, and the step time over
``none``'s. On the CPU the flags change nothing (a check that the script runs).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from graspd_jax import determinism
from graspd_jax.determinism import GPU_DETERMINISTIC_FLAGS

VARIANTS = {
    "none": (),
    "deterministic": (GPU_DETERMINISTIC_FLAGS[0],),
    "no_triton_gemm": (GPU_DETERMINISTIC_FLAGS[1],),
    "both": GPU_DETERMINISTIC_FLAGS,
}
HERE = Path(__file__).resolve().parent


def run_variant(flags: tuple[str, ...], batch: int, steps: int, chunk: int,
                timeout: float) -> dict:
    """One throughput.py process with XLA_FLAGS = the caller's minus ours, plus ``flags``."""
    env = {**os.environ, "XLA_FLAGS": determinism.with_flags(os.environ.get("XLA_FLAGS", ""),
                                                             flags)}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "t.json"
        cmd = [sys.executable, str(HERE / "throughput.py"), "--batches", str(batch),
               "--steps", str(steps), "--chunk", str(chunk), "--quality-n", "0",
               "--final-stage", "--json", str(out)]
        try:
            p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"error": f"over {timeout:.0f} s"}
        if p.returncode or not out.exists():
            tail = (p.stderr or p.stdout).strip().splitlines()[-1:] or ["no output"]
            return {"error": f"exit {p.returncode}: {tail[0][:160]}"}
        rows = json.loads(out.read_text())["batches"]
        if not rows:  # throughput.py printed the failure and went on
            return {"error": " ".join(p.stdout.split())[-160:]}
        return rows[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--chunk", type=int, default=20)
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated")
    ap.add_argument("--timeout", type=float, default=300.0, help="s per variant")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    results = {}
    print(f"batch {a.batch}, {a.steps} steps, XLA_FLAGS of the caller: "
          f"{os.environ.get('XLA_FLAGS', '')!r}", flush=True)
    print(f"{'variant':<15} {'compile s':>9} {'step ms':>8} {'final ms':>8} {'grasps/s':>9} "
          f"{'x none':>7}", flush=True)
    for name in a.variants.split(","):
        r = run_variant(VARIANTS[name], a.batch, a.steps, a.chunk, a.timeout)
        results[name] = {"xla_flags": list(VARIANTS[name]), **r}
        if "error" in r:
            print(f"{name:<15} failed: {r['error']}", flush=True)
            continue
        base = results.get("none", {}).get("step_ms")
        ratio = f"{r['step_ms'] / base:7.2f}" if base else f"{'-':>7}"
        print(f"{name:<15} {r['compile_s'] + r.get('final_compile_s', 0.0):9.1f} "
              f"{r['step_ms']:8.2f} {r.get('final_step_ms', float('nan')):8.2f} "
              f"{r['grasps_per_s']:9.1f} {ratio}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
