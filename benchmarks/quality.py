"""Grasp quality in simulation: the bundled objects at several sizes, all grasps and top-5.

    python benchmarks/quality.py                                   # reduced CPU variant
    python benchmarks/quality.py --sizes 0.12,0.16,0.20,0.24 --grasps 64 --json q.json   # GPU
    python benchmarks/quality.py --ablations all --sizes 0.16 --grasps 32           # ablations

For every (object, size) — the object rescaled so its bounding-box diagonal is the size — the
grasps are optimised (seed 0, default settings unless an ablation changes one; with
`--candidates K`, K times as many and the best kept: by the closing screen (those that pass
first, each by score x closing factor), as the sweep does, with further rounds of K times
as many while too few close well (`--rounds`, the sweep's default 8; `--until-tier`, the
screen's tier that counts; the row's ``rounds`` says how many ran), or with `--screen
score` by the predicted-success score alone) and
evaluated with the rollout protocol of DESIGN.md (MuJoCo C). Printed per (object, size):
success of all grasps and of the top-5 by the predicted-success score, p50/p95 of max
penetration (our metric and MuJoCo's contact depth on the simulated geometry),
self-penetration, the share of grasps with >= 3 fingertips in contact after the squeeze,
start-check failures; then the overall rows and the Grasp'D table (CA, IV, CA/IV, epsilon,
Vol, SD; SD of failed grasps capped at the 5 cm success threshold, median beside mean).

Ablations (`--ablations`): each switches one change off alone —
  no_final       final zero-penetration stage off (final.fraction = 0)
  no_pregrasp    pregrasp wrist kept at the grasp pose, fingers only opened
  no_path_probes the approach path checked on the hand's samples alone, not also on its
                 clearance probes (execution.path_probes = False)
  open_pose_pregrasp  fingers opened towards the open pose (the old rule) instead of every
                 contact backed off its normal by the same distance
  mirror_squeeze squeeze = 2 grasp - pregrasp (the old rule) instead of planned forces
  no_press       the squeeze closes the gap only, presses nothing past the surface
                 (execution.press_depth = 0)
  enclosure      not an ablation: the enclosure term switched on (weights.enclosure = 30)
  no_opposition  the opposition term off (weights.opposition = 0)
  no_fingertips  the fingertip-opposition term off
  mesh_sdf       optimise against the mesh SDF instead of mesh + simulated convex pieces
  self_points    self-collision on surface samples (every 4th; all in the final stage)
                 instead of the spheres inscribed in the geoms
  legacy_eval    the old evaluator settings (EvalConfig.legacy()), same grasps as "none"
  unlimited_task_forces  every hand sample's desired force counts in the task term wherever
                 it is (contact.task_band = 0, the original relaxation) instead of only
                 those within ~5 mm of the surface
  no_object_edges the object's sharp-edge samples not kept out of the hand's geoms (both stages)
  edges_final_only  the object's sharp-edge samples kept out in the final stage only
                 (weights.object_edges = 0)
  score_screen   with --candidates K: the best kept by the predicted-success score alone
                 (--screen score) instead of score x closing factor
  collision_every_K, collision_every_K_F  not ablations: the speed settings
                 optim.collision_every = K, final.collision_every = F (default 1): the
                 main / final stage refreshes the costliest collision terms' gradient every
                 K / F steps and holds it in between; a suffix _self holds the
                 self-collision alone (optim.held_terms), e.g. collision_every_4_4_self;
                 a suffix _selS ranks the object samples every S steps
                 (select_every, both stages), e.g. collision_every_4_4_self_sel4

Run a long list of ablations one per process (`for ab in ...; do python quality.py
--ablations $ab --jsonl ...; done`): every ablation compiles its own steps, and on the 2-core
CI machine a process that had compiled four of them died in LLVM with "Cannot allocate memory"
while 18 GB were free (one ablation's process holds ~21k memory maps; vm.max_map_count is 65530).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import functools
import inspect
import json
import os
import platform
import re
import time

import jax
import numpy as np

import graspd_jax as gj
from graspd_jax import assets, determinism, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, screening

ABLATIONS = ("none", "no_final", "no_pregrasp", "no_path_probes", "open_pose_pregrasp",
             "mirror_squeeze",
             "no_press", "no_fingertips", "mesh_sdf", "self_points", "no_sphere_penetration",
             "legacy_eval", "enclosure", "no_opposition", "no_antipodal",
             "unlimited_task_forces", "score_screen", "no_object_edges", "edges_final_only",
             "collision_every_2", "collision_every_4", "collision_every_4_4")
SD_CAP_CM = 5.0


def ablation_settings(name: str, base: Config) -> tuple[Config, EvalConfig, dict]:
    """(Config, EvalConfig, load_object kwargs) of one ablation."""
    ev = EvalConfig()
    load = {}
    if name == "none":
        cfg = base
    elif name == "no_final":
        cfg = base.replace(final={"fraction": 0.0})
    elif name == "no_pregrasp":
        cfg = base.replace(execution={"backoff": (0.0,)})
    elif name == "no_path_probes":
        cfg = base.replace(execution={"path_probes": False})
    elif name == "open_pose_pregrasp":
        cfg = base.replace(execution={"pregrasp_mode": "open_pose"})
    elif name == "mirror_squeeze":
        cfg = base.replace(execution={"squeeze_mode": "mirror"})
    elif name == "no_press":
        cfg = base.replace(execution={"press_depth": 0.0})
    elif name == "enclosure":
        cfg = base.replace(weights={"enclosure": 30.0})
    elif name == "no_opposition":
        cfg = base.replace(weights={"opposition": 0.0})
    elif name == "no_antipodal":
        cfg = base.replace(weights={"antipodal": 0.0})
    elif name == "self_points":
        cfg = base.replace(hand={"self_collision_model": "points"})
    elif name == "no_sphere_penetration":  # off in both stages (the final stage floors it)
        cfg = base.replace(weights={"sphere_penetration": 0.0}, final={"sphere_gain": 0.0})
    elif name == "no_fingertips":
        cfg = base.replace(weights={"fingertips": 0.0})
    elif name == "mesh_sdf":
        cfg = base.replace(object={"geometry": "mesh"})
    elif name == "unlimited_task_forces":
        cfg = base.replace(contact={"task_band": 0.0})
    elif name == "no_object_edges":  # off in both stages (the final stage floors it)
        cfg = base.replace(weights={"object_edges": 0.0}, final={"edge_gain": 0.0})
    elif name == "edges_final_only":  # the final stage's floor keeps it there
        cfg = base.replace(weights={"object_edges": 0.0})
    elif name == "score_screen":  # run() keeps candidates by the score alone
        cfg = base
    elif name.startswith("collision_every_"):  # collision_every_K[_F][_self][_selS]
        m = re.fullmatch(r"(\d+)(?:_(\d+))?(_self)?(?:_sel(\d+))?",
                         name.removeprefix("collision_every_"))
        if m is None:
            raise SystemExit(f"bad ablation {name!r}: collision_every_K[_F][_self][_selS]")
        k, f, self_only, sel = m.groups()
        held = {"held_terms": ["self_collision"]} if self_only else {}
        select = {"select_every": int(sel)} if sel else {}
        cfg = base.replace(optim={"collision_every": int(k), **held, **select},
                           final={"collision_every": int(f or 1), **select})
    elif name == "legacy_eval":
        cfg = base
        ev = EvalConfig.legacy()
    else:
        raise SystemExit(f"unknown ablation {name!r}; choose from {', '.join(ABLATIONS)}")
    return cfg, ev, load


def load_sized(path, size: float, **kwargs):
    """The object rescaled so its bounding-box diagonal is `size` m."""
    params = inspect.signature(gj.load_object).parameters
    if "size" in params:
        kwargs = {k: v for k, v in kwargs.items() if k in params}
        return gj.load_object(path, size=size, **kwargs)
    probe = gj.load_object(path, scale=1.0)
    diag = float(np.linalg.norm(np.ptp(probe.mesh.vertices, axis=0)))
    return gj.load_object(path, scale=size / diag)


def _pct(x, q):
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else float("nan")


def _get(m, name, n):
    v = getattr(m, name, None)
    return np.full(n, np.nan) if v is None else np.asarray(v, np.float64)


def grasp_rows(obj_name, size, ablation, g, m) -> list[dict]:
    """One dict per grasp: its predicted-success score and features next to the rollout's
    verdict (to check, or fit, the score against MuJoCo)."""
    n = len(g)
    tips, start_fail = _get(m, "fingertips_in_contact", n), _get(m, "sim_start_fail", n)
    self_pen, sim_pen = _get(m, "self_penetration_mm", n), _get(m, "sim_penetration_mm", n)
    return [dict(object=obj_name, size=size, ablation=ablation, index=i,
                 success=bool(m.sim_success[i]), directions_held=float(m.sim_directions_held[i]),
                 tips_after_squeeze=float(tips[i]), start_fail=bool(start_fail[i]),
                 self_penetration_mm=float(self_pen[i]), sim_penetration_mm=float(sim_pen[i]),
                 epsilon=float(m.epsilon[i]), score=float(g.score[i]),
                 **{f"feature_{k}": float(v[i]) for k, v in (g.features or {}).items()})
            for i in range(n)]


def run(names, sizes, grasps, steps, ablation, base, jsonl=None, grasps_jsonl=None,
        candidates=1, screen="closing", rounds=screening.DEFAULT_ROUNDS,
        until_tier=screening.UNTIL_TIER, done=frozenset(), overlap=False,
        min_score=screening.MIN_SCORE) -> list[dict]:
    """Optimise, screen and evaluate every (object, size); return one row per pair.

    ``done``: (object, size, ablation) triples to skip (``--resume``). ``overlap``: evaluate
    pair k in a worker thread while pair k+1 is optimised (the rows, grasps and their order
    are the same; ``evaluate_s`` is then measured alongside the next pair's optimisation).
    """
    cfg, ev, load = ablation_settings(ablation, base)
    screen = "score" if ablation == "score_screen" else screen
    load = {**objects.object_kwargs(cfg.object), **load}
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    rows = []
    paths = [p for p in assets.bundled_paths() if not names or p.stem in names]
    pool = concurrent.futures.ThreadPoolExecutor(1) if overlap else None
    pending = None
    for path in paths:
        for size in sizes:
            if (path.stem, round(size, 6), ablation) in done:
                print(f"{path.stem:>10} {size:.2f}  already in the rows: skipped", flush=True)
                continue
            t0 = time.perf_counter()
            obj = load_sized(path, size, **load)
            t1 = time.perf_counter()
            if candidates > 1 and screen == "closing":  # as the sweep: every candidate, then
                g = gj.optimize(hand, obj, key=0, num_grasps=grasps * candidates, config=cfg)
                g = screening.screen_rounds(  # the best by their closing, rounds as the sweep
                    hand, obj, g, grasps, lambda r, obj=obj: gj.optimize(
                        hand, obj, key=jax.random.fold_in(jax.random.key(0), r),
                        num_grasps=grasps * candidates, config=cfg),
                    rounds=rounds, config=ev, until_tier=until_tier, min_score=min_score)
            else:
                g = gj.optimize(hand, obj, key=0, num_grasps=grasps, config=cfg,
                                candidates=candidates)
            t2 = time.perf_counter()
            if grasps_jsonl and "closing_factor" not in g.features:  # for score_check.py
                r = screening.closing_of(hand, obj, g, ev)
                g = dataclasses.replace(g, features={
                    **g.features, "closing_drift_cm": r.drift_cm,
                    "closing_rotation_deg": r.rotation_deg,
                    "closing_fingertips": r.fingertips_in_contact.astype(np.float64),
                    "closing_factor": screening.closing_factor(r)})
            finish = functools.partial(_evaluate_pair, hand, obj, g, ev, path.stem, size,
                                       ablation, (t1 - t0, t2 - t1), rows, jsonl, grasps_jsonl)
            if pool is None:
                finish()
            else:  # one pair in evaluation at a time, in order
                if pending is not None:
                    pending.result()
                pending = pool.submit(finish)
    if pending is not None:
        pending.result()
    if pool is not None:
        pool.shutdown()
    return rows


def _evaluate_pair(hand, obj, g, ev, name, size, ablation, times, rows, jsonl, grasps_jsonl):
    """Evaluate one pair's grasps, append its row to ``rows`` and to the JSONL files."""
    load_s, optimize_s = times
    t2 = time.perf_counter()
    m = gj.evaluate(hand, obj, g, config=ev)
    t3 = time.perf_counter()
    n = len(g)
    succ = np.asarray(m.sim_success, bool)
    # best first: the screen's order (depth targets, tiers, then score), else by score
    order = (screening.screened_order(g.score, g.features) if "screen_tier" in g.features
             else np.argsort(-np.asarray(g.score), kind="stable"))
    tips = _get(m, "fingertips_in_contact", n)
    disp = np.minimum(np.asarray(m.sim_displacement_cm_max, np.float64), SD_CAP_CM)
    rows.append(dict(
        object=name, size=size, ablation=ablation, n=n,
        success=float(np.mean(succ)), top5=float(np.mean(succ[order[:5]])),
        pen_p50=_pct(m.max_penetration_mm, 50), pen_p95=_pct(m.max_penetration_mm, 95),
        pen_mean=float(np.mean(m.max_penetration_mm)),
        simpen_p50=_pct(_get(m, "sim_penetration_mm", n), 50),
        simpen_p95=_pct(_get(m, "sim_penetration_mm", n), 95),
        selfpen_p50=_pct(_get(m, "self_penetration_mm", n), 50),
        selfpen_p95=_pct(_get(m, "self_penetration_mm", n), 95),
        tips3=float(np.mean(tips >= 3)) if np.all(np.isfinite(tips)) else float("nan"),
        start_fail=int(np.nansum(_get(m, "sim_start_fail", n))),
        CA=float(np.mean(m.contact_area_cm2)), IV=float(np.mean(m.penetration_volume_cm3)),
        eps=float(np.mean(m.epsilon)), vol=float(np.mean(m.volume)),
        SD_mean=float(np.mean(disp)), SD_median=float(np.median(disp)),
        score_mean=float(np.mean(g.score)),
        rounds=int(g.features["screen_rounds"][0]) if "screen_rounds" in g.features
        else 1,
        load_s=load_s, optimize_s=optimize_s, evaluate_s=t3 - t2,
    ))
    r = rows[-1]
    if grasps_jsonl:
        with open(grasps_jsonl, "a") as f:
            for row in grasp_rows(name, size, ablation, g, m):
                f.write(json.dumps(row, default=float) + "\n")
    if jsonl:  # one line per (object, size) as it finishes: a cut-off run keeps them
        with open(jsonl, "a") as f:
            f.write(json.dumps(r, default=float) + "\n")
    print(f"{r['object']:>10} {size:.2f}  success {r['success']:.2f}  top5 {r['top5']:.2f}"
          f"  pen p50/p95 {r['pen_p50']:.2f}/{r['pen_p95']:.2f} mm"
          f"  simpen {r['simpen_p50']:.2f}/{r['simpen_p95']:.2f}"
          f"  self {r['selfpen_p50']:.2f}/{r['selfpen_p95']:.2f}"
          f"  tips>=3 {r['tips3']:.2f}  start-fail {r['start_fail']}"
          f"  rounds {r['rounds']}"
          f"  ({r['optimize_s']:.1f}+{r['evaluate_s']:.1f} s)", flush=True)


def overall(rows: list[dict]) -> dict:
    """Pooled over (object, size) pairs: grasp-weighted success, mean of the per-pair
    percentiles, the worst pair."""
    w = np.array([r["n"] for r in rows], np.float64)
    out = {k: float(np.average([r[k] for r in rows], weights=w))
           for k in ("success", "top5", "pen_mean", "tips3", "CA", "IV", "eps", "vol",
                     "SD_mean", "SD_median")}
    for k in ("pen_p95", "simpen_p95", "selfpen_p95"):
        out[k] = float(np.nanmax([r[k] for r in rows]))
    out["worst_pair"] = min(rows, key=lambda r: r["success"])["object"]
    out["worst_success"] = float(min(r["success"] for r in rows))
    out["start_fail"] = int(sum(r["start_fail"] for r in rows))
    out["pairs"] = len(rows)
    out["CA/IV"] = out["CA"] / out["IV"] if out["IV"] > 0 else float("inf")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="0.16", help="bounding-box diagonals, m, comma-separated")
    ap.add_argument("--grasps", type=int, default=8)
    ap.add_argument("--candidates", type=int, default=1,
                    help="optimise this many times --grasps and keep the best by score")
    ap.add_argument("--screen", default="closing", choices=("closing", "score"),
                    help="with --candidates > 1, keep the best by the closing screen (passing "
                         "first, then score x closing factor) "
                         "(graspd_jax.screen, the sweep's default) or by the score alone")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=screening.DEFAULT_ROUNDS,
                    help="with --screen closing: rounds of candidates at most while fewer "
                         "than --grasps are in --until-tier (the sweep's --rounds)")
    ap.add_argument("--until-tier", type=int, default=screening.UNTIL_TIER, choices=(0, 1),
                    help="with --screen closing: the rounds go on until --grasps candidates "
                         "are in this tier or better (0: passing with >= 3 fingertips and no "
                         "self-penetration; 1: passing)")
    ap.add_argument("--min-score", type=float, default=screening.MIN_SCORE,
                    help="with --screen closing: a grasp of --until-tier counts towards "
                         "--grasps from this score x closing factor (0: every one; the "
                         "sweep's --min-score)")
    ap.add_argument("--objects", default="", help="comma-separated bundled object names")
    ap.add_argument("--preset", default="graspd")
    ap.add_argument("--ablations", default="none", help="comma-separated, or 'all'")
    ap.add_argument("--set", default="{}", help='settings over the preset, JSON of Config '
                    'sections, e.g. \'{"execution": {"squeeze_force": 30}}\'')
    ap.add_argument("--json", default=None)
    ap.add_argument("--jsonl", default=None, help="append each (object, size) row here")
    ap.add_argument("--grasps-jsonl", default=None,
                    help="append one row per grasp here (score, features, verdict)")
    ap.add_argument("--resume", action="store_true",
                    help="skip the (object, size, ablation) rows already in --jsonl")
    ap.add_argument("--overlap", action="store_true",
                    help="evaluate each pair (MuJoCo C, CPU threads) while the next is "
                         "optimised (same rows; for an accelerator)")
    ap.add_argument("--deterministic", action=argparse.BooleanOptionalAction, default=True,
                    help="the sweep's: XLA flags for same-seed, same-grasps runs on a GPU "
                         "(graspd_jax.determinism; slower optimiser there)")
    a = ap.parse_args()
    if a.deterministic:  # before the first computation: XLA reads its flags once
        determinism.deterministic_gpu()
    done = frozenset()
    if a.resume and a.jsonl and os.path.exists(a.jsonl):
        with open(a.jsonl) as f:
            earlier = [json.loads(line) for line in f if line.strip()]
        done = frozenset((r["object"], round(r["size"], 6), r["ablation"]) for r in earlier)
    sizes = [float(s) for s in a.sizes.split(",") if s]
    names = [s for s in a.objects.split(",") if s]
    ablations = ABLATIONS if a.ablations == "all" else tuple(a.ablations.split(","))
    base = Config.preset_named(a.preset).replace(optim={"steps": a.steps})
    base = base.replace(**json.loads(a.set))
    print(f"jax {jax.__version__} {jax.devices()[0].device_kind}; {platform.node()}; preset "
          f"{a.preset}; {a.grasps} grasps x {a.steps} steps; sizes {sizes}", flush=True)
    print(f"XLA_FLAGS {os.environ.get('XLA_FLAGS', '')!r}", flush=True)
    result = {"settings": vars(a), "devices": str(jax.devices()), "runs": {}}
    for ab in ablations:
        print(f"--- ablation: {ab}", flush=True)
        rows = run(names, sizes, a.grasps, a.steps, ab, base, a.jsonl, a.grasps_jsonl,
                   a.candidates, a.screen, a.rounds, a.until_tier, done, a.overlap,
                   a.min_score)
        if not rows:
            print(f"nothing left to run for [{ab}]", flush=True)
            continue
        o = overall(rows)
        result["runs"][ab] = {"rows": rows, "overall": o}
        print(f"overall [{ab}] pairs {o['pairs']}  success {o['success']:.3f}  top5 "
              f"{o['top5']:.3f}  worst {o['worst_pair']} {o['worst_success']:.2f}  pen mean "
              f"{o['pen_mean']:.2f} p95(max pair) {o['pen_p95']:.2f} mm  simpen p95 "
              f"{o['simpen_p95']:.2f}  self p95 {o['selfpen_p95']:.2f}  tips>=3 "
              f"{o['tips3']:.2f}  start-fail {o['start_fail']}", flush=True)
        print(f"Grasp'D table [{ab}]: CA {o['CA']:.2f} cm2  IV {o['IV']:.3f} cm3  CA/IV "
              f"{o['CA/IV']:.1f}  eps {o['eps']:.4f}  Vol {o['vol']:.4f}  SD mean "
              f"{o['SD_mean']:.2f} / median {o['SD_median']:.2f} cm (failed capped at "
              f"{SD_CAP_CM} cm)", flush=True)
    if len(ablations) > 1:
        print("\nablation        success  top5  pen_mean  simpen_p95  self_p95  tips>=3  "
              "start_fail")
        for ab, r in result["runs"].items():
            o = r["overall"]
            print(f"{ab:<15} {o['success']:7.3f} {o['top5']:5.2f} {o['pen_mean']:9.2f} "
                  f"{o['simpen_p95']:11.2f} {o['selfpen_p95']:9.2f} {o['tips3']:8.2f} "
                  f"{o['start_fail']:11d}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1, default=float)


if __name__ == "__main__":
    main()
