"""How well the closing alone predicts the whole protocol's verdict; the fit of
``graspd_jax.evaluate.screening.CLOSING_FACTOR``.

    python benchmarks/screen_fit.py                       # the agree29 set: 10 objects x 104
    python benchmarks/screen_fit.py --json out.json       # also every grasp's closing

For every (object, size) of a ``mjx_agreement.py --grasps-file`` (default
``results/agree29_grasps.npz``: 400 steps, seed 0, one candidate a grasp), the closing of each
grasp is simulated once in MuJoCo C (``simulate.closing``: the protocol's start, approach and
squeeze, no pull) and set beside MuJoCo C's verdict under the whole protocol (default
``results/agree29_mujoco_cpu.json``). Printed: held share by closing drift, rotation and
fingertips touching; a logistic fit of the verdict on (drift cm, rotation deg, tips), on all
grasps and with each object held out (AUC within the held-out object); the AUC of the
factor as it stands in ``CLOSING_FACTOR``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from mjx_agreement import _load_poses
from quality import load_sized
from scipy.optimize import minimize

import graspd_jax as gj
from graspd_jax import assets, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, core, screening, simulate

HERE = Path(__file__).resolve().parent


def auc(score: np.ndarray, held: np.ndarray) -> float:
    """P(score of a held grasp > score of a failed one), ties half."""
    pos, neg = score[held], score[~held]
    if not len(pos) or not len(neg):
        return float("nan")
    return float(np.mean(pos[:, None] > neg[None, :]) + 0.5 * np.mean(pos[:, None] == neg[None, :]))


def fit(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Logistic regression weights (intercept first) by maximum likelihood."""
    X = np.concatenate([np.ones((len(x), 1)), x], axis=1)

    def nll(w):
        z = X @ w
        return float(np.sum(np.logaddexp(0.0, z) - y * z))

    return minimize(nll, np.zeros(X.shape[1]), method="BFGS").x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps-file", default=str(HERE / "results" / "agree29_grasps.npz"))
    ap.add_argument("--verdicts", default=str(HERE / "results" / "agree29_mujoco_cpu.json"))
    ap.add_argument("--json", default=None, help="write every grasp's closing and verdict here")
    a = ap.parse_args()
    poses = _load_poses(a.grasps_file)
    ref = json.load(open(a.verdicts))["grasps"]
    verdict = {(r["object"], round(r["size"], 4), r["grasp"]): r["mujoco_success"] for r in ref}
    cfg = Config()
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    paths = {p.stem: p for p in assets.bundled_paths()}
    config = EvalConfig()
    rows = []
    for (name, size), p in poses.items():
        obj = load_sized(paths[name], size, **objects.object_kwargs(cfg.object))
        scene = core.sim_scene(hand, obj, config)
        t0 = time.perf_counter()
        r = simulate.closing(scene, p["pos"], p["quat"], p["pre"], p["gra"], p["squ"],
                             config=config, pregrasp_wrist_pos=p["pre_pos"],
                             pregrasp_wrist_quat=p["pre_quat"])
        dt = time.perf_counter() - t0
        f = screening.closing_factor(r)
        held = np.array([verdict[(name, round(size, 4), i)] for i in range(len(f))])
        print(f"{name} {size:.2f}: {len(f)} grasps, closing {dt:.1f} s; held {held.sum()}; "
              f"factor AUC {auc(f, held):.3f}", flush=True)
        rows += [dict(object=name, size=size, grasp=i, drift_cm=float(r.drift_cm[i]),
                      rotation_deg=float(r.rotation_deg[i]),
                      tips=int(r.fingertips_in_contact[i]), start_fail=bool(r.start_fail[i]),
                      factor=float(f[i]), held=bool(held[i])) for i in range(len(f))]
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=0))
    obj = np.array([r["object"] for r in rows])
    held = np.array([r["held"] for r in rows])
    x = np.array([[r["drift_cm"], r["rotation_deg"], min(r["tips"], screening.MAX_TIPS)]
                  for r in rows])
    print(f"\n{len(rows)} grasps, {held.sum()} held")
    for label, col, edges in (("drift cm", 0, (0, 0.25, 0.5, 0.75, 1, 1.5, 2, 3, 5, np.inf)),
                              ("rotation deg", 1, (0, 2, 5, 10, 15, np.inf)),
                              ("fingertips", 2, (0, 1, 2, 3, 4, 5, 6))):
        cells = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = (x[:, col] >= lo) & (x[:, col] < hi)
            cells.append(f"[{lo:g}, {hi:g}) {held[m].sum()}/{m.sum()}")
        print(f"held by {label}: " + ", ".join(cells))
    w = fit(x, held.astype(float))
    print(f"fit on all: a {w[0]:.3f}, b {-w[1]:.3f} (drift), c {-w[2]:.3f} (rotation), "
          f"d {w[3]:.3f} (tips)   [CLOSING_FACTOR = {screening.CLOSING_FACTOR}]")
    print("held out     n  held  AUC(fit on the others)  AUC(CLOSING_FACTOR)  AUC(-drift)")
    for o in sorted(set(obj)):
        te = obj == o
        wo = fit(x[~te], held[~te].astype(float))
        z = wo[0] + x[te] @ wo[1:]
        print(f"{o:>9} {te.sum():5d} {held[te].sum():5d}  {auc(z, held[te]):22.3f}  "
              f"{auc(np.array([r['factor'] for r, t in zip(rows, te) if t]), held[te]):19.3f}"
              f"  {auc(-x[te, 0], held[te]):11.3f}")


if __name__ == "__main__":
    main()
