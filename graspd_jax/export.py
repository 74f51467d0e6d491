"""Export sweep results for dexterous-grasp benchmarks.

    python -m graspd_jax.export results/bundled --out export/bundled              # flat (default)
    python -m graspd_jax.export results/bundled --out export/npz --format npz [--per-grasp]

``--format flat`` (default) writes the field's flat grasp format, which DexGraspBench's MuJoCo
evaluator loads unchanged: ``graspdata/<object>/scale<SSS>_pose000/<k>.npy`` (one
``np.save``'d dict per grasp) and ``assets/<object>/`` (convex pieces, ``info/simplified.json``);
see :mod:`graspd_jax.flat_export` for every key and frame, and :func:`load_flat` to read it back.

``--format npz`` writes pickle-free npz files with the same key names, in *our* frames:
the world frame of every qpos is the object's frame, i.e. the frame of the mesh file as given
scaled by ``obj_scale`` (metres). So ``obj_pose`` is the identity ``[0, 0, 0, 1, 0, 0, 0]``
(position, quaternion wxyz) and ``*_qpos[:7]`` is the hand root (the Menagerie ``rh_wrist``
body) pose in the object frame: position (m), quaternion (wxyz); ``pregrasp_qpos[:7]`` is the
pregrasp wrist (``pregrasp_wrist_pos/quat`` of the results when they hold them, else the grasp
wrist). ``*_qpos[7:]`` are the finger joints (rad) in the order of ``joint_names`` (the results'
joint order). Per object (default), ``<out>/<object_id>.npz`` holds, for n grasps and J joints:
  obj_path (), obj_scale (), obj_pose (n,7), pregrasp_qpos / grasp_qpos / squeeze_qpos
  (n,7+J), joint_names (J,), hand_path (), hand_sha256 (), object_id (), grasp_index (n,),
  loss (n,), valid (n,), sim_success (n,), max_penetration_mm (n,).
With ``--per-grasp``, ``<out>/<object_id>/<grasp index:05d>.npz`` holds one grasp each: the
same keys, without the leading n axis. Here ``obj_path`` is the input mesh file.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from graspd_jax import results as results_lib
from graspd_jax.flat_export import (
    FlatGrasp,
    export_joint_order,
    export_object_flat,
    load_flat,
    read_info,
)

__all__ = ["FORMATS", "FlatGrasp", "export_joint_order", "export_object", "export_results",
           "load_flat", "main", "read_info"]

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
"""(7,) position + quaternion wxyz of the object in the qpos world frame (it *is* that frame)."""
PER_GRASP_KEYS = ("obj_pose", "pregrasp_qpos", "grasp_qpos", "squeeze_qpos", "grasp_index",
                  "loss", "valid", "sim_success", "max_penetration_mm")
"""Exported fields with one entry per grasp."""
FORMATS = ("flat", "npz")


def _keep(result: results_lib.ObjectResult, only_valid: bool, only_success: bool) -> np.ndarray:
    keep = np.ones(len(result), bool)
    if only_valid:
        keep &= np.asarray(result["valid"], bool)
    if only_success:
        keep &= np.asarray(result["sim_success"], bool)
    return keep


def export_object(result: results_lib.ObjectResult, *, only_valid: bool = False,
                  only_success: bool = False) -> dict[str, np.ndarray]:
    """The ``npz``-format arrays of one object's grasps.

    Args:
      result: one object's results (:func:`graspd_jax.results.load_object_result`).
      only_valid: drop grasps the optimiser flagged non-finite.
      only_success: keep only grasps that passed the simulation test.

    Returns:
      name → array, fields as in the module docstring (n = grasps kept).
    """
    keep = _keep(result, only_valid, only_success)
    a = result.arrays

    def root(prefix: str) -> np.ndarray:
        pos, quat = a.get(f"{prefix}wrist_pos"), a.get(f"{prefix}wrist_quat")
        if pos is None or quat is None:
            pos, quat = a["wrist_pos"], a["wrist_quat"]
        return np.concatenate([np.asarray(pos, np.float64)[keep],
                               np.asarray(quat, np.float64)[keep]], axis=1)

    def qpos(prefix: str, field: str) -> np.ndarray:
        return np.concatenate([root(prefix), np.asarray(a[field], np.float64)[keep]], axis=1)

    n = int(keep.sum())
    return {
        "obj_path": np.asarray(result["object_path"]),
        "obj_scale": np.asarray(float(result["object_scale"])),
        "obj_pose": np.tile(IDENTITY_POSE, (n, 1)),
        "pregrasp_qpos": qpos("pregrasp_", "pregrasp_joints"),
        "grasp_qpos": qpos("", "joints"),
        "squeeze_qpos": qpos("squeeze_", "squeeze_joints"),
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


def _load_all(results_dir: Path) -> Iterable[tuple[Path, results_lib.ObjectResult]]:
    """Every ``objects/*.npz`` of a results folder, each loaded strictly.

    Raises:
      ValueError: one line: not a results folder, no objects, or an unreadable object file.
    """
    folder = results_dir / results_lib.OBJECTS_DIR
    if not folder.is_dir():
        raise ValueError(f"{results_dir}: not a sweep results folder (no "
                         f"{results_lib.OBJECTS_DIR}/ folder)")
    paths = sorted(folder.glob("*.npz"))
    if not paths:
        raise ValueError(f"{folder}: no object results (*.npz) to export")
    for path in paths:
        yield path, results_lib.load_object_result(path)


def export_results(results_dir: str | os.PathLike, out: str | os.PathLike, *,
                   format: str = "flat", per_grasp: bool = False, only_valid: bool = False,
                   only_success: bool = False, hand_path: str | os.PathLike | None = None,
                   obj_pose: Sequence[float] | None = None,
                   obj_path_prefix: str | None = None) -> list[Path]:
    """Exports every object of a sweep's results folder (files written atomically).

    Args:
      results_dir: the sweep's ``--out`` folder.
      out: where the exported files go (created).
      format: ``"flat"`` (the field's evaluator format) or ``"npz"``.
      per_grasp: ``npz`` only: one file per grasp instead of one per object.
      only_valid, only_success: filters, see :func:`export_object`. The flat format always
        drops grasps with non-finite poses.
      hand_path: ``flat`` only: the MJCF whose joint order the qpos follow; default each
        object's recorded ``hand_path``.
      obj_pose: ``flat`` only: (7,) the object's pose in the qpos world frame; default identity.
      obj_path_prefix: ``flat`` only: write ``obj_path`` as ``<prefix>/<object>``
        (default: the asset folder's absolute path).

    Returns:
      the files written (grasp files for ``flat``).

    Raises:
      ValueError: one line naming the file: not a results folder, unreadable results, a
        joint missing from either joint order, a mesh that is gone or changed.
    """
    if format not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {format!r}")
    results_dir, out = Path(results_dir), Path(out)
    written: list[Path] = []
    for path, result in _load_all(results_dir):
        if format == "flat":
            written += export_object_flat(
                result, out, where=str(path), hand_path=hand_path,
                obj_pose=IDENTITY_POSE if obj_pose is None else np.asarray(obj_pose, float),
                keep=_keep(result, only_valid, only_success), obj_path_prefix=obj_path_prefix)
            continue
        arrays = export_object(result, only_valid=only_valid, only_success=only_success)
        if not per_grasp:
            target = out / f"{result.object_id}.npz"
            results_lib.write_npz(target, arrays)
            written.append(target)
            continue
        for i, index in enumerate(arrays["grasp_index"]):
            one = {k: (v[i] if k in PER_GRASP_KEYS else v) for k, v in arrays.items()}
            target = out / result.object_id / f"{int(index):05d}.npz"
            results_lib.write_npz(target, one)
            written.append(target)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point. Returns 0 when something was exported, 1 when no grasp was left to
    export, 2 on bad input (one-line message on stderr)."""
    p = argparse.ArgumentParser(
        prog="python -m graspd_jax.export",
        description="Write a sweep's grasps for benchmarks. flat (default): the field's "
                    "format that DexGraspBench's MuJoCo evaluator loads, DIR/graspdata/"
                    "<object>/scale<cm>_pose000/<k>.npy + DIR/assets/<object>/ (convex "
                    "pieces, info/simplified.json). npz: one pickle-free npz per object "
                    "(or per grasp), qpos in the input mesh frame.",
        epilog="example: python -m graspd_jax.export results/bundled --out export/bundled")
    p.add_argument("results", metavar="RESULTS_DIR", help="a sweep's --out folder")
    p.add_argument("--out", required=True, metavar="DIR", help="export folder (created)")
    p.add_argument("--format", choices=FORMATS, default="flat", help="default: flat")
    p.add_argument("--per-grasp", action="store_true",
                   help="npz: one file per grasp (<DIR>/<object>/<grasp>.npz)")
    p.add_argument("--only-valid", action="store_true", help="drop non-finite grasps")
    p.add_argument("--only-success", action="store_true",
                   help="keep only grasps that passed the simulation test")
    p.add_argument("--hand", metavar="MJCF",
                   help="flat: hand MJCF whose joint order the qpos follow (default: the "
                        "hand recorded in the results)")
    p.add_argument("--obj-path-prefix", metavar="PREFIX",
                   help="flat: write obj_path as PREFIX/<object> (e.g. assets/graspd, relative "
                        "to the evaluator's root) instead of the absolute asset folder")
    args = p.parse_args(argv)
    if args.format == "npz" and (args.hand or args.obj_path_prefix):
        p.error("--hand and --obj-path-prefix apply to --format flat only")
    if args.format == "flat" and args.per_grasp:
        p.error("--per-grasp applies to --format npz only (flat is always one file per grasp)")
    try:
        written = export_results(args.results, args.out, format=args.format,
                                 per_grasp=args.per_grasp, only_valid=args.only_valid,
                                 only_success=args.only_success, hand_path=args.hand,
                                 obj_path_prefix=args.obj_path_prefix)
    except ValueError as e:  # MeshError is a ValueError
        print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(f"{len(written)} files written to {args.out}")
    return 0 if written else 1


if __name__ == "__main__":
    sys.exit(main())
