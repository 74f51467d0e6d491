"""``python -m graspd_jax.view DIR --object NAME [--save FILE.rrd]``: a rerun recording of one
object's saved grasps (no ``--rerun`` needed before the sweep).

Reads ``DIR/objects/NAME.npz``, reloads the hand and the object (mesh and SDF, as the sweep
did) and logs the object, its final grasps, contacts and forces with
:class:`graspd_jax.viz.Recorder` (no optimisation history: the results hold final grasps only).
With ``--save`` the recording is written to the file; without it, to
``DIR/report/<NAME>.rrd`` and the rerun viewer is started on it when one can be
(``rerun`` on PATH and a display).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from graspd_jax import constants
from graspd_jax import results as results_lib


def record_object(out: str | os.PathLike, object_id: str, path: str | os.PathLike) -> Path:
    """Writes the rerun recording of one object's grasps.

    Args:
      out: the results folder. object_id: the object's id. path: the .rrd file to write.

    Returns:
      the recording's path.

    Raises:
      ValueError: no readable results for ``object_id`` (names the file), or its mesh or hand
        cannot be loaded.
    """
    from graspd_jax import viz
    from graspd_jax.config import Config
    from graspd_jax.evaluate import EvalConfig
    from graspd_jax.hand import load_hand, saved_hand_kwargs
    from graspd_jax.objects import load_object
    from graspd_jax.optim.optimizer import Grasps

    npz = results_lib.object_path(out, object_id)
    if not npz.is_file():
        known = sorted(p.stem for p in (Path(out) / results_lib.OBJECTS_DIR).glob("*.npz"))
        raise ValueError(f"{npz}: no results for object '{object_id}'"
                         + (f" (objects: {', '.join(known[:20])})" if known else ""))
    r = results_lib.load_object_result(npz)
    cfg = r.config.get("optimizer", {})
    hand_cfg, obj_cfg = cfg.get("hand", {}), cfg.get("object", {})
    hand = load_hand(r["hand_path"], **saved_hand_kwargs(hand_cfg))
    obj = load_object(r["object_path"], r["object_scale"],
                      resolution=int(obj_cfg.get("resolution", 64)),
                      num_surface=int(obj_cfg.get("num_surface", 512)))
    terms = {t: r[f"loss_{t}"] for t in r.loss_terms}
    grasps = Grasps(wrist_pos=r["wrist_pos"], wrist_quat=r["wrist_quat"], joints=r["joints"],
                    pregrasp_joints=r["pregrasp_joints"], squeeze_joints=r["squeeze_joints"],
                    loss=r["loss"], terms=terms, valid=r["valid"],
                    joint_names=tuple(str(n) for n in r["joint_names"]), seed=r["seed"])
    threshold = float(r.thresholds.get("contact_threshold_m", constants.CONTACT_THRESHOLD_M))
    stiffness = float(cfg.get("contact", {}).get("stiffness", 1000.0))

    config = Config()
    config = dataclasses.replace(config, contact=dataclasses.replace(config.contact,
                                                                    stiffness=stiffness))
    rec = viz.Recorder(path, max_final=len(grasps))
    try:
        rec.log_object(object_id, hand, obj, grasps, None, config=config,
                       eval_config=EvalConfig(contact_threshold_m=threshold))
    finally:
        rec.close()
    return Path(path)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m graspd_jax.view",
                                description="Rerun recording of one object's saved grasps.")
    p.add_argument("out", metavar="DIR", help="the sweep's --out folder")
    p.add_argument("--object", required=True, metavar="NAME", help="object id (objects/NAME.npz)")
    p.add_argument("--save", metavar="FILE.rrd", help="write the recording here, do not open it")
    args = p.parse_args(argv)
    target = Path(args.save) if args.save else (
        Path(args.out) / "report" / f"{args.object.replace(os.sep, '_')}.rrd")
    try:
        path = record_object(args.out, args.object, target)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"recording: {path}")
    viewer = shutil.which("rerun")
    has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                       or sys.platform in ("darwin", "win32"))
    if not args.save:
        if viewer and has_display:
            subprocess.Popen([viewer, str(path)])
        else:
            print(f"no viewer here; open it elsewhere with: rerun {path.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
