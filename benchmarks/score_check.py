"""How well the predicted-success score ranks grasps, against MuJoCo's verdicts.

    python benchmarks/quality.py --objects sphere,box,mug,bottle --sizes 0.16,0.24 \\
        --grasps-jsonl g.jsonl
    python benchmarks/score_check.py g.jsonl [more.jsonl ...]

Reads the per-grasp rows of `quality.py --grasps-jsonl` (score, features, rollout verdict)
and prints, for the score stored with each grasp, for `optimizer.grasp_score` recomputed from
the stored features (the current code's score), and for every feature alone: the AUC (the
chance that a grasp that held ranks above one that failed; 0.5 is chance, below 0.5 the
feature ranks the wrong way round) and the success of the top-k of each
(object, size, ablation) group (`--top`, default 2,5). The top quarter of each group is what
`optimize(candidates=4)` keeps: its candidates are these same grasps (the same keys); by
"grasp_score x closing_factor", what the sweep's closing screen keeps (`graspd_jax.screen`).
"""

from __future__ import annotations

import argparse
import gzip
import json
from collections import defaultdict

import numpy as np

from graspd_jax.optim import optimizer


def auc(x: np.ndarray, held: np.ndarray) -> float:
    """P(x of a held grasp > x of a failed one), ties counting half."""
    pos, neg = x[held], x[~held]
    if not len(pos) or not len(neg):
        return float("nan")
    diff = pos[:, None] - neg[None, :]
    return float(np.mean((diff > 0) + 0.5 * (diff == 0)))


def top_k(x: np.ndarray, held: np.ndarray, groups: list[np.ndarray], k: int) -> float:
    """Mean over groups of the success of the k grasps with the highest x."""
    return float(np.mean([held[g[np.argsort(-x[g], kind="stable")[:k]]].mean()
                          for g in groups]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="+", help="quality.py --grasps-jsonl files (or .gz)")
    ap.add_argument("--top", default="2,5", help="comma-separated k of the top-k columns")
    a = ap.parse_args()
    ks = [int(k) for k in a.top.split(",") if k]
    rows = [json.loads(line) for f in a.files
            for line in (gzip.open(f, "rt") if f.endswith(".gz") else open(f)) if line.strip()]
    held = np.array([r["success"] for r in rows], bool)
    index = defaultdict(list)
    for i, r in enumerate(rows):
        index[(r["object"], r["size"], r["ablation"])].append(i)
    groups = [np.array(g) for g in index.values()]
    feats = {k.removeprefix("feature_"): np.array([r[k] for r in rows], np.float64)
             for k in rows[0] if k.startswith("feature_")}
    rankers = {"stored score": np.array([r["score"] for r in rows], np.float64),
               "grasp_score (now)": optimizer.grasp_score(feats)}
    rankers.update({f"feature {k}": v for k, v in feats.items()})
    rankers["epsilon (analytic Q1)"] = np.array([r["epsilon"] for r in rows], np.float64)
    if "closing_factor" in feats:  # quality.py since the closing screen: what the sweep keeps
        rankers["grasp_score x closing_factor"] = rankers["grasp_score (now)"] * feats[
            "closing_factor"]
    print(f"{len(rows)} grasps in {len(groups)} groups, {held.sum()} held "
          f"({held.mean():.3f})")
    print(f"{'ranked by':34s}   AUC" + "".join(f"  top-{k:<2d}" for k in ks))
    for name, x in rankers.items():
        x = np.where(np.isfinite(x), x, -np.inf)
        print(f"{name:34s} {auc(x, held):5.2f}"
              + "".join(f"  {top_k(x, held, groups, k):6.3f}" for k in ks))
    cols = {"score": rankers["grasp_score (now)"]}
    if "grasp_score x closing_factor" in rankers:
        cols["x closing"] = rankers["grasp_score x closing_factor"]
    print(f"\n{'object':>10} {'size':>5} {'n':>3} {'held':>5}"
          + "".join(f"  {c} top-{k:<2d}" for c in cols for k in ks))
    for (name, size, ablation), g in zip(index, groups):
        print(f"{name:>10} {size:5.2f} {len(g):3d} {held[g].sum():5d}"
              + "".join(f"  {' ' * len(c)} {top_k(x, held, [g], k):6.3f}"
                        for c, x in cols.items() for k in ks)
              + ("" if ablation == "none" else f"  ({ablation})"))


if __name__ == "__main__":
    main()
