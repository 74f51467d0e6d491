"""Objects from multi-view depth images: cameras, back-projection, fusion, depth folders.

Camera model: pinhole, intrinsics ``K = [[fx,0,cx],[0,fy,cy],[0,0,1]]`` in pixels; pixel
``(u, v)`` is column u, row v (row 0 at the top) and integer coordinates are pixel centres.
A depth value is the distance **along the optical axis** (z-depth, what depth cameras and
renderers store), not along the ray; 0 or non-finite means no return. Extrinsics are 4x4
**camera-to-world** transforms. Conventions of the camera axes:

* ``"opencv"``: x right, y down, z forward (the camera looks along +z).
* ``"opengl"``: x right, y up, z backward (looks along -z); ``T_cv = T_gl @ diag(1,-1,-1,1)``.

Fusion is the point route of :mod:`graspd_jax.pointcloud`: every view's pixels are
back-projected to world points, the union is thinned on a voxel grid (``voxel_m``), normals
are estimated by PCA and turned towards the camera that saw each point, and the object is
built from the oriented points. The world frame of the extrinsics is the object's input
frame: grasps come back in it, and a ground-truth mesh given for evaluation must be in it too
(checked: under half the fused points within 5 mm of its surface is a one-line error,
:data:`graspd_jax.pointcloud.TRUTH_MIN_ON`).

Folder layout read by :func:`load_depth_folder` (and the sweep: a folder holding
``views.json`` is one object)::

    <name>/views.json   {"intrinsics": 3x3 or [3x3 per view], "extrinsics": [4x4 per view],
                         "convention": "opencv" | "opengl", "depth_scale": metres per stored
                         unit (default 0.001 for PNG, 1 for .npy), "views": ["0.png", ...],
                         "gt_mesh": "mesh.obj" (optional, relative to the folder)}
    <name>/0.png        16-bit depth PNG, or 0.npy (H,W) float
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from graspd_jax import objects as _objects
from graspd_jax import pointcloud as _pc

CONVENTIONS = ("opencv", "opengl")
VIEWS_FILE = "views.json"
DEFAULT_VOXEL_M = 0.002
"""Fused points are averaged per cube of this edge (metres) before the normals."""
_GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


class DepthError(_objects.MeshError):
    """Depth input that cannot be used; the message is ``"<path>: <reason>"``."""


def _fail(path, reason: str) -> DepthError:
    return DepthError(f"{os.fspath(path)}: {' '.join(str(reason).split())}")


def opencv_extrinsics(extrinsics: np.ndarray, convention: str) -> np.ndarray:
    """Camera-to-world (4,4) or (V,4,4) of the given convention as OpenCV-axes extrinsics."""
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    extrinsics = np.asarray(extrinsics, np.float64)
    return extrinsics @ _GL_TO_CV if convention == "opengl" else extrinsics


def project(points: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray,
            convention: str = "opencv") -> tuple[np.ndarray, np.ndarray]:
    """World points to pixels of one camera.

    Args:
      points: (M,3) world points, metres.
      intrinsics: (3,3) K.
      extrinsics: (4,4) camera-to-world of ``convention``.

    Returns:
      uv (M,2) pixel coordinates (column, row), depth (M,) along the optical axis (positive
      in front of the camera).
    """
    t = opencv_extrinsics(extrinsics, convention)
    rot, centre = t[:3, :3], t[:3, 3]
    cam = (np.asarray(points, np.float64) - centre) @ rot  # R^T (p - c)
    z = cam[:, 2]
    k = np.asarray(intrinsics, np.float64)
    uv = np.stack([k[0, 0] * cam[:, 0] / z + k[0, 2], k[1, 1] * cam[:, 1] / z + k[1, 2]], 1)
    return uv, z


def backproject(depth: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray,
                convention: str = "opencv") -> tuple[np.ndarray, np.ndarray]:
    """Pixels with a depth return to world points.

    Args:
      depth: (H,W) z-depth, metres (0 / non-finite: no return).
      intrinsics: (3,3) K.
      extrinsics: (4,4) camera-to-world of ``convention``.

    Returns:
      points (P,3) world, metres; pixels (P,2) their (u, v).
    """
    depth = np.asarray(depth, np.float64)
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[v, u]
    k = np.asarray(intrinsics, np.float64)
    cam = np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, z], axis=1)
    t = opencv_extrinsics(extrinsics, convention)
    return cam @ t[:3, :3].T + t[:3, 3], np.stack([u, v], axis=1).astype(np.float64)


def _voxel_thin(points, viewpoints, voxel):
    """Mean point per occupied voxel, and the viewpoint of the voxel's first point."""
    if voxel is None or voxel <= 0:
        return points, viewpoints
    keys = np.floor(points / voxel).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    count = np.bincount(inverse)
    mean = np.stack([np.bincount(inverse, points[:, a]) for a in range(3)], 1) / count[:, None]
    return mean, viewpoints[first]


