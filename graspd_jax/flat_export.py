"""The field's flat grasp format (DexGraspBench / BODex): one pickled dict per grasp.

Layout written by :func:`export_flat` under ``OUT``::

    graspdata/<object>/scale<SSS>_pose000/<k>.npy   one grasp (np.save of a dict)
    assets/<object>/urdf/meshes/convex_piece_<i>.obj one convex piece each, normalised frame
    assets/<object>/info/simplified.json            mass, density, scale (+ provenance)
    assets/<object>/mesh/simplified.obj             the whole object mesh, normalised frame

``<k>`` is the grasp's index in the results; ``SSS`` is ``obj_scale`` in centimetres, rounded
(BODex's ``scale006`` is 0.06 m). Frames:

* normalised frame: the object's bounding-box centre at the origin, coordinates divided by
  ``obj_scale`` = half the bounding-box diagonal (m). It is our internal frame
  (``graspd_jax.objects``) divided by ``obj_scale``.
* world frame of every qpos: the object's body frame is placed at ``obj_pose``
  ``[x, y, z, qw, qx, qy, qz]``, so a normalised point ``p`` is at
  ``R(obj_pose) @ (obj_scale * p) + obj_pose[:3]``. The default ``obj_pose`` is the identity:
  world = internal frame = input mesh frame (after ``--scale``) minus ``mesh_offset``.
* ``*_qpos`` (7 + J): hand root position (m) and quaternion (wxyz) in the world frame, root =
  the hand MJCF's root body (Menagerie's ``rh_wrist`` for the Shadow Hand), then the J finger
  joints (rad) in the export order: the hinge joints of the target hand MJCF in qpos order
  (FF J4..J1, MF, RF, LF J5..J1, TH J5..J1 for Menagerie's Shadow Hand).

``info/simplified.json``: ``scale`` = ``obj_scale``, ``density`` (kg/m^3, nominal) and
``mass = density * V * scale**3`` with V the summed volume of the convex pieces in normalised
units, so the evaluator's ``mass / (density * scale**3)`` is exactly the volume MuJoCo computes
from the pieces, and its density rescaling gives the object the mass it asks for (0.1 kg).
The pieces are those our own evaluator simulates (``evaluate.decompose.collision_parts`` of the
mesh reloaded from the recorded path and scale, with the recorded evaluation settings).

``obj_path`` is the absolute path of the asset folder, or ``<obj_path_prefix>/<object>`` when a
prefix is given (DexGraspBench resolves relative paths against its own root, e.g.
``assets/graspd`` after linking ``OUT/assets`` there).
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from graspd_jax import results as results_lib

GRASP_DIR = "graspdata"
ASSET_DIR = "assets"
PIECES_DIR = Path("urdf") / "meshes"
PIECE_PREFIX = "convex_piece_"
INFO_FILE = Path("info") / "simplified.json"
MESH_FILE = Path("mesh") / "simplified.obj"
IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
"""(7,) the default ``obj_pose``: position (m) and quaternion wxyz."""
NOMINAL_DENSITY = 1000.0
"""kg/m^3 written to simplified.json (the evaluator rescales it to its own object mass)."""
QPOS_KEYS = ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")
REQUIRED_KEYS = ("obj_path", "obj_scale", "obj_pose") + QPOS_KEYS
POSE_INDEX = 0
"""Index of the object pose in the ``scale<SSS>_pose<PPP>`` folder name (one pose per export)."""


# ------------------------------------------------------------------------------ hand order


def export_joint_order(hand_path: str | os.PathLike) -> tuple[str, ...]:
    """Finger joint names in the order a flat qpos lists them: the MJCF's 1-dof joints in qpos
    order (its free root joint, if any, excluded).

    Raises:
      ValueError: ``"<hand_path>: <reason>"`` when the MJCF does not load.
    """
    try:
        model = mujoco.MjModel.from_xml_path(os.fspath(hand_path))
    except Exception as e:  # mujoco raises ValueError / FileNotFoundError with long texts
        reason = " ".join(str(e).split())
        raise ValueError(f"{hand_path}: cannot load the hand MJCF: {reason}") from None
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    joints = [j for j in range(model.njnt) if int(model.jnt_type[j]) in one_dof]
    joints.sort(key=lambda j: model.jnt_qposadr[j])
    return tuple(model.joint(j).name for j in joints)


def joint_permutation(source: Sequence[str], target: Sequence[str], where: str) -> np.ndarray:
    """Indices ``idx`` with ``source[idx] == target``.

    Raises:
      ValueError: one line naming the first joint of ``target`` missing from ``source`` (or of
        ``source`` missing from ``target``), prefixed with ``where``.
    """
    source, target = [str(s) for s in source], [str(t) for t in target]
    for name in target:
        if name not in source:
            raise ValueError(f"{where}: joint {name!r} of the export order is not among the "
                             f"results' joint_names")
    for name in source:
        if name not in target:
            raise ValueError(f"{where}: results' joint {name!r} is not in the export order "
                             f"(the target hand has no such joint)")
    return np.array([source.index(name) for name in target], np.int64)


# ---------------------------------------------------------------------------------- frames


def world_root(pos: np.ndarray, quat: np.ndarray, offset: np.ndarray,
               obj_pose: np.ndarray) -> np.ndarray:
    """Hand root poses in the flat world frame.

    Args:
      pos: (n,3) root positions, m, input mesh frame (after scale).
      quat: (n,4) root orientations, wxyz, input mesh frame.
      offset: (3,) the mesh offset (input frame = internal frame + offset).
      obj_pose: (7,) where the object's internal frame is placed (position, quaternion wxyz).

    Returns:
      (n,7) ``[position, quaternion wxyz]`` with ``world = R(obj_pose) @ internal + t``.
    """
    rot = Rotation.from_quat(obj_pose[3:7], scalar_first=True)
    world_pos = rot.apply(np.asarray(pos, np.float64) - offset) + obj_pose[:3]
    world_rot = rot * Rotation.from_quat(np.asarray(quat, np.float64), scalar_first=True)
    world_quat = world_rot.as_quat(scalar_first=True, canonical=False)
    return np.concatenate([world_pos, world_quat], axis=1)


def scale_pose_folder(obj_scale: float, pose_index: int = POSE_INDEX) -> str:
    """``scale<cm, 3 digits>_pose<index, 3 digits>``, BODex's folder naming."""
    return f"scale{int(round(obj_scale * 100)):03d}_pose{pose_index:03d}"


