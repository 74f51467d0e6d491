"""Which faces of a box the fingertips touch, and whether the grasp held (MuJoCo C).

    python benchmarks/box_faces.py --grasps-file benchmarks/results/agree29_grasps.npz \\
        --verdicts benchmarks/results/agree29_mujoco_cpu.json --size 0.16
    python benchmarks/box_faces.py --size 0.16 --grasps 48 --steps 400 \\
        --set '{"init": {"roll": "narrow"}}'           # optimise and simulate here

For every grasp, each fingertip link's sample closest to the box (the bundled box, rescaled
to `--size`, its faces read from the mesh's bounds) is a contact when it lies within 4 mm of
the surface; its face is the box axis (and sign) it is nearest. The grasp is then one of: the
thumb opposes a finger (a finger on the thumb's opposite face), the thumb on an adjacent
face (a quarter turn from every finger's face: with friction 0.6 no internal force exists),
the thumb on a finger's face, or no thumb contact. Prints held / grasps for each kind.
"""

from __future__ import annotations

import argparse
import collections
import json

import jax
import jax.numpy as jnp
import numpy as np
from mjx_agreement import _load_poses
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, execution, objects
from graspd_jax import hand as hand_lib
from graspd_jax.config import Config
from graspd_jax.evaluate import core

CONTACT_M = 0.004


def kind_of(hand, centre, half, pos, quat, joints) -> str:
    """The grasp's kind (see the module docstring); pos, quat, joints internal frame."""
    tips, thumb = execution.fingertip_links(hand)
    q = hand_lib.qpos_from(jnp.asarray(pos), jnp.asarray(quat), jnp.asarray(joints))
    pts = np.asarray(hand_lib.surface_points(hand, q)[0]) - centre
    link = np.asarray(hand.point_link)
    thumb_face, finger_faces = None, set()
    for i, t in enumerate(tips):
        p = pts[link == t]
        dist = np.max(np.abs(p) - half, axis=1)  # the box's distance outside, exact off edges
        j = int(np.argmin(dist))
        if dist[j] > CONTACT_M:
            continue
        ax = int(np.argmax(np.abs(p[j]) / half))
        face = (ax, bool(p[j][ax] > 0))
        if i == thumb:
            thumb_face = face
        else:
            finger_faces.add(face)
    if thumb_face is None:
        return "no thumb contact"
    if (thumb_face[0], not thumb_face[1]) in finger_faces:
        return "thumb opposes a finger"
    if thumb_face in finger_faces:
        return "thumb on a finger's face"
    return "thumb on an adjacent face"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=float, default=0.16, help="bounding-box diagonal, m")
    ap.add_argument("--grasps-file", default=None, help="mjx_agreement.py --grasps-file NPZ")
    ap.add_argument("--verdicts", default=None, help="mjx_agreement.py JSON (mujoco_success)")
    ap.add_argument("--grasps", type=int, default=48)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", default="{}", help="Config sections as JSON, over the defaults")
    a = ap.parse_args()
    cfg = Config().replace(**json.loads(a.set)).replace(optim={"steps": a.steps})
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    path = next(p for p in assets.bundled_paths() if p.stem == "box")
    obj = load_sized(path, a.size, **objects.object_kwargs(cfg.object))
    v = obj.mesh.vertices - obj.mesh.offset
    centre, half = (v.max(0) + v.min(0)) / 2, (v.max(0) - v.min(0)) / 2
    if a.grasps_file:
        p = _load_poses(a.grasps_file)[("box", round(a.size, 4))]
        rows = [r for r in json.load(open(a.verdicts))["grasps"]
                if r["object"] == "box" and round(r["size"], 4) == round(a.size, 4)]
        held = np.array([r["mujoco_success"] for r in sorted(rows, key=lambda r: r["grasp"])])
    else:
        g = gj.optimize(hand, obj, key=jax.random.key(a.seed), num_grasps=a.grasps, config=cfg)
        _, pos, quat, *_, (_, gra, _) = core.internal_poses(g, hand, obj.mesh.offset)
        p = dict(pos=pos, quat=quat, gra=gra)
        held = gj.evaluate(hand, obj, g).sim_success
    counts = collections.Counter()
    for i in range(len(held)):
        k = kind_of(hand, centre, half, p["pos"][i], p["quat"][i], p["gra"][i])
        counts[k, bool(held[i])] += 1
    print(f"box {a.size:.2f} m (half extents {np.round(half * 100, 2)} cm), {len(held)} grasps, "
          f"{int(np.sum(held))} held; settings {a.set}")
    for k in sorted({k for k, _ in counts}):
        n = counts[k, True] + counts[k, False]
        print(f"  {k:28s} {counts[k, True]:3d} held of {n:3d}")


if __name__ == "__main__":
    main()
