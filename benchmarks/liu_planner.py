"""Planner mode of Liu et al. 2020: Q1 bounds, penetration and simulated success before and
after optimising with `Config.liu2020()` (or any preset) on a few bundled objects.

    python benchmarks/liu_planner.py --objects sphere box cylinder --grasps 8 --steps 300

"Before" is the initial poses the optimiser starts from; "after" the optimised grasps. Q1 is
evaluated on the hand's labelled grasp points with the preset's Liu parameters (upper bound:
closed form, D directions; lower bound: the clarabel SOCP). Penetration and success come from
`graspd_jax.evaluate` (analytic metrics and MuJoCo rollouts).
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from graspd_jax import Config, EvalConfig, assets, evaluate, load_hand, load_object, numerics
from graspd_jax import losses as losses_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.hand import hand_kwargs
from graspd_jax.objectives import liu2020, q1
from graspd_jax.optim import optimizer as opt


def q1_bounds(hand, obj, params, config: Config) -> tuple[np.ndarray, np.ndarray]:
    """(n,) upper and lower Q1 bounds of a batch of GraspParams (same units as the loss)."""
    lc = config.liu
    unit = lc.length_unit

    def inputs(p):
        hs = losses_lib.hand_state(hand, p)
        gp, gn = liu2020.grasp_point_frames(hand, hs.geom_pos, hs.geom_mat)
        gd, gg = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj.sdf, x))(gp)
        return gp / unit, gn, gd / unit, numerics.safe_normalize(gg)

    kw = dict(
        mu=lc.mu, alpha=lc.alpha, beta=lc.beta, metric_m=lc.metric_m,
        num_directions=lc.num_directions, torque_scale=lc.torque_scale * unit,
    )
    args = jax.jit(jax.vmap(inputs))(params)
    upper = jax.jit(jax.vmap(lambda *a: q1.q1_upper_bound(*a, **kw)))(*args)
    lower = jax.vmap(lambda *a: q1.q1_lower_bound(*a, **kw))(*args)
    return np.asarray(upper), np.asarray(lower)


def summarize(hand, obj, params, grasps, config, eval_config) -> dict:
    up, lo = q1_bounds(hand, obj, params, config)
    m = evaluate(hand, obj, grasps, config=eval_config)
    return {
        "q1_upper": float(np.mean(up)),
        "q1_lower": float(np.mean(lo)),
        "max_penetration_mm": float(np.mean(m.max_penetration_mm)),
        "contact_area_cm2": float(np.mean(m.contact_area_cm2)),
        "epsilon": float(np.mean(m.epsilon)),
        "sim_success": float(np.mean(m.sim_success)),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["sphere", "box", "cylinder"])
    ap.add_argument("--preset", default="liu2020")
    ap.add_argument("--grasps", type=int, default=8)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    config = Config.preset_named(args.preset).replace(optim={"steps": args.steps})
    eval_config = EvalConfig()
    hand = load_hand(**hand_kwargs(config.hand))
    paths = {p.stem: p for p in assets.bundled_paths()}
    rows = []
    for name in args.objects:
        obj = load_object(paths[name], resolution=config.object.resolution)
        key = jax.random.key(args.seed)
        t = time.perf_counter()
        p0 = opt.initial_params(hand, obj, key=key, num_grasps=args.grasps, config=config)
        before = summarize(hand, obj, p0, opt.grasps_from_params(hand, obj, p0, config=config),
                           config, eval_config)
        last: list = []
        grasps = opt.optimize(hand, obj, key=key, num_grasps=args.grasps, config=config,
                              on_chunk=lambda s, p, loss, last=last: last.append(p))
        after = summarize(hand, obj, last[-1], grasps, config, eval_config)
        rows.append({"object": name, "before": before, "after": after,
                     "wall_s": time.perf_counter() - t})
        print(f"{name:10s} " + "  ".join(
            f"{k} {before[k]:.4g} -> {after[k]:.4g}" for k in before))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"preset": args.preset, "steps": args.steps, "grasps": args.grasps,
                       "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
