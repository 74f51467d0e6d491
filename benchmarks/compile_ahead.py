"""A fresh process's first `gj.optimize`, with and without `optim.compile_ahead`: wall time
from the call to the grasps (compilation included: nothing is cached), and whether the two
give the same grasps bit for bit.

    python benchmarks/compile_ahead.py                          # bundled banana, 32 x 600 steps
    python benchmarks/compile_ahead.py --object mug --grasps 8 --steps 200

Each variant runs in its own Python process (a fresh process is what `make run` and a sweep
start from), one after the other.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time


def child(a) -> None:
    import jax
    import numpy as np

    import graspd_jax as gj
    from graspd_jax import assets

    hand = gj.load_hand()
    path = next(p for p in assets.bundled_paths() if p.stem == a.object)
    obj = gj.load_object(path)
    config = gj.Config().replace(optim={"steps": a.steps, "compile_ahead": a.ahead == "on"})
    t = time.perf_counter()
    g = gj.optimize(hand, obj, key=jax.random.key(0), num_grasps=a.grasps, config=config)
    wall = time.perf_counter() - t
    np.savez(a.save, wrist_pos=g.wrist_pos, wrist_quat=g.wrist_quat, joints=g.joints,
             pregrasp_joints=g.pregrasp_joints, squeeze_joints=g.squeeze_joints, loss=g.loss,
             score=g.score)
    print(json.dumps({"ahead": a.ahead, "wall_s": wall, "device": jax.devices()[0].platform}),
          flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--object", default="banana")
    ap.add_argument("--grasps", type=int, default=32)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--json", default=None)
    ap.add_argument("--ahead", choices=("on", "off"), help=argparse.SUPPRESS)
    ap.add_argument("--save", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.ahead:
        return child(a)
    import numpy as np

    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    rows, saved = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for variant in ("off", "on"):
            saved[variant] = os.path.join(tmp, f"{variant}.npz")
            out = subprocess.run(
                [sys.executable, __file__, "--object", a.object, "--grasps", str(a.grasps),
                 "--steps", str(a.steps), "--ahead", variant, "--save", saved[variant]],
                env=env, check=True, capture_output=True, text=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            print(f"compile_ahead {variant:3s}: first optimize {rows[-1]['wall_s']:.1f} s "
                  f"({a.object}, {a.grasps} grasps x {a.steps} steps, {rows[-1]['device']})",
                  flush=True)
        off, on = np.load(saved["off"]), np.load(saved["on"])
        same = all(np.array_equal(off[k], on[k], equal_nan=True) for k in off.files)
    print(f"same grasps bit for bit: {same}; saved {rows[0]['wall_s'] - rows[1]['wall_s']:.1f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "same": same}, f, indent=1)


if __name__ == "__main__":
    main()