def fuse_depths(depths, intrinsics, extrinsics, *, convention: str = "opencv",
                depth_scale: float = 1.0, voxel_m: float | None = DEFAULT_VOXEL_M,
                path: str | os.PathLike = "<depth>") -> tuple[np.ndarray, np.ndarray]:
    """Back-projects every view and fuses the points.

    Args:
      depths: V arrays (H_i,W_i) of stored depth values (times ``depth_scale``: metres).
      intrinsics: (3,3) for all views or (V,3,3).
      extrinsics: (V,4,4) camera-to-world of ``convention``.
      voxel_m: thinning voxel edge, metres (None: keep every point).

    Returns:
      points (N,3) and outward normals (N,3) (PCA, turned towards the seeing camera).
    """
    depths = [np.asarray(d, np.float64) for d in depths]
    extrinsics = np.asarray(extrinsics, np.float64)
    intrinsics = np.asarray(intrinsics, np.float64)
    if intrinsics.shape == (3, 3):
        intrinsics = np.broadcast_to(intrinsics, (len(depths), 3, 3))
    if extrinsics.shape != (len(depths), 4, 4) or intrinsics.shape != (len(depths), 3, 3):
        raise _fail(path, f"{len(depths)} views need (V,4,4) extrinsics and (3,3) or (V,3,3) "
                          f"intrinsics, got {extrinsics.shape} and {intrinsics.shape}")
    if any(d.ndim != 2 for d in depths):
        raise _fail(path, "every depth image must be 2-D (H,W)")
    if not np.isfinite(extrinsics).all() or not np.isfinite(intrinsics).all():
        raise _fail(path, "non-finite camera matrices")
    rot = opencv_extrinsics(extrinsics, convention)[:, :3, :3]
    if not np.allclose(rot @ np.transpose(rot, (0, 2, 1)), np.eye(3), atol=1e-6):
        raise _fail(path, "extrinsics rotations are not orthonormal")
    pts, views = [], []
    for d, k, t in zip(depths, intrinsics, extrinsics):
        p, _ = backproject(d * depth_scale, k, t, convention)
        pts.append(p)
        views.append(np.broadcast_to(np.asarray(t)[:3, 3], p.shape))
    points, viewpoints = np.concatenate(pts), np.concatenate(views)
    if len(points) < _pc.MIN_POINTS:
        raise _fail(path, f"{len(points)} pixels with depth (need at least {_pc.MIN_POINTS})")
    points, viewpoints = _voxel_thin(points, viewpoints, voxel_m)
    return points, _pc.estimate_normals(points, viewpoints=viewpoints)


def load_object_from_depth(depths, intrinsics, extrinsics, *, depth_scale: float = 1.0,
                           convention: str = "opencv", voxel_m: float | None = DEFAULT_VOXEL_M,
                           name: str = "depth", path: str | os.PathLike = "<depth>",
                           **kwargs) -> _pc.SensedObject:
    """The grasp object seen in V depth images (:func:`fuse_depths`, then
    :func:`graspd_jax.pointcloud.object_from_points`; ``kwargs`` go there: ``resolution``,
    ``num_surface``, ``geometry``, ``decomposition``, ``cache_dir``, ``ground_truth``, ...).
    Grasps are in the world frame of the extrinsics."""
    points, normals = fuse_depths(depths, intrinsics, extrinsics, convention=convention,
                                  depth_scale=depth_scale, voxel_m=voxel_m, path=path)
    return _pc.object_from_points(points, normals, name=name, path=path, **kwargs)


def _read_depth_image(path: Path) -> np.ndarray:
    if not path.is_file():
        raise _fail(path, "depth image not found")
    if path.suffix.lower() == ".npy":
        return np.asarray(np.load(path, allow_pickle=False), np.float64)
    if path.suffix.lower() != ".png":
        raise _fail(path, f"depth images are 16-bit .png or .npy, got {path.suffix!r}")
    from PIL import Image

    with Image.open(path) as im:
        if im.mode not in ("I;16", "I;16B", "I", "L"):
            raise _fail(path, f"not a single-channel depth PNG (mode {im.mode})")
        return np.asarray(im, dtype=np.float64)