# ---------------------------------------------------------------------------------- assets


def _obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Wavefront OBJ with full float64 precision (``%.17g`` round-trips exactly)."""
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def _piece_hull(points: np.ndarray, where: str) -> trimesh.Trimesh:
    try:
        hull = trimesh.convex.convex_hull(points)
    except Exception as e:  # qhull: flat or too few points
        raise ValueError(f"{where}: convex piece has no volume ({type(e).__name__})") from None
    if not hull.volume > 0:
        raise ValueError(f"{where}: convex piece has no volume")
    return hull


def write_asset(folder: Path, mesh, parts: Sequence[np.ndarray], *, object_id: str,
                density: float = NOMINAL_DENSITY) -> dict:
    """Writes one object's asset folder (atomic files; stale pieces removed).

    Args:
      folder: ``OUT/assets/<object>``.
      mesh: the object's ``graspd_jax.objects.Mesh`` (internal frame).
      parts: (V_i,3) convex piece vertices, internal frame, m.
      object_id: written into simplified.json.
      density: nominal density, kg/m^3.

    Returns:
      the simplified.json contents.
    """
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    if not np.allclose(0.5 * (lo + hi), 0.0, atol=1e-12):
        raise ValueError(f"{mesh.path}: mesh is not centred (not an internal-frame Mesh)")
    obj_scale = 0.5 * float(np.linalg.norm(hi - lo))
    pieces_dir = folder / PIECES_DIR
    names, volume = [], 0.0
    for i, verts in enumerate(parts):
        hull = _piece_hull(np.asarray(verts, np.float64) / obj_scale, f"{mesh.path} piece {i}")
        name = f"{PIECE_PREFIX}{i}.obj"
        results_lib.write_text(pieces_dir / name, _obj_text(hull.vertices, hull.faces))
        names.append(name)
        volume += float(hull.volume)
    for stale in pieces_dir.glob("*.obj"):  # the evaluator loads every file in this folder
        if stale.name not in names:
            stale.unlink()
    results_lib.write_text(folder / MESH_FILE, _obj_text(mesh.vertices / obj_scale, mesh.faces))
    info = {
        "mass": density * volume * obj_scale**3,
        "density": density,
        "scale": obj_scale,
        "volume": volume,
        "num_pieces": len(names),
        "object_id": object_id,
        "source_mesh": str(mesh.path),
        "source_sha256": str(mesh.sha256),
        "source_scale": float(mesh.scale),
        "source_offset": np.asarray(mesh.offset, np.float64).tolist(),
        "frame": "normalised: bounding-box centre at the origin, divided by half the "
                 "bounding-box diagonal (scale, m); source file point (after source_scale) = "
                 "scale * p + source_offset",
    }
    results_lib.write_json(folder / INFO_FILE, info)
    return info


# --------------------------------------------------------------------------------- objects


def _eval_config(result):
    """The EvalConfig the results were evaluated with (unknown recorded fields ignored)."""
    from graspd_jax.evaluate import EvalConfig

    recorded = result.config.get("evaluate", {}) if isinstance(result.config, dict) else {}
    names = {f.name for f in dataclasses.fields(EvalConfig)}
    return EvalConfig(**{k: v for k, v in recorded.items() if k in names})


def reload_mesh(result, where: str):
    """The mesh the results were made on, reloaded from the recorded path and scale.

    Raises:
      ValueError: one line when the file is gone or changed since the sweep.
    """
    from graspd_jax.objects import load_mesh

    mesh = load_mesh(result["object_path"], float(result["object_scale"]))
    recorded = result.arrays.get("object_sha256")
    if recorded is not None and str(recorded) != mesh.sha256:
        raise ValueError(f"{where}: object mesh {mesh.path} changed since the sweep "
                         f"(sha256 differs)")
    offset = result.arrays.get("object_offset")
    if offset is not None and not np.allclose(np.asarray(offset, np.float64), mesh.offset,
                                              rtol=0.0, atol=1e-9):
        raise ValueError(f"{where}: object mesh {mesh.path} reloads with a different offset "
                         f"than recorded")
    return mesh


# ------------------------------------------------------------------------------- grasps


def _wrist(result, prefix: str, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``<prefix>wrist_pos/quat`` when the results hold them, else the grasp wrist."""
    a = result.arrays
    pos, quat = a.get(f"{prefix}wrist_pos"), a.get(f"{prefix}wrist_quat")
    if pos is None or quat is None:
        pos, quat = a["wrist_pos"], a["wrist_quat"]
    return np.asarray(pos, np.float64)[keep], np.asarray(quat, np.float64)[keep]


