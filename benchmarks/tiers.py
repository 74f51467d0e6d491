"""The closing screen's tiers against passing alone, on the same candidates (an A/B of the
selection only: the grasps optimised and their closings are shared).

    python benchmarks/tiers.py --objects bowl,plate --sizes 0.16 --grasps 16 --candidates 4 \
        --steps 600

Per (object, size): K x N candidates optimised (seed 0, one round), each closing simulated
once (``graspd_jax.screen`` over all of them), then two sets of N kept: "passing" (closing
factor >= 0.5 first, then score x factor; the screen before session 41) and "tiers" (passing
with >= 3 fingertips and <= 0.5 mm hand–hand penetration first: ``screening.screen_tier``).
Every grasp in either set is run through the whole protocol in MuJoCo C once; printed per set:
held, >= 3 fingertips after the squeeze, MuJoCo self-penetration p95 / max and how many are
over 0.5 mm, hand–object MuJoCo depth p95.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, screening


def kept(screened, n: int, tiers: bool) -> np.ndarray:
    """Indices of the n kept of screened candidates, best first: the screen's order, with
    its tiers or with passing alone (no fingertip or self-penetration tier)."""
    f = screened.features
    if tiers:
        return screening.screened_order(screened.score, f)[:n]
    tier = screening.screen_tier(
        f["closing_factor"], f["closing_fingertips"], f["closing_self_penetration_mm"],
        min_tips=0, max_self_penetration_mm=np.inf, penetration_mm=f.get("max_penetration_mm"))
    return screening.ranking(screened.score, f["closing_factor"], tier)[:n]


def row(m, idx) -> dict:
    tips = np.asarray(m.fingertips_in_contact, np.float64)[idx]
    self_mm = np.asarray(m.self_penetration_mm, np.float64)[idx]
    return dict(held=int(np.sum(np.asarray(m.sim_success, bool)[idx])), n=len(idx),
                tips3=int(np.sum(tips >= 3)), self_p95=float(np.percentile(self_mm, 95)),
                self_max=float(self_mm.max()), self_over=int(np.sum(self_mm > 0.5)),
                depth_p95=float(np.percentile(np.asarray(m.sim_penetration_mm)[idx], 95)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="bowl,plate")
    ap.add_argument("--sizes", default="0.16")
    ap.add_argument("--grasps", type=int, default=16)
    ap.add_argument("--candidates", type=int, default=4)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--jsonl", default=None, help="append one JSON line per (object, size)")
    a = ap.parse_args()
    cfg = Config.preset_named("graspd").replace(optim={"steps": a.steps})
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    ev = EvalConfig()
    total = {"passing": [0, 0, 0], "tiers": [0, 0, 0]}  # held, tips3, n
    for name in a.objects.split(","):
        path = next(p for p in assets.bundled_paths() if p.stem == name)
        for size in (float(s) for s in a.sizes.split(",")):
            obj = load_sized(path, size, **objects.object_kwargs(cfg.object))
            g = gj.optimize(hand, obj, key=0, num_grasps=a.grasps * a.candidates, config=cfg)
            s = screening.screen(hand, obj, g, len(g), config=ev)
            sets = {k: kept(s, a.grasps, k == "tiers") for k in total}
            union = np.union1d(sets["passing"], sets["tiers"])
            m = gj.evaluate(hand, obj, s.take(union), config=ev)
            at = {int(j): i for i, j in enumerate(union)}
            out = {"object": name, "size": size, "candidates": len(g),
                   "tier0": int(np.sum(s.features["screen_tier"] == 0)),
                   "passing_candidates": int(np.sum(s.features["screen_tier"] <= 1))}
            for k, idx in sets.items():
                r = row(m, np.array([at[int(j)] for j in idx]))
                out[k] = r
                total[k] = [total[k][0] + r["held"], total[k][1] + r["tips3"],
                            total[k][2] + r["n"]]
                print(f"{name:>8} {size:.2f} {k:>8}: held {r['held']}/{r['n']}  tips>=3 "
                      f"{r['tips3']}  self p95 {r['self_p95']:.2f} max {r['self_max']:.2f} "
                      f"(>0.5: {r['self_over']})  depth p95 {r['depth_p95']:.2f}", flush=True)
            print(f"{'':>14}candidates {len(g)}: passing {out['passing_candidates']}, of which "
                  f"tier 0 {out['tier0']}; {len(union)} grasps simulated", flush=True)
            if a.jsonl:
                with open(a.jsonl, "a") as fh:
                    fh.write(json.dumps(out) + "\n")
    for k, (held, tips3, n) in total.items():
        print(f"all {k:>8}: held {held}/{n}  tips>=3 {tips3}/{n}")


if __name__ == "__main__":
    main()