def read_views(folder: str | os.PathLike) -> dict:
    """Parses ``<folder>/views.json`` and the depth images it names.

    Returns:
      dict with ``depths`` (list of (H,W) metres), ``intrinsics`` ((V,3,3)),
      ``extrinsics`` ((V,4,4)), ``convention``, ``gt_mesh`` (Path or None).
    """
    folder = Path(folder)
    spec_path = folder / VIEWS_FILE
    try:
        spec = json.loads(spec_path.read_text())
    except FileNotFoundError:
        raise _fail(spec_path, "not found") from None
    except (OSError, ValueError) as e:
        raise _fail(spec_path, f"unreadable JSON: {e}") from None
    missing = [k for k in ("intrinsics", "extrinsics", "views") if k not in spec]
    if missing:
        raise _fail(spec_path, f"missing keys: {', '.join(missing)}")
    convention = spec.get("convention", "opencv")
    if convention not in CONVENTIONS:
        raise _fail(spec_path, f"convention must be one of {CONVENTIONS}, got {convention!r}")
    views = [folder / v for v in spec["views"]]
    depths = []
    for v in views:
        scale = spec.get("depth_scale", 1.0 if v.suffix.lower() == ".npy" else 0.001)
        depths.append(_read_depth_image(v) * float(scale))
    try:
        k = np.asarray(spec["intrinsics"], np.float64)
        t = np.asarray(spec["extrinsics"], np.float64)
    except (TypeError, ValueError) as e:
        raise _fail(spec_path, f"camera matrices are not numeric arrays: {e}") from None
    if k.shape == (3, 3):
        k = np.broadcast_to(k, (len(views), 3, 3))
    if k.shape != (len(views), 3, 3) or t.shape != (len(views), 4, 4):
        raise _fail(spec_path, f"{len(views)} views need intrinsics 3x3 or per view and one "
                               f"4x4 extrinsic each, got {k.shape} and {t.shape}")
    gt = spec.get("gt_mesh")
    return dict(depths=depths, intrinsics=k, extrinsics=t, convention=convention,
                gt_mesh=(folder / gt) if gt else None, spec_path=spec_path)


def load_depth_folder(folder: str | os.PathLike, scale: float = 1.0, *,
                      voxel_m: float | None = DEFAULT_VOXEL_M, **kwargs) -> _pc.SensedObject:
    """The object of a depth folder (see the module docstring), with its ground truth loaded
    (``load_object(gt_mesh, scale, ...)``, same input frame) when ``views.json`` names one.

    ``scale`` multiplies world coordinates (fused points and the ground-truth mesh alike);
    ``kwargs`` as :func:`graspd_jax.objects.load_object` (``resolution``, ``num_surface``,
    ``geometry``, ``decomposition``, ``cache_dir``).
    """
    folder = Path(folder)
    views = read_views(folder)
    points, normals = fuse_depths(views["depths"], views["intrinsics"], views["extrinsics"],
                                  convention=views["convention"], voxel_m=voxel_m,
                                  path=views["spec_path"])
    gt = None
    if views["gt_mesh"] is not None:
        gt = _objects.load_object(views["gt_mesh"], scale, **kwargs)
    return _pc.object_from_points(points * scale, normals, name=folder.name,
                                  path=str(folder.absolute()), ground_truth=gt, scale=scale,
                                  **kwargs)


def is_sensed_input(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a depth folder (holds ``views.json``) or a point-cloud file."""
    p = Path(path)
    return (p / VIEWS_FILE).is_file() if p.is_dir() else _pc.is_point_cloud(p)


def load_sensed(path: str | os.PathLike, scale: float = 1.0, *, size: float | None = None,
                **kwargs) -> _pc.SensedObject:
    """:func:`load_depth_folder` or :func:`graspd_jax.pointcloud.load_point_cloud_object`."""
    if Path(path).is_dir():
        if size is not None:
            raise _fail(path, "size is not supported for depth folders (the frame is the "
                              "cameras' world frame); use scale")
        return load_depth_folder(path, scale, **kwargs)
    return _pc.load_point_cloud_object(path, scale, size=size, **kwargs)