def flat_grasps(result, *, joint_order: Sequence[str], mesh_offset: np.ndarray,
                obj_scale: float, obj_path: str, obj_pose: np.ndarray = IDENTITY_POSE,
                keep: np.ndarray | None = None, where: str = "") -> list[dict]:
    """The flat dicts of one object's grasps (finite ones among ``keep``).

    Args:
      result: one object's ``graspd_jax.results.ObjectResult``.
      joint_order: (J,) joint names in the export order.
      mesh_offset: (3,) input frame = internal frame + offset.
      obj_scale: metres per normalised unit. obj_path: the asset folder as written.
      obj_pose: (7,) object pose in the world. keep: (n,) bool, default all.
      where: prefix of error messages.

    Returns:
      one dict per grasp kept: the format's keys plus ``object_id``, ``grasp_index``,
      ``joint_names``, ``mesh_offset``, ``loss``, ``sim_success``.
    """
    n = len(result)
    keep = np.ones(n, bool) if keep is None else np.asarray(keep, bool)
    perm = joint_permutation(result["joint_names"], joint_order, where)
    poses = {"pregrasp": _wrist(result, "pregrasp_", keep), "grasp": _wrist(result, "", keep),
             "squeeze": _wrist(result, "squeeze_", keep)}
    fields = {"pregrasp": "pregrasp_joints", "grasp": "joints", "squeeze": "squeeze_joints"}
    qpos = {}
    for stage, (pos, quat) in poses.items():
        joints = np.asarray(result[fields[stage]], np.float64)[keep][:, perm]
        finite = (np.isfinite(pos).all(1) & np.isfinite(quat).all(1)
                  & (np.linalg.norm(np.nan_to_num(quat), axis=1) > 1e-9))
        root = np.full((len(pos), 7), np.nan)
        if finite.any():
            root[finite] = world_root(pos[finite], quat[finite], mesh_offset, obj_pose)
        qpos[stage] = np.concatenate([root, joints], axis=1)
    finite = np.all([np.isfinite(q).all(1) for q in qpos.values()], axis=0)
    index = np.asarray(result["grasp"], np.int64)[keep]
    loss = np.asarray(result["loss"], np.float64)[keep]
    success = np.asarray(result.arrays.get("sim_success", np.zeros(n, bool)), bool)[keep]
    out = []
    for i in np.flatnonzero(finite):
        out.append({
            "obj_path": obj_path,
            "obj_scale": float(obj_scale),
            "obj_pose": np.asarray(obj_pose, np.float64).copy(),
            **{f"{stage}_qpos": qpos[stage][i] for stage in poses},
            "object_id": result.object_id,
            "grasp_index": int(index[i]),
            "joint_names": list(joint_order),
            "mesh_offset": np.asarray(mesh_offset, np.float64).copy(),
            "loss": float(loss[i]),
            "sim_success": bool(success[i]),
        })
    return out


