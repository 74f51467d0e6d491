"""Fit the score's balance and task factors (`optimizer.BALANCE_FACTOR`, `TASK_FACTOR`).

    python benchmarks/score_fit.py benchmarks/results/quality26_held32_cpu_grasps.jsonl \\
        benchmarks/results/quality27_new_held_cpu_grasps.jsonl \\
        benchmarks/results/quality27_old_held_cpu_grasps.jsonl \\
        benchmarks/results/quality27_steps800_held_cpu_grasps.jsonl
    python benchmarks/score_check.py other_objects_grasps.jsonl   # then check elsewhere

Reads the per-grasp rows of `quality.py --grasps-jsonl` (features, MuJoCo verdict; rows of
ablation "none" only) and fits (a_b, b_b, a_t, b_t) of

    p = base x sigmoid(a_b - b_b (log10(balance_residual + 1e-4) + 2))
             x sigmoid(a_t - b_t (log10(task + 1e-4) + 2))

by likelihood (p read as the probability of holding; base = the score without the two
factors, recomputed from the stored features; a small L2 pull towards 0). It prints the fit on
all files, and leave-one-file-out: fitted on the others, the left-out file's AUC and the held
share of each (object, size) pair's best quarter (what `optimize(candidates=4)` keeps), for
the base score and with the factors.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np
from scipy.optimize import minimize
from score_check import auc

from graspd_jax.optim import optimizer


def load(path: str) -> dict:
    rows = [json.loads(line) for line in open(path)]
    rows = [r for r in rows if r.get("ablation", "none") == "none"]
    feats = {k[len("feature_"):]: np.array([r[k] for r in rows], np.float64)
             for k in rows[0] if k.startswith("feature_")}
    for k in ("balance_residual", "task"):
        if k not in feats:
            raise SystemExit(f"{path}: no feature_{k} (rows older than the feature)")
    base = optimizer.grasp_score({k: v for k, v in feats.items()
                                  if k not in ("balance_residual", "task")})
    x = np.log10(np.maximum(np.stack([feats["balance_residual"], feats["task"]], 1), 0) + 1e-4)
    return dict(base=base, x=x + 2.0, held=np.array([bool(r["success"]) for r in rows]),
                pair=[(r["object"], r["size"]) for r in rows])


def predict(w: np.ndarray, d: dict) -> np.ndarray:
    sig = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    return d["base"] * sig(w[0] - w[1] * d["x"][:, 0]) * sig(w[2] - w[3] * d["x"][:, 1])


def fit(sets: list[dict]) -> np.ndarray:
    def nll(w):
        return -sum(np.sum(np.where(d["held"], np.log(p), np.log1p(-p)))
                    for d in sets for p in [np.clip(predict(w, d), 1e-6, 1 - 1e-6)]) \
            + 0.1 * np.sum(w ** 2)
    return minimize(nll, np.array([2.0, 1.0, 2.0, 1.0]), method="Nelder-Mead",
                    options=dict(maxiter=4000, xatol=1e-4, fatol=1e-6)).x


def best_quarter(score: np.ndarray, d: dict) -> float:
    groups = defaultdict(list)
    for i, key in enumerate(d["pair"]):
        groups[key].append(i)
    kept = [i for idx in groups.values()
            for i in np.array(idx)[np.argsort(-score[idx], kind="stable")[:max(1, len(idx) // 4)]]]
    return float(np.mean(d["held"][kept]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("jsonl", nargs="+")
    a = ap.parse_args()
    sets = [load(p) for p in a.jsonl]
    w = fit(sets)
    print(f"fit on all {sum(len(d['held']) for d in sets)} grasps: BALANCE_FACTOR = "
          f"({w[0]:.2f}, {w[1]:.2f}), TASK_FACTOR = ({w[2]:.2f}, {w[3]:.2f})")
    if len(sets) < 2:
        return
    print("left out                                  n  held | base AUC  best 1/4 | "
          "factors AUC  best 1/4")
    for i, (path, d) in enumerate(zip(a.jsonl, sets, strict=True)):
        wi = fit([s for j, s in enumerate(sets) if j != i])
        p = predict(wi, d)
        print(f"{path.split('/')[-1][:40]:40s} {len(d['held']):4d} {d['held'].mean():.3f} | "
              f"{auc(d['base'], d['held']):.3f}     {best_quarter(d['base'], d):.3f}    | "
              f"{auc(p, d['held']):.3f}        {best_quarter(p, d):.3f}")


if __name__ == "__main__":
    main()
