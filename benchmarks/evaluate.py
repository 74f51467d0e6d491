"""Evaluation throughput: analytic metrics and MuJoCo rollouts apart, and rollout scaling with
the number of worker threads / processes.

    python benchmarks/evaluate.py [--grasps 32] [--objects sphere mug] [--workers 1 2 4]
    python benchmarks/evaluate.py --save-rollouts DIR   # also write the rollout inputs
    python benchmarks/evaluate.py --rollouts-from DIR   # rollouts only (imports no JAX)

Grasps are palm-on-surface poses (palm centre 0-10 mm off a random surface sample, palm normal
against the surface normal, random roll, fingers 0-60 % closed), so contacts, penetration and
rollouts are realistic for an optimiser's output. Prints one table per part.
"""

from __future__ import annotations

import argparse
import os
import time
from functools import partial
from types import SimpleNamespace

import mujoco
import numpy as np

from graspd_jax.evaluate import EvalConfig, simulate


def palm_grasps(hand, obj, n: int, seed: int = 0):
    """n palm-on-surface grasps in the input mesh frame (see module docstring)."""
    rng = np.random.default_rng(seed)
    surf = np.asarray(obj.sdf.surface, np.float64)
    nrm = np.asarray(obj.sdf.surface_normals, np.float64)
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)
    q_open = np.asarray(hand.open_joints, np.float64)
    palm_center = np.asarray(hand.palm_center_local, np.float64)
    pos, quat, joints = [], [], []
    for _ in range(n):
        k = rng.integers(len(surf))
        y = nrm[k] / np.linalg.norm(nrm[k])  # palm faces root -y, so root +y = outward normal
        x = np.cross(y, rng.normal(size=3))
        x /= np.linalg.norm(x)
        rot = np.stack([x, y, np.cross(x, y)], axis=1)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, rot.ravel())
        palm = surf[k] + y * rng.uniform(0.0, 0.01)
        pos.append(palm - rot @ palm_center + obj.mesh.offset)
        quat.append(q)
        joints.append(q_open + rng.uniform(0.0, 0.6, len(lo)) * (hi - q_open))
    joints = np.array(joints) @ (hand.coupling @ np.linalg.pinv(hand.coupling)).T  # coupled
    pre = np.tile(q_open, (n, 1))
    return SimpleNamespace(wrist_pos=np.array(pos), wrist_quat=np.array(quat), joints=joints,
                           pregrasp_joints=pre, squeeze_joints=np.clip(2 * joints - pre, lo, hi),
                           joint_names=hand.joint_names)


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def analytic(args) -> dict:
    """Times the analytic metrics per object; returns the rollout inputs per object."""
    from graspd_jax.assets import bundled_paths
    from graspd_jax.evaluate import decompose, evaluate
    from graspd_jax.hand import load_hand
    from graspd_jax.objects import load_object

    hand = load_hand()
    paths = {p.stem: p for p in bundled_paths()}
    print("\n== analytic metrics (CA, IV, max penetration, epsilon, Vol) ==")
    print(f"{'object':10s} {'interior pts':>12s} {'first call s':>12s} {'warm s':>8s} "
          f"{'grasps/s':>9s}")
    inputs = {}
    for name in args.objects:
        obj = load_object(paths[name])
        g = palm_grasps(hand, obj, args.grasps)
        cfg = EvalConfig(simulate=False)
        _, first = _timed(partial(evaluate, hand, obj, g, config=cfg))
        m, warm = _timed(partial(evaluate, hand, obj, g, config=cfg))
        print(f"{name:10s} {m.thresholds['interior_points']:12d} {first:12.2f} {warm:8.2f} "
              f"{args.grasps / warm:9.1f}")
        parts, t_dec = _timed(partial(decompose.collision_parts, obj.mesh, EvalConfig()))
        inputs[name] = dict(
            hand_path=np.array(hand.path), joint_names=np.array(hand.joint_names),
            parts=np.concatenate(parts), splits=np.cumsum([len(p) for p in parts])[:-1],
            vertices=obj.mesh.vertices, faces=obj.mesh.faces,
            watertight=np.array(obj.mesh.watertight), decompose_s=np.array(t_dec),
            wrist_pos=g.wrist_pos - obj.mesh.offset, wrist_quat=g.wrist_quat,
            pregrasp=g.pregrasp_joints, grasp=g.joints, squeeze=g.squeeze_joints,
            penetration_mm=m.max_penetration_mm)
    return inputs


def rollouts(inputs: dict, args) -> None:
    """Times the rollouts per object, backend and worker count."""
    print("\n== MuJoCo rollouts (6 directions x (0.8 s close + 2 s force), dt 2 ms) ==")
    print(f"{'object':10s} {'parts':>5s} {'decomp s':>8s} {'backend':>8s} {'workers':>7s} "
          f"{'s':>7s} {'grasps/s':>9s} {'success':>8s}")
    for name, d in inputs.items():
        parts = np.split(d["parts"], d["splits"])
        hand_path = str(d["hand_path"])
        if not os.path.exists(hand_path):  # inputs written on another machine
            from graspd_jax.hand import DEFAULT_HAND_PATH

            hand_path = str(DEFAULT_HAND_PATH)
        scene = simulate.build_scene(hand_path, tuple(d["joint_names"].tolist()), parts,
                                     d["vertices"], d["faces"], bool(d["watertight"]),
                                     EvalConfig())
        run = partial(simulate.simulate, scene, d["wrist_pos"], d["wrist_quat"], d["pregrasp"],
                      d["grasp"], d["squeeze"], penetration_mm=d["penetration_mm"])
        n = len(d["wrist_pos"])
        for backend in args.backends:
            for w in args.workers:
                r, t = _timed(partial(run, config=EvalConfig(backend=backend, num_workers=w)))
                print(f"{name:10s} {len(parts):5d} {float(d['decompose_s']):8.2f} "
                      f"{backend:>8s} {w:7d} {t:7.2f} {n / t:9.2f} {r.success.mean():8.2f}",
                      flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=32)
    ap.add_argument("--objects", nargs="+", default=["sphere", "mug"])
    cores = os.cpu_count() or 1
    default_workers = sorted({1, *[w for w in (2, 4, 8, 16, 32) if w <= cores], cores})
    ap.add_argument("--workers", type=int, nargs="+", default=default_workers)
    ap.add_argument("--backends", nargs="+", default=["rollout", "process"])
    ap.add_argument("--save-rollouts", help="write the rollout inputs (npz per object) here")
    ap.add_argument("--rollouts-from", help="skip the analytic part; read rollout inputs here")
    args = ap.parse_args()
    print(f"cpu cores: {cores}; mujoco {mujoco.__version__}")
    if args.rollouts_from:
        inputs = {}
        for f in sorted(os.listdir(args.rollouts_from)):
            if f.endswith(".npz"):
                with np.load(os.path.join(args.rollouts_from, f)) as z:
                    inputs[f[:-4]] = {k: z[k] for k in z.files}
    else:
        print(f"grasps per object: {args.grasps}")
        inputs = analytic(args)
        if args.save_rollouts:
            os.makedirs(args.save_rollouts, exist_ok=True)
            for name, d in inputs.items():
                np.savez(os.path.join(args.save_rollouts, f"{name}.npz"), **d)
    rollouts(inputs, args)


if __name__ == "__main__":
    main()
