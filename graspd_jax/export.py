"""Export sweep results to the flat per-grasp format of dexterous-grasp benchmarks.

    python -m graspd_jax.export results/bundled --out export/bundled [--per-grasp]

The layout follows DexGraspBench / BODex grasp files (keys ``obj_path``, ``obj_scale``,
``obj_pose``, ``pregrasp_qpos``, ``grasp_qpos``, ``squeeze_qpos``), without pickle.

Frame convention: the world frame of every qpos is the object's frame, i.e. the frame of the
mesh file as given scaled by ``obj_scale`` (metres). So ``obj_pose`` is the identity
``[0, 0, 0, 1, 0, 0, 0]`` (position, quaternion wxyz) and ``*_qpos[:7]`` is the hand root
(the Menagerie ``rh_wrist`` body) pose in the object frame: position (m), quaternion (wxyz).
``*_qpos[7:]`` are the finger joints (rad) in the order of ``joint_names`` (the hand model's
qpos order). The pregrasp keeps the grasp's wrist pose (our optimiser opens the fingers only).

Per object (default), ``<out>/<object_id>.npz`` holds, for n grasps and J joints:
  obj_path (), obj_scale (), obj_pose (n,7), pregrasp_qpos / grasp_qpos / squeeze_qpos
  (n,7+J), joint_names (J,), hand_path (), hand_sha256 (), object_id (), grasp_index (n,),
  loss (n,), valid (n,), sim_success (n,), max_penetration_mm (n,).
With ``--per-grasp``, ``<out>/<object_id>/<grasp index:05d>.npz`` holds one grasp each: the
same keys, without the leading n axis.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from graspd_jax import results as results_lib

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
"""(7,) position + quaternion wxyz of the object in the qpos world frame (it *is* that frame)."""
PER_GRASP_KEYS = ("obj_pose", "pregrasp_qpos", "grasp_qpos", "squeeze_qpos", "grasp_index",
                  "loss", "valid", "sim_success", "max_penetration_mm")
"""Exported fields with one entry per grasp."""


def export_object(result: results_lib.ObjectResult, *, only_valid: bool = False,
                  only_success: bool = False) -> dict[str, np.ndarray]:
    """The benchmark arrays of one object's grasps.

    Args:
      result: one object's results (:func:`graspd_jax.results.load_object_result`).
      only_valid: drop grasps the optimiser flagged non-finite.
      only_success: keep only grasps that passed the simulation test.

    Returns:
      name → array, fields as in the module docstring (n = grasps kept).
    """
    keep = np.ones(len(result), bool)
    if only_valid:
        keep &= np.asarray(result["valid"], bool)
    if only_success:
        keep &= np.asarray(result["sim_success"], bool)
    pos = np.asarray(result["wrist_pos"], np.float64)[keep]
    quat = np.asarray(result["wrist_quat"], np.float64)[keep]
    root = np.concatenate([pos, quat], axis=1)

    def qpos(field: str) -> np.ndarray:
        return np.concatenate([root, np.asarray(result[field], np.float64)[keep]], axis=1)

    n = int(keep.sum())
    return {
        "obj_path": np.asarray(result["object_path"]),
        "obj_scale": np.asarray(float(result["object_scale"])),
        "obj_pose": np.tile(IDENTITY_POSE, (n, 1)),
        "pregrasp_qpos": qpos("pregrasp_joints"),
        "grasp_qpos": qpos("joints"),
        "squeeze_qpos": qpos("squeeze_joints"),
        "joint_names": np.asarray([str(s) for s in result["joint_names"]], dtype=str),
        "hand_path": np.asarray(result["hand_path"]),
        "hand_sha256": np.asarray(result["hand_sha256"]),
        "object_id": np.asarray(result.object_id),
        "grasp_index": np.asarray(result["grasp"], np.int64)[keep],
        "loss": np.asarray(result["loss"], np.float64)[keep],
        "valid": np.asarray(result["valid"], bool)[keep],
        "sim_success": np.asarray(result["sim_success"], bool)[keep],
        "max_penetration_mm": np.asarray(result["max_penetration_mm"], np.float64)[keep],
    }


def export_results(results_dir: str | os.PathLike, out: str | os.PathLike, *,
                   per_grasp: bool = False, only_valid: bool = False,
                   only_success: bool = False) -> list[Path]:
    """Exports every object of a sweep's results folder (files written atomically).

    Args:
      results_dir: the sweep's ``--out`` folder.
      out: where the exported files go (created).
      per_grasp: one file per grasp instead of one per object.
      only_valid, only_success: filters, see :func:`export_object`.

    Returns:
      the files written.
    """
    out = Path(out)
    written = []
    for result in results_lib.iter_results(results_dir):
        arrays = export_object(result, only_valid=only_valid, only_success=only_success)
        if not per_grasp:
            path = out / f"{result.object_id}.npz"
            results_lib.write_npz(path, arrays)
            written.append(path)
            continue
        for i, index in enumerate(arrays["grasp_index"]):
            one = {k: (v[i] if k in PER_GRASP_KEYS else v) for k, v in arrays.items()}
            path = out / result.object_id / f"{int(index):05d}.npz"
            results_lib.write_npz(path, one)
            written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point. Returns 0 when something was exported, 1 when nothing was found."""
    p = argparse.ArgumentParser(
        prog="python -m graspd_jax.export",
        description="Write a sweep's grasps as flat benchmark files (DexGraspBench/BODex "
                    "keys: obj_path, obj_scale, obj_pose, pregrasp_qpos, grasp_qpos, "
                    "squeeze_qpos). qpos = hand root pose in the object frame (pos, quat "
                    "wxyz) + finger joints in joint_names order; obj_pose is the identity.",
        epilog="example: python -m graspd_jax.export results/bundled --out export/bundled")
    p.add_argument("results", metavar="RESULTS_DIR", help="a sweep's --out folder")
    p.add_argument("--out", required=True, metavar="DIR", help="export folder (created)")
    p.add_argument("--per-grasp", action="store_true",
                   help="one file per grasp (<DIR>/<object>/<grasp>.npz) instead of per object")
    p.add_argument("--only-valid", action="store_true", help="drop non-finite grasps")
    p.add_argument("--only-success", action="store_true",
                   help="keep only grasps that passed the simulation test")
    args = p.parse_args(argv)
    if not (Path(args.results) / results_lib.OBJECTS_DIR).is_dir():
        p.error(f"{args.results}: not a sweep results folder (no {results_lib.OBJECTS_DIR}/)")
    written = export_results(args.results, args.out, per_grasp=args.per_grasp,
                             only_valid=args.only_valid, only_success=args.only_success)
    print(f"{len(written)} files written to {args.out}")
    return 0 if written else 1


if __name__ == "__main__":
    sys.exit(main())
