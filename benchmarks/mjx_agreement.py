"""MJX rollouts against MuJoCo C (the reference) on the same optimised grasps.

    python benchmarks/mjx_agreement.py --objects sphere,box,mug --sizes 0.16 --grasps 4 \\
        --steps 100 --out mjx_cpu.json                                     # CPU, small
    python benchmarks/mjx_agreement.py --objects all --sizes 0.12,0.16,0.2,0.24 --grasps 32 \\
        --out mjx_gpu.json                                                 # GPU, >= 1000

For every (object, size) — the bundled object rescaled so its bounding-box diagonal is the
size — grasps are optimised (seed 0, default settings, ``--steps`` optimiser steps, best of
``--candidates``) and the protocol's rollouts run twice on the same start states and targets:
MuJoCo C (``EvalConfig(simulator="mujoco")``, all cores) and MJX (``simulator="mjx"``, JAX's
default device, all (grasp, direction) rollouts of the object in one compiled call, or
``--mjx-batch`` grasps per call). Printed: the confusion table of the success flags (C rows,
MJX columns), the agreement, the grasps where they disagree, the per-direction agreement of the
held flags and |displacement difference| per direction (mean / p95 / max over grasps), and
rollouts/s of each simulator (MJX with and without its first call's compilation: with
``--warm`` every object's MJX rollouts run twice and the second is timed). ``--quick`` uses
a short schedule (phases of 0.08 / 0.2 s, 0.4 s of pull) for a smoke test. The JSON (``--out``)
has every grasp's flags and displacements and the totals.

The two simulators can run on different machines, on the same grasps:

    python benchmarks/mjx_agreement.py --objects all --sizes 0.12,0.16,0.2,0.24 --size-cycle \
        --grasps 80 --grasps-file g.npz --simulators mujoco --out c.json   # CPU: optimise + C
    python benchmarks/mjx_agreement.py ... --grasps-file g.npz --simulators mjx --out x.json
    python benchmarks/mjx_agreement.py --merge c.json x.json --out agreement.json

``--grasps-file`` holds every (object, size)'s grasps (written when missing, read when
present: no optimisation then); ``--size-cycle`` gives each object one size, in turn, instead of
every size; ``--merge`` joins a MuJoCo-only and an MJX-only run grasp by grasp and prints the
report.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from types import SimpleNamespace

import jax
import numpy as np
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, core, simulate

DIRS = ("+x", "-x", "+y", "-y", "+z", "-z")


def _grasps(hand, obj, n, steps, candidates, seed):
    cfg = Config().replace(optim={"steps": steps})
    return gj.optimize(hand, obj, key=jax.random.key(seed), num_grasps=n, config=cfg,
                       candidates=candidates)


POSE_FIELDS = ("pos", "quat", "pre_pos", "pre_quat", "pre", "gra", "squ")


def _load_poses(path: str) -> dict:
    """{(object, size): {field: array}} from a ``--grasps-file``."""
    out = {}
    with np.load(path) as z:
        for key in z.files:
            pair, field = key.rsplit("/", 1)
            name, size = pair.rsplit("@", 1)
            out.setdefault((name, round(float(size), 4)), {})[field] = z[key]
    return out


def _save_poses(path: str, poses: dict) -> None:
    arrays = {f"{name}@{size:.4f}/{k}": v for (name, size), d in poses.items()
              for k, v in d.items()}
    tmp = f"{path}.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="sphere,box,mug",
                    help="comma-separated bundled object names, or 'all'")
    ap.add_argument("--sizes", default="0.16", help="comma-separated bounding-box diagonals, m")
    ap.add_argument("--grasps", type=int, default=4, help="grasps per (object, size)")
    ap.add_argument("--candidates", type=int, default=1, help="optimise K x grasps, keep best")
    ap.add_argument("--steps", type=int, default=400, help="optimiser steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mjx-batch", type=int, default=None,
                    help="EvalConfig.mjx_batch: rollouts per MJX call (default: 6 a grasp, GPU)")
    ap.add_argument("--float64", action="store_true", help="MJX in float64")
    ap.add_argument("--ls-iterations", type=int, default=None, metavar="N",
                    help="EvalConfig.mjx_ls_iterations (default: its default; 0: the model's)")
    ap.add_argument("--hull-vertices", type=int, default=None,
                    help="EvalConfig.mjx_hull_vertices (default: its default)")
    ap.add_argument("--self-margin", default=None, metavar="M|none|off",
                    help="EvalConfig.mjx_self_margin_m (m; 'none': every hand-hand pair; "
                         "'off': no hand-hand pair, mjx_hand_hand=False)")
    ap.add_argument("--quick", action="store_true", help="short protocol (smoke test)")
    ap.add_argument("--warm", action="store_true",
                    help="run MJX twice per object and time the second (no compilation)")
    ap.add_argument("--out", default="mjx_agreement.json", help="JSON output")
    ap.add_argument("--size-cycle", action="store_true",
                    help="each object at one size, the sizes in turn (not every size)")
    ap.add_argument("--grasp-offset", type=int, default=0, metavar="K",
                    help="with --grasps-file: simulate its grasps K .. K + --grasps - 1 (an "
                         "object split over calls; --merge joins them by grasp index)")
    ap.add_argument("--grasps-file", default=None, metavar="NPZ",
                    help="grasps per (object, size): read when present, else written")
    ap.add_argument("--simulators", default="mujoco,mjx",
                    help="'mujoco,mjx' (compare), 'mujoco' or 'mjx' (one; join with --merge)")
    ap.add_argument("--merge", nargs="+", metavar="JSON", default=None,
                    help="join runs on the same grasps (e.g. MuJoCo-only and MJX-only) "
                         "and report")
    a = ap.parse_args()

    if a.merge:
        report(*_merge(a.merge), a.out, vars(a))
        return
    paths = {p.stem: p for p in assets.bundled_paths()}
    names = sorted(paths) if a.objects == "all" else a.objects.split(",")
    sizes = [float(s) for s in a.sizes.split(",")]
    pairs = ([(n, sizes[i % len(sizes)]) for i, n in enumerate(names)] if a.size_cycle
             else [(n, s) for n in names for s in sizes])
    sims = a.simulators.split(",")
    base = EvalConfig()
    if a.quick:
        base = dataclasses.replace(base, grasp_time_s=0.08, squeeze_time_s=0.2,
                                   force_time_s=0.4)
    extra = {} if a.hull_vertices is None else {"mjx_hull_vertices": a.hull_vertices}
    if a.ls_iterations is not None:
        extra["mjx_ls_iterations"] = a.ls_iterations or None
    if a.self_margin == "none":
        extra["mjx_self_margin_m"] = None
    elif a.self_margin == "off":
        extra["mjx_hand_hand"] = False
    elif a.self_margin is not None:
        extra["mjx_self_margin_m"] = float(a.self_margin)
    configs = {"mujoco": base,
               "mjx": dataclasses.replace(base, simulator="mjx", mjx_batch=a.mjx_batch,
                                          mjx_float64=a.float64, **extra)}
    cfg = Config()
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    saved = _load_poses(a.grasps_file) if a.grasps_file and os.path.exists(a.grasps_file) else {}
    print(f"devices: {jax.devices()}  protocol: {'quick' if a.quick else 'full'}  "
          f"simulators: {sims}  grasps: {'from ' + a.grasps_file if saved else 'optimised'}")
    rows, per_object = [], []
    tot = dict(c_s=0.0, x_s=0.0, x_warm_s=0.0, x_compile_s=0.0, rollouts=0, warm_rollouts=0,
               protocol="quick" if a.quick else "full",
               mjx_config={k: getattr(configs["mjx"], k) for k in (
                   "mjx_hull_vertices", "mjx_cylinder_sides", "mjx_batch", "mjx_float64",
                   "mjx_self_margin_m", "mjx_hand_hand", "mjx_ls_iterations")})
    for name, size in pairs:
        obj = load_sized(paths[name], size, **objects.object_kwargs(cfg.object))
        opt_s = 0.0
        key = (name, round(size, 4))
        if key in saved:
            p = {k: v[a.grasp_offset: a.grasp_offset + a.grasps] for k, v in saved[key].items()}
        else:
            t0 = time.perf_counter()
            g = _grasps(hand, obj, a.grasps, a.steps, a.candidates, a.seed)
            opt_s = time.perf_counter() - t0
            _, pos, quat, pre_pos, pre_quat, (pre, gra, squ) = core.internal_poses(
                g, hand, obj.mesh.offset)
            p = dict(zip(POSE_FIELDS, (pos, quat, pre_pos, pre_quat, pre, gra, squ),
                         strict=True))
            if a.grasps_file:
                saved[key] = p
                _save_poses(a.grasps_file, saved)
        scene = simulate.build_scene(hand.path, hand.joint_names, obj.collision_parts,
                                     obj.mesh.vertices, obj.mesh.faces,
                                     obj.mesh.watertight, configs["mjx"],
                                     fingertip_bodies=core.fingertip_names(hand))

        def run(config, scene=scene, p=p):
            return simulate.simulate(scene, p["pos"], p["quat"], p["pre"], p["gra"], p["squ"],
                                     config=config, pregrasp_wrist_pos=p["pre_pos"],
                                     pregrasp_wrist_quat=p["pre_quat"])

        n = len(p["pos"])
        print(f"{name} {size:.2f}: {n} grasps (optimised in {opt_s:.1f} s); "
              f"{len(obj.collision_parts)} collision parts", flush=True)
        res, secs, warm_s = {}, {}, None
        for sim in sims:
            res[sim], secs[sim] = _timed(lambda sim=sim: run(configs[sim]))
            print(f"  {sim}: {secs[sim]:.1f} s, {int(res[sim].success.sum())} held", flush=True)
        if a.warm and "mjx" in sims:
            x2, warm_s = _timed(lambda: run(configs["mjx"]))
            assert np.array_equal(x2.success, res["mjx"].success)
        tot["c_s"] += secs.get("mujoco", 0.0)
        tot["x_s"] += secs.get("mjx", 0.0)
        tot["rollouts"] += 6 * n
        if warm_s is not None:
            tot["x_warm_s"] += warm_s
            tot["warm_rollouts"] += 6 * n
            tot["x_compile_s"] += max(0.0, secs["mjx"] - warm_s)
        entry = dict(object=name, size=size, grasps=n, optimize_s=opt_s,
                     mujoco_s=secs.get("mujoco"), mjx_s=secs.get("mjx"), mjx_warm_s=warm_s,
                     collision_parts=len(obj.collision_parts))
        if len(res) == 2:
            entry.update(simulate.agreement(res["mjx"], res["mujoco"]))
        per_object.append(entry)
        for i in range(n):
            row = dict(object=name, size=size, grasp=i + (a.grasp_offset if key in saved else 0))
            for sim, r in res.items():
                row.update({f"{sim}_success": bool(r.success[i]),
                            f"{sim}_start_fail": bool(r.start_fail[i]),
                            f"{sim}_held": r.held[i].tolist(),
                            f"{sim}_displacement_cm": np.round(r.displacement_cm[i], 4).tolist(),
                            f"{sim}_rotation_deg": np.round(r.rotation_deg[i], 3).tolist()})
            rows.append(row)
        _dump(a.out, dict(simulators=sims, totals=tot, command=vars(a)), per_object, rows)
    if len(sims) < 2:
        print(f"wrote {a.out} ({len(rows)} grasps, {sims[0]} only)")
        return
    report(rows, per_object, tot, a.warm, a.out, vars(a))


def _dump(out: str, summary: dict, per_object: list, rows: list) -> None:
    """Write the run so far (atomically: a killed run leaves every finished object)."""
    tmp = f"{out}.tmp"
    with open(tmp, "w") as f:
        json.dump(dict(summary=summary, objects=per_object, grasps=rows), f, indent=1)
    os.replace(tmp, out)


_SUMMED = ("grasps", "mujoco_s", "mjx_s", "mjx_warm_s")  # per-run figures `_merge` adds up


def _merge(paths: list[str]):
    """Rows of runs on the same grasps (a MuJoCo-only and an MJX-only run, or one run cut
    short), joined grasp by grasp."""
    runs = [json.load(open(p)) for p in paths]
    by_key = {}
    for run in runs:
        for r in run["grasps"]:
            by_key.setdefault((r["object"], round(r["size"], 4), r["grasp"]), {}).update(r)
    rows = [r for r in by_key.values() if "mujoco_success" in r and "mjx_success" in r]
    if not rows:
        raise SystemExit(f"{', '.join(paths)}: no grasp has both simulators' results")
    tot = dict(c_s=0.0, x_s=0.0, x_warm_s=0.0, x_compile_s=0.0, rollouts=0, warm_rollouts=0)
    both = {(r["object"], round(r["size"], 4)) for r in rows}
    objs = {}
    for run in runs:  # per (object, size) with both results: the times of its own runs, summed
        for o in run["objects"]:  # over the runs an object was split into (--grasp-offset)
            key = (o["object"], round(o["size"], 4))
            if key not in both:
                continue
            m = objs.setdefault(key, dict(object=o["object"], size=o["size"], grasps=0))
            m.update({k: v for k, v in o.items() if v is not None and k not in _SUMMED})
            for sim in ("mujoco", "mjx"):
                if o.get(f"{sim}_s") is None:
                    continue
                m[f"{sim}_s"] = m.get(f"{sim}_s", 0.0) + o[f"{sim}_s"]
                m[f"{sim}_grasps"] = m.get(f"{sim}_grasps", 0) + o["grasps"]
                m["grasps"] = max(m["grasps"], m[f"{sim}_grasps"])
            if o.get("mjx_warm_s") and o.get("mjx_s") is not None:  # one run's compile apart
                m["mjx_warm_s"] = m.get("mjx_warm_s", 0.0) + o["mjx_warm_s"]
                m["mjx_warm_grasps"] = m.get("mjx_warm_grasps", 0) + o["grasps"]
                m["mjx_compile_s"] = (m.get("mjx_compile_s", 0.0)
                                      + max(0.0, o["mjx_s"] - o["mjx_warm_s"]))
        t = run["summary"].get("totals", {})
        tot.setdefault("protocol", t.get("protocol"))
        if "mjx" in run["summary"].get("simulators", []):
            tot["mjx_config"] = t.get("mjx_config")
    for o in objs.values():
        tot["c_s"] += o.get("mujoco_s") or 0.0
        tot["x_s"] += o.get("mjx_s") or 0.0
        if o.get("mjx_warm_s"):
            tot["x_warm_s"] += o["mjx_warm_s"]
            tot["warm_rollouts"] += 6 * o["mjx_warm_grasps"]
            tot["x_compile_s"] += o["mjx_compile_s"]
    tot["rollouts"] = 6 * len(rows)
    per_object = list(objs.values())
    warm = tot["warm_rollouts"] > 0
    return rows, per_object, tot, warm


def per_pair(rows: list, per_object: list) -> list[dict]:
    """Per (object, size): grasps, held by each simulator, one-sided verdicts, agreement,
    kappa and the MJX seconds (compilation included)."""
    secs = {(o["object"], round(o["size"], 4)): o.get("mjx_s") for o in per_object}
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["object"], round(r["size"], 4)), []).append(r)
    out = []
    for (name, size), rs in groups.items():
        a = simulate.agreement(_verdicts(rs, "mjx"), _verdicts(rs, "mujoco"))
        out.append(dict(object=name, size=size, grasps=a["grasps"],
                        c_held=a["both_success"] + a["reference_only"],
                        mjx_held=a["both_success"] + a["test_only"], c_only=a["reference_only"],
                        mjx_only=a["test_only"], agreement=a["success_agreement"],
                        kappa=a["kappa"], mjx_s=secs.get((name, round(size, 4)))))
    return out


def _verdicts(rows: list, sim: str) -> SimpleNamespace:
    """One simulator's verdicts of the merged rows, shaped as the ``SimResult`` fields that
    :func:`simulate.agreement` reads."""
    return SimpleNamespace(success=np.array([r[f"{sim}_success"] for r in rows], bool),
                           held=np.array([r[f"{sim}_held"] for r in rows], bool),
                           displacement_cm=np.array([r[f"{sim}_displacement_cm"] for r in rows],
                                                    float))


def report(rows, per_object, tot, warm, out, command) -> None:
    """Print the confusion table, the disagreements and the per-direction figures; write
    every grasp's flags and the totals to ``out``."""
    cs = np.array([r["mujoco_success"] for r in rows], bool)
    xs = np.array([r["mjx_success"] for r in rows], bool)
    ch = np.array([r["mujoco_held"] for r in rows], bool).reshape(-1, 6)
    xh = np.array([r["mjx_held"] for r in rows], bool).reshape(-1, 6)
    cd = np.array([r["mujoco_displacement_cm"] for r in rows]).reshape(-1, 6)
    xd = np.array([r["mjx_displacement_cm"] for r in rows]).reshape(-1, 6)
    n = len(rows)
    confusion = {"C held, MJX held": int(np.sum(cs & xs)), "C held, MJX failed":
                 int(np.sum(cs & ~xs)), "C failed, MJX held": int(np.sum(~cs & xs)),
                 "C failed, MJX failed": int(np.sum(~cs & ~xs))}
    diff = np.abs(xd - cd)
    # failed directions record where the object was at the failing check: compare the
    # displacement where both held (the quantity that decides the verdict near threshold)
    both = ch & xh
    per_dir = []
    for k, d in enumerate(DIRS):
        v, w = diff[:, k], diff[both[:, k], k]
        per_dir.append(dict(direction=d, held_agreement=float(np.mean(ch[:, k] == xh[:, k]))
                            if n else None,
                            diff_cm_mean=float(v.mean()) if n else None,
                            diff_cm_p95=float(np.percentile(v, 95)) if n else None,
                            diff_cm_max=float(v.max()) if n else None,
                            both_held=int(both[:, k].sum()),
                            diff_cm_mean_both_held=float(w.mean()) if len(w) else None,
                            diff_cm_max_both_held=float(w.max()) if len(w) else None))
    summary = dict(
        grasps=n, objects=len(per_object), agreement=float(np.mean(cs == xs)) if n else None,
        kappa=simulate.cohen_kappa(cs, xs),
        confusion=confusion, mujoco_success=int(cs.sum()), mjx_success=int(xs.sum()),
        disagree=[{k: r[k] for k in ("object", "size", "grasp", "mujoco_success",
                                     "mjx_success", "mujoco_held", "mjx_held")}
                  for r in rows if r["mujoco_success"] != r["mjx_success"]],
        per_direction=per_dir,
        mujoco_rollouts_per_s=tot["rollouts"] / tot["c_s"] if tot["c_s"] else None,
        mjx_rollouts_per_s_incl_compile=tot["rollouts"] / tot["x_s"] if tot["x_s"] else None,
        mjx_rollouts_per_s_warm=(tot["warm_rollouts"] / tot["x_warm_s"]
                                 if tot["x_warm_s"] else None),
        mjx_compile_s_total=tot["x_compile_s"] if warm else None,
        mujoco_s=tot["c_s"], mjx_s=tot["x_s"], devices=[str(d) for d in jax.devices()],
        protocol=tot.get("protocol"), mjx_config=tot.get("mjx_config"), command=command)
    table = per_pair(rows, per_object)
    summary["per_object"] = table
    print("\nobject, size   grasps  C held  MJX held  C only  MJX only  agree   kappa  MJX s")
    for t in table:
        kap = "-" if t["kappa"] is None else f"{t['kappa']:.2f}"
        mjx_s = "-" if t["mjx_s"] is None else f"{t['mjx_s']:.1f}"
        print(f"{t['object']:>9} {100 * t['size']:3.0f} cm {t['grasps']:>6} {t['c_held']:>7} "
              f"{t['mjx_held']:>9} {t['c_only']:>7} {t['mjx_only']:>9} "
              f"{100 * t['agreement']:5.1f} %  {kap:>5}  {mjx_s:>6}")
    print(f"\nsuccess flags, {n} grasps on {len(per_object)} (object, size):")
    print(f"{'':>12} {'MJX held':>9} {'MJX failed':>11}")
    print(f"{'C held':>12} {confusion['C held, MJX held']:>9} "
          f"{confusion['C held, MJX failed']:>11}")
    print(f"{'C failed':>12} {confusion['C failed, MJX held']:>9} "
          f"{confusion['C failed, MJX failed']:>11}")
    if n:
        print(f"agreement {100 * summary['agreement']:.1f} % (C held {int(cs.sum())}, MJX held "
              f"{int(xs.sum())})")
    for r in summary["disagree"]:
        print(f"  disagree: {r['object']} {r['size']:.2f} grasp {r['grasp']}: C held "
              f"{''.join('1' if h else '0' for h in r['mujoco_held'])}, MJX held "
              f"{''.join('1' if h else '0' for h in r['mjx_held'])} (+x -x +y -y +z -z)")
    print("direction  held-agree  |dd| mean / p95 / max cm   (both held: n, mean / max)")
    for p in per_dir:
        if n:
            both_s = (f"{p['both_held']}, {p['diff_cm_mean_both_held']:.3f} / "
                      f"{p['diff_cm_max_both_held']:.3f}" if p["both_held"] else "0")
            print(f"{p['direction']:>9}  {100 * p['held_agreement']:9.1f} %  "
                  f"{p['diff_cm_mean']:.3f} / {p['diff_cm_p95']:.3f} / {p['diff_cm_max']:.3f}"
                  f"   ({both_s})")
    def fmt(v):
        return "-" if v is None else f"{v:.2f}"

    print(f"rollouts/s: MuJoCo C {fmt(summary['mujoco_rollouts_per_s'])}, MJX "
          f"{fmt(summary['mjx_rollouts_per_s_incl_compile'])} incl. compilation, "
          f"{fmt(summary['mjx_rollouts_per_s_warm'])} warm")
    with open(out, "w") as f:
        json.dump(dict(summary=summary, objects=per_object, grasps=rows), f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