def _write_npy(path: Path, data: dict) -> None:
    buf = io.BytesIO()
    np.save(buf, data, allow_pickle=True)
    results_lib.write_bytes(path, buf.getvalue())


def export_object_flat(result, out: str | os.PathLike, *, where: str,
                       hand_path: str | os.PathLike | None = None,
                       obj_pose: np.ndarray = IDENTITY_POSE, keep: np.ndarray | None = None,
                       obj_path_prefix: str | None = None) -> list[Path]:
    """Writes one object's asset folder and grasp files under ``out``.

    Args:
      result: the object's ``ObjectResult``.
      out: the export folder.
      where: the results file (for error messages).
      hand_path: the target hand MJCF (its joint order); default the results' ``hand_path``.
      obj_pose: (7,) object pose in the world frame.
      keep: (n,) bool grasps to export (non-finite ones are always dropped).
      obj_path_prefix: write ``obj_path`` as ``<prefix>/<object>`` instead of absolute.

    Returns:
      the grasp files written.
    """
    from graspd_jax.evaluate import decompose

    out = Path(out)
    obj_pose = np.asarray(obj_pose, np.float64).reshape(7)
    obj_pose = np.concatenate([obj_pose[:3], obj_pose[3:] / np.linalg.norm(obj_pose[3:])])
    hand_path = hand_path if hand_path is not None else result.arrays.get("hand_path")
    if hand_path is None or not Path(str(hand_path)).is_file():
        raise ValueError(f"{where}: hand MJCF {hand_path} not found (pass the target hand)")
    order = export_joint_order(str(hand_path))
    mesh = reload_mesh(result, where)
    parts = decompose.collision_parts(mesh, _eval_config(result))
    object_id = result.object_id
    asset = out / ASSET_DIR / object_id
    info = write_asset(asset, mesh, parts, object_id=object_id)
    obj_path = (f"{obj_path_prefix.rstrip('/')}/{object_id}" if obj_path_prefix
                else str(asset.absolute()))
    grasps = flat_grasps(result, joint_order=order, mesh_offset=mesh.offset,
                         obj_scale=info["scale"], obj_path=obj_path, obj_pose=obj_pose,
                         keep=keep, where=where)
    folder = out / GRASP_DIR / object_id / scale_pose_folder(info["scale"])
    written = []
    for g in grasps:
        path = folder / f"{g['grasp_index']}.npy"
        _write_npy(path, g)
        written.append(path)
    names = {p.name for p in written}
    for stale in folder.glob("*.npy") if folder.is_dir() else ():
        if stale.name not in names:
            stale.unlink()
    return written


