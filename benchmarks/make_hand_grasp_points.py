"""Writes models/<hand>/grasp_points.json for a hand with primitive collision geoms.

The labelled points of the Liu et al. 2020 terms (`guide`, `q1`). On each finger link whose
joint (its own, or the nearest jointed ancestor's for a welded tip body) flexes it within 60
degrees of the direction to a point 5 cm in front of the palm centre, at the open pose of
``hand.toml``: one pad point per collision geom, from the geom's centre along the link's
flexion direction onto the geom's surface (bisection on the exact primitive SDF); on
fingertip links also one point 45 degrees towards the tip. On the palm a 3 x 3 grid (12 mm
apart, in the palm plane of ``hand.toml``) cast along -normal onto the palm's geoms. Every
normal is the SDF gradient there. The Shadow Hand's points (mesh pads) come from
`make_grasp_points.py` instead.

    python benchmarks/make_hand_grasp_points.py allegro     # or leap; rewrites the JSON
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import mujoco
import numpy as np

from graspd_jax import geometry
from graspd_jax import hand as hand_lib


def _rot(quat) -> np.ndarray:
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(quat, np.float64))
    return r.reshape(3, 3)


def _geom_sdf(t: int, size, x_local: np.ndarray) -> float:
    import jax.numpy as jnp
    return float(geometry.primitive_sdf(int(t), jnp.asarray(size, jnp.float32),
                                        jnp.asarray(x_local, jnp.float32)))


def _onto(t, size, start, d) -> tuple[np.ndarray, np.ndarray]:
    """From ``start`` (inside, geom frame) along unit ``d`` to the surface; (point, normal)."""
    lo, hi = 0.0, 0.1
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _geom_sdf(t, size, start + mid * d) < 0 else (lo, mid)
    p = start + lo * d
    eps = 1e-5
    g = np.array([_geom_sdf(t, size, p + eps * e) - _geom_sdf(t, size, p - eps * e)
                  for e in np.eye(3)])
    return p, g / np.linalg.norm(g)


def main(name: str) -> None:
    hand = hand_lib.load_hand(name, num_points=256)
    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    q0 = np.asarray(hand.open_joints, np.float64)
    d.qpos[:] = np.concatenate([np.zeros(3), [1, 0, 0, 0], q0])
    mujoco.mj_kinematics(m, d)
    palm_n = np.asarray(hand.palm_normal_local, np.float64)
    tips = {hand.link_names[i] for i in hand.fingertip_links}
    target = np.asarray(hand.palm_center_local, np.float64) + 0.05 * palm_n  # grasp region
    points = []

    def add(label, body, p_body, n_body):
        points.append({"label": label, "body": body,
                       "pos": [round(float(v), 7) for v in p_body],
                       "normal": [round(float(v), 7) for v in n_body / np.linalg.norm(n_body)]})

    for li, (body, finger) in enumerate(zip(hand.link_names, hand.finger_of_link)):
        if finger == 0:
            continue
        b = m.body(body).id
        jb = b
        while m.body_jntnum[jb] == 0:
            jb = int(m.body_parentid[jb])
        j = int(m.body_jntadr[jb])
        qadr = int(m.jnt_qposadr[j])
        gids = [int(g) for g in hand.geom_ids[np.asarray(hand.geom_link) == li]]
        centre = d.geom_xpos[gids].mean(axis=0)
        before = centre.copy()
        d.qpos[qadr] += 1e-3
        mujoco.mj_kinematics(m, d)
        after = d.geom_xpos[gids].mean(axis=0)
        d.qpos[qadr] -= 1e-3
        mujoco.mj_kinematics(m, d)
        move = after - before
        to_grasp = target - centre
        if np.linalg.norm(move) < 1e-9 or (
                move @ to_grasp < 0.5 * np.linalg.norm(move) * np.linalg.norm(to_grasp)):
            continue  # this link's joint does not flex it towards the grasp region
        rb = d.xmat[b].reshape(3, 3)
        pad = rb.T @ (move / np.linalg.norm(move))  # body frame
        joint_world = d.xanchor[j]
        along = rb.T @ (centre - joint_world)
        along = along - (along @ pad) * pad
        along = along / max(np.linalg.norm(along), 1e-12)
        for k, g in enumerate(gids):
            rg, pg = _rot(m.geom_quat[g]), m.geom_pos[g]
            dirs = [("pad", pad)]
            if body in tips:
                dirs.append(("tip", (pad + along) / np.linalg.norm(pad + along)))
            for tag, dv in dirs:
                p, n = _onto(int(m.geom_type[g]), m.geom_size[g], np.zeros(3), rg.T @ dv)
                if n @ (rg.T @ dv) < 0.7:
                    continue
                add(f"{body}_{tag}{k}", body, rg @ p + pg, rg @ n)

    # Palm grid, cast along -normal onto the root assembly's geoms.
    root_links = [i for i, f in enumerate(hand.finger_of_link) if f == 0]
    thumb = hand.link_names[hand.thumb_link]
    fingers_dir = np.mean([d.xpos[m.body(t).id] for t in tips if t != thumb], axis=0)
    u = fingers_dir - (fingers_dir @ palm_n) * palm_n
    u /= np.linalg.norm(u)
    v = np.cross(palm_n, u)
    c = np.asarray(hand.palm_center_local, np.float64)
    for a in (-1, 0, 1):
        for bb in (-1, 0, 1):
            start = c + 0.012 * (a * u + bb * v) + 0.03 * palm_n
            best = None
            for li in root_links:
                for g in hand.geom_ids[np.asarray(hand.geom_link) == li]:
                    g = int(g)
                    rg, pg = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
                    s = rg.T @ (start - pg)
                    dl = rg.T @ (-palm_n)
                    ts = np.linspace(0, 0.06, 601)
                    vals = [_geom_sdf(int(m.geom_type[g]), m.geom_size[g], s + t * dl)
                            for t in ts]
                    hit = next((i for i, val in enumerate(vals) if val < 0), None)
                    if hit is not None and (best is None or ts[hit] < best[0]):
                        best = (ts[hit], g, li)
            if best is None or abs(best[0] - 0.03) > 0.01:
                continue  # no palm geom within 1 cm of the palm plane here
            _, g, li = best
            rg, pg = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
            s0 = rg.T @ (start - pg) + (best[0] - 0.002) * (rg.T @ (-palm_n))
            p, n = _onto(int(m.geom_type[g]), m.geom_size[g], s0 + 0.004 * (rg.T @ (-palm_n)),
                         rg.T @ palm_n)
            body = hand.link_names[li]
            rb, pb = d.xmat[m.body(body).id].reshape(3, 3), d.xpos[m.body(body).id]
            pw, nw = rg @ p + pg, rg @ n
            add(f"palm_{a + 1}{bb + 1}", body, rb.T @ (pw - pb), rb.T @ nw)

    out = Path(hand.path).parent / "grasp_points.json"
    out.write_text(json.dumps({
        "description": f"Labelled grasp points of the graspd_jax {name} hand, written by "
                       "benchmarks/make_hand_grasp_points.py: pads of the links that flex "
                       "towards the palm, fingertip points 45 deg towards the tip, a palm grid. "
                       "pos (m) and outward unit normal in the body frame.",
        "points": points}, indent=1) + "\n")
    print(f"{out}: {len(points)} points")
    for e in points:
        print(f"  {e['label']:24s} {e['body']:12s} {np.round(e['pos'], 4)}",
              np.round(e['normal'], 3))


if __name__ == "__main__":
    main(sys.argv[1])
