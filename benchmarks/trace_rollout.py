"""Where a grasp is lost: a step-by-step MuJoCo C trace of the protocol rollout.

    python benchmarks/diagnose.py --object sphere --size 0.16 --save g.pkl
    python benchmarks/trace_rollout.py --object sphere --size 0.16 --grasps g.pkl [--pulls]

For every saved grasp (a pickled `Grasps` from `diagnose.py --save`), the rollout of
`graspd_jax.evaluate` (same scene, same open-loop controls) is stepped here one step at a time
and printed: the first hand body to touch the object (contact distance < 1 mm) and when, the
object's displacement and speed at the end of the approach (pregrasp -> grasp) and of the
squeeze, and the bodies touching it then. With `--pulls`, the displacement every check
interval of each of the six pulls. With `--every N`, a line every N steps of the approach and
squeeze (displacement, speed, touching bodies); `--only 2,6` traces those grasps alone. The
object is free and gravity is off, so any touch before the grasp is closed sets it drifting:
the trace shows whether a grasp is lost on the approach, in the squeeze, or under the pull.
"""

from __future__ import annotations

import argparse
import pickle

import mujoco
import numpy as np
from quality import load_sized

import graspd_jax as gj
from graspd_jax import assets, objects
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, core, simulate

TOUCH_M = 1e-3


def touching(scene: simulate.SimScene, data: mujoco.MjData, names: list[str]) -> list[str]:
    """Hand bodies with a contact closer than TOUCH_M to the object, sorted."""
    m, out = scene.model, set()
    for k in range(data.ncon):
        con = data.contact[k]
        b1, b2 = m.geom_bodyid[con.geom1], m.geom_bodyid[con.geom2]
        if scene.object_body in (b1, b2) and con.dist < TOUCH_M:
            out.add(names[b2 if b1 == scene.object_body else b1].removeprefix("rh_"))
    return sorted(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--object", required=True, help="bundled object name")
    ap.add_argument("--size", type=float, default=0.16, help="bounding-box diagonal, m")
    ap.add_argument("--grasps", required=True, help="pickled Grasps (diagnose.py --save)")
    ap.add_argument("--pulls", action="store_true", help="also trace the six pulls")
    ap.add_argument("--every", type=int, default=0, help="print every N steps of the closing")
    ap.add_argument("--only", default="", help="comma-separated grasp indices")
    a = ap.parse_args()
    cfg, ev = Config(), EvalConfig()
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    path = next(p for p in assets.bundled_paths() if p.stem == a.object)
    obj = load_sized(path, a.size, **objects.object_kwargs(cfg.object))
    with open(a.grasps, "rb") as f:
        g = pickle.load(f)
    _, pos, quat, pre_pos, pre_quat, (pre, gra, squ) = core.internal_poses(
        g, hand, obj.mesh.offset)
    scene = simulate.build_scene(hand.path, hand.joint_names, obj.collision_parts,
                                 obj.mesh.vertices, obj.mesh.faces, obj.mesh.watertight, ev,
                                 fingertip_bodies=core.fingertip_names(hand))
    m, d, sch = scene.model, mujoco.MjData(scene.model), simulate.schedule(ev)
    u = [simulate.controls(scene, d, q) for q in (pre, gra, squ)]
    ctrl = simulate.controls_array(m, sch, *u, pre_pos, pre_quat, pos, quat, scene.mocap_id,
                                    scene.object_body, ev.force)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]
    qa = scene.object_qposadr
    va = m.jnt_dofadr[m.body_jntadr[scene.object_body]]
    approach = sch.grasp_waypoints * sch.grasp_substeps
    only = {int(s) for s in a.only.split(",") if s}
    for i in range(len(pos)):
        if only and i not in only:
            continue
        directions = range(len(simulate.DIRECTIONS)) if a.pulls else range(1)
        for k in directions:
            simulate.place(scene, d, pre_pos[i], pre_quat[i], pre[i])
            x0, first, phases, pull = d.qpos[qa:qa + 3].copy(), None, [], []
            c = ctrl[i, k]
            steps = len(c) if a.pulls else sch.close_steps
            for t in range(steps):
                mujoco.mj_setState(m, d, c[t], simulate._CONTROL)
                mujoco.mj_step(m, d)
                disp = np.linalg.norm(d.qpos[qa:qa + 3] - x0) * 1e3
                if first is None and (now := touching(scene, d, names)):
                    first = f"step {t + 1} {now}"
                if a.every and k == 0 and t < sch.close_steps and (t + 1) % a.every == 0:
                    speed = np.linalg.norm(d.qvel[va:va + 3]) * 1e3
                    print(f"  g{i} step {t + 1}: {disp:.1f} mm, {speed:.1f} mm/s, touching "
                          f"{touching(scene, d, names)}")
                if t + 1 in (approach, sch.close_steps) and k == 0:
                    speed = np.linalg.norm(d.qvel[va:va + 3]) * 1e3
                    phases.append(f"{'approach' if t + 1 == approach else 'squeeze'} end: "
                                  f"{disp:.1f} mm, {speed:.1f} mm/s, touching "
                                  f"{touching(scene, d, names)}")
                if t + 1 > sch.close_steps and (t + 1 - sch.close_steps) % sch.check_steps == 0:
                    pull.append(disp)
            if k == 0:
                print(f"g{i}: first touch {first}; " + "; ".join(phases))
            if a.pulls:
                print(f"  pull {simulate.DIRECTIONS[k]}: displacement (mm) every "
                      f"{sch.check_steps} steps {np.round(pull, 1).tolist()}")


if __name__ == "__main__":
    main()