# --------------------------------------------------------------------------------- loader


@dataclass(frozen=True)
class FlatGrasp:
    """One grasp file of a flat export.

    Attributes:
      path: the ``.npy`` file.
      object_id: its ``graspdata/<object>`` folder name.
      scale_pose: its ``<scale>_<pose>`` folder name.
      index: ``k`` of ``<k>.npy``.
      asset_dir: the object asset folder ``obj_path`` names, resolved (see :func:`load_flat`).
      data: the dict as saved (``obj_path``, ``obj_scale``, ``obj_pose`` (7,), ``*_qpos``
        (7+J,), ...).
    """

    path: Path
    object_id: str
    scale_pose: str
    index: int
    asset_dir: Path
    data: Mapping


def load_flat(folder: str | os.PathLike) -> list[FlatGrasp]:
    """Reads every ``graspdata/<object>/<scale>_<pose>/<k>.npy`` of a flat export, the way the
    field's evaluator does (``np.load(path, allow_pickle=True).item()``: load only files you
    trust). A relative ``obj_path`` is looked up as ``<folder>/assets/<its last component>``.

    Returns:
      the grasps sorted by (object, folder, k).

    Raises:
      ValueError: one line naming the file: not a flat export, unreadable file, missing key,
        qpos lengths that disagree.
    """
    folder = Path(folder)
    root = folder / GRASP_DIR
    if not root.is_dir():
        raise ValueError(f"{folder}: not a flat export (no {GRASP_DIR}/ folder)")
    found = []
    for path in root.glob("*/*/*.npy"):
        try:
            index = int(path.stem)
        except ValueError:
            raise ValueError(f"{path}: grasp file name is not <k>.npy") from None
        found.append((path.parent.parent.name, path.parent.name, index, path))
    out = []
    for object_id, scale_pose, index, path in sorted(found):
        try:
            data = np.load(path, allow_pickle=True).item()
        except Exception as e:  # numpy / pickle raise many types on damaged files
            raise ValueError(f"{path}: unreadable grasp file: {type(e).__name__}: {e}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: holds a {type(data).__name__}, not a dict")
        missing = [k for k in REQUIRED_KEYS if k not in data]
        if missing:
            raise ValueError(f"{path}: missing keys {missing}")
        sizes = {k: np.shape(data[k]) for k in QPOS_KEYS}
        if len(set(sizes.values())) != 1 or len(sizes["grasp_qpos"]) != 1 or (
                sizes["grasp_qpos"][0] < 7) or np.shape(data["obj_pose"]) != (7,):
            raise ValueError(f"{path}: qpos / obj_pose shapes {sizes} "
                             f"{np.shape(data['obj_pose'])} are not (7+J,) x 3 and (7,)")
        obj_path = Path(str(data["obj_path"]))
        asset = obj_path if obj_path.is_absolute() else folder / ASSET_DIR / obj_path.name
        out.append(FlatGrasp(path=path, object_id=object_id, scale_pose=scale_pose,
                             index=index, asset_dir=asset, data=data))
    return out


def read_info(asset_dir: str | os.PathLike) -> dict:
    """An asset folder's ``info/simplified.json``."""
    path = Path(asset_dir) / INFO_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: unreadable object info: {e}") from None
