"""Are two runs' grasps the same? The per-grasp rows of two `quality.py --grasps-jsonl` files.

    python benchmarks/same_grasps.py a_grasps.jsonl b_grasps.jsonl.gz --object sphere --size 0.12

For one (object, size, ablation), the kept grasps of run A and run B are compared index by
index on every number the rows hold (the score, each ``feature_*``, the verdict's figures):
printed are how many grasps agree exactly, how many of A's grasps appear anywhere in B (by
their closing factor and pregrasp clearance), and the largest difference of each field. Same
seed on the same device should give "64 of 64 identical" (README: reproducibility).
"""

from __future__ import annotations

import argparse
import gzip
import json
import math


def rows_of(path: str, name: str, size: float, ablation: str) -> list[dict]:
    """The rows of one (object, size, ablation) in ``path`` (plain or gzipped JSONL), by index.

    Where the pair appears more than once (a re-run appended to the same file), the first
    run's rows are kept.
    """
    opener = gzip.open if path.endswith(".gz") else open
    out: dict[int, dict] = {}
    with opener(path, "rt") as f:
        for line in f:
            if not line.strip():
                continue
            r = json.loads(line)
            if (r["object"] == name and abs(r["size"] - size) < 1e-9
                    and r.get("ablation", "none") == ablation):
                out.setdefault(int(r["index"]), r)
    return [out[i] for i in sorted(out)]


def _numbers(r: dict) -> dict[str, float]:
    return {k: float(v) for k, v in r.items()
            if isinstance(v, (int, float, bool)) and k not in ("index", "size")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--object", required=True)
    ap.add_argument("--size", type=float, required=True)
    ap.add_argument("--ablation", default="none")
    args = ap.parse_args()
    a = rows_of(args.a, args.object, args.size, args.ablation)
    b = rows_of(args.b, args.object, args.size, args.ablation)
    if not a or not b:
        raise SystemExit(f"same_grasps: {args.object} {args.size} not in "
                         f"{args.a if not a else args.b}")
    n = min(len(a), len(b))
    identical = sum(_numbers(x) == _numbers(y) for x, y in zip(a, b))
    key = ("feature_closing_factor", "feature_pregrasp_clearance_mm")
    in_b = {tuple(r.get(k) for k in key) for r in b}
    anywhere = sum(tuple(r.get(k) for k in key) in in_b for r in a)
    print(f"{args.object} {args.size}: A {len(a)} grasps, B {len(b)}; identical at the same "
          f"index {identical} of {n}; A's grasps found in B (closing factor and pregrasp "
          f"clearance) {anywhere} of {len(a)}")
    worst: dict[str, float] = {}
    for x, y in zip(a, b):
        nx, ny = _numbers(x), _numbers(y)
        for k in nx.keys() & ny.keys():
            d = abs(nx[k] - ny[k])
            if math.isfinite(d):
                worst[k] = max(worst.get(k, 0.0), d)
    for k in sorted(worst):
        print(f"  max |A - B| {k:<40} {worst[k]:.3g}")
    held_a = sum(bool(r["success"]) for r in a)
    held_b = sum(bool(r["success"]) for r in b)
    print(f"  held: A {held_a}/{len(a)}, B {held_b}/{len(b)}")


if __name__ == "__main__":
    main()
