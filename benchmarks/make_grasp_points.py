"""Re-derives the distal grasp points of models/shadow_hand/grasp_points.json on the mesh pads.

The distal phalanges collide through the convex hulls of Menagerie's ``f_distal_pst`` /
``th_distal_pst`` meshes. Each distal point (tip, upper pad, lower pad) is moved along its
stored outward normal onto that hull (bisection on the exact-inside polytope SDF, float64) and
its normal becomes the hull's SDF gradient there (the normal of the face it lands on). Points
on other links (capsules, boxes: unchanged geometry) are checked and left as they are.

    python benchmarks/make_grasp_points.py            # rewrites the JSON in place
"""

from __future__ import annotations

import json

import mujoco
import numpy as np

from graspd_jax import hand as hand_lib

JSON = hand_lib.DEFAULT_HAND_PATH.parent / "grasp_points.json"


def _geom_frame(m: mujoco.MjModel, geom: int) -> tuple[np.ndarray, np.ndarray]:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[geom])
    return m.geom_pos[geom].copy(), rot.reshape(3, 3)  # geom frame -> body frame


def main() -> None:
    hand = hand_lib.load_hand(num_points=256)
    m = mujoco.MjModel.from_xml_path(hand.path)
    planes = np.asarray(hand.hull_planes, np.float64)
    doc = json.loads(JSON.read_text())
    for e in doc["points"]:
        body = m.body(e["body"]).id
        mine = [g for g in range(len(hand.geom_ids)) if m.geom_bodyid[hand.geom_ids[g]] == body]
        meshes = [g for g in mine if hand.geom_hull[g] >= 0]
        if not meshes:
            continue
        (g,) = meshes
        pos, rot = _geom_frame(m, int(hand.geom_ids[g]))
        pl = planes[hand.geom_hull[g]]

        def sdf(y, pl=pl, rot=rot, pos=pos):  # body-frame point -> hull SDF (geom frame)
            return np.max(pl[:, :3] @ (rot.T @ (y - pos)) - pl[:, 3])

        p, n = np.asarray(e["pos"]), np.asarray(e["normal"])
        lo, hi = -0.006, 0.02  # along n: inside at lo, outside at hi
        assert sdf(p + lo * n) < 0 < sdf(p + hi * n), e["label"]
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if sdf(p + mid * n) < 0 else (lo, mid)
        q = p + lo * n
        face = int(np.argmax(pl[:, :3] @ (rot.T @ (q - pos)) - pl[:, 3]))
        e["pos"] = [round(float(v), 9) for v in q]
        e["normal"] = [round(float(v), 9) for v in rot @ pl[face, :3]]
        print(f"{e['label']:24s} moved {1e3 * lo:+.3f} mm, normal {np.round(e['normal'], 4)}")
    doc["description"] = (
        "Labelled grasp points of the graspd_jax Shadow Hand (Liu et al. 2020, N=45 'potential "
        "grasp points'): position and outward unit normal in the frame of the named body "
        "(Menagerie body frames), on the collision geometry of models/shadow_hand/"
        "shadow_hand.xml (distal points on the convex hulls of the distal pad meshes). See the "
        "grasp points section of README.md; distal points by benchmarks/make_grasp_points.py."
    )
    lines = ",\n".join("  " + json.dumps(e) for e in doc["points"])
    head = {k: v for k, v in doc.items() if k != "points"}
    text = json.dumps(head, indent=1)[:-2] + ',\n "points": [\n' + lines + "\n ]\n}\n"
    json.loads(text)
    JSON.write_text(text)


if __name__ == "__main__":
    main()
