"""Objects from point clouds: read, estimate normals, SDF straight from the points, surface.

What a depth camera gives is points on the visible surface, not a watertight mesh. This module
turns oriented points into the same :class:`graspd_jax.objects.GraspObject` a mesh gives:

* **Sign**: libigl's fast winding number of an oriented point cloud (Barill et al. 2018,
  ``igl.fast_winding_number(P, N, A, Q)``), with per-point areas ``A = pi r_k^2 / k``
  (``r_k``: distance to the k-th nearest neighbour, so the areas sum to the sampled surface
  area for uniform sampling). A query is **inside where w > 1/2**.
* **Magnitude**: distance to the nearest *splat*: a disk of radius ``SPLAT_RADIUS_FACTOR r_k``
  centred at a point,
  perpendicular to its normal, minimised over the ``SPLAT_NEIGHBOURS`` nearest points. On a
  plane it is the exact point-to-plane distance (no ripple between points, unlike the distance
  to the nearest point); far from the cloud it tends to the distance to the nearest point.
  Outside a sharp edge the splats overhang it by up to their radius (the distance there is
  underestimated by at most that); the factor 1/2 balances that against the gaps between
  random samples (on a box sampled at ~3 mm the error stays below 3 mm, on a sphere 0.3 mm).
* **Surface** for the evaluator (collision, metrics, convex decomposition): marching cubes of
  that grid at level 0 with ``igl.marching_cubes`` (libigl is already locked for the SDF;
  scikit-image is not in the lock and open3d would add hundreds of MB for one function).

**Partial clouds** (one side seen). The winding number of an open oriented surface jumps by 1
across it and is harmonic elsewhere, and its level set w = 1/2 is the surface spanning the
cloud's rim. So behind a visible cap the solid ends on that spanning surface: a hemisphere seen
from outside becomes the half ball (w -> 1/2 on the cut disk), a single flat face becomes a
sliver of zero thickness (w ~ 1/2 right behind it, not inside), and nothing is invented behind
the rim. Points behind the visible surface farther than the spanning surface are outside
(w < 1/2) and get a positive distance to the cloud. Tests: ``tests/test_pointcloud.py``.

Frames: the cloud's coordinates (times ``scale``) are the *input frame*; as for meshes the
internal frame is centred on the reconstructed surface's bounding box (``mesh.offset``).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import igl
import jax.numpy as jnp
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from graspd_jax import decomposition as _decomposition
from graspd_jax import objects as _objects
from graspd_jax import sdf as _sdf
from graspd_jax import solid as _solid

POINT_CLOUD_EXTENSIONS = (".ply", ".pcd", ".xyz", ".npy")
"""Files read as point clouds (a ``.ply`` only when it has no faces)."""
DISCOVERED_EXTENSIONS = (".pcd", ".xyz")
"""Point-cloud extensions a folder sweep picks up (``.npy`` only when named explicitly)."""
NORMAL_NEIGHBOURS = 16
"""Nearest neighbours of the PCA normal estimate."""
AREA_NEIGHBOURS = 8
"""k of the per-point area ``pi r_k^2 / k`` and of the splat radius ``r_k``."""
SPLAT_NEIGHBOURS = 4
"""Nearest points whose splats the distance magnitude is minimised over."""
SPLAT_RADIUS_FACTOR = 0.5
"""Splat radius as a fraction of ``r_k`` (k = ``AREA_NEIGHBOURS``)."""
MIN_POINTS = 32
"""Fewest points accepted."""
INSIDE_WINDING = 0.5
"""Inside where the point-cloud winding number exceeds this."""
TRUTH_NEAR_M = 0.005
"""A sensed point is on the ground truth when within this of its surface, metres."""
TRUTH_MIN_ON = 0.5
"""Least fraction of the sensed points on the ground truth's surface: below it the two are not
in one frame. Measured on a ray-cast 6 x 8 x 10 cm box, 4 views: 100 % (depth noise sigma 1
mm), 99 % (3 mm); its truth shifted 4 cm along a face 17 % (what stays coplanar), 2 cm along
each axis 10 %."""


class PointCloudError(_objects.MeshError):
    """A point-cloud file that cannot be used; the message is ``"<path>: <reason>"``."""


def _fail(path, reason: str) -> PointCloudError:
    return PointCloudError(f"{os.fspath(path)}: {' '.join(str(reason).split())}")


# --------------------------------------------------------------------------- reading


def ply_has_faces(path: str | os.PathLike) -> bool:
    """Whether a PLY header declares a non-empty ``face`` element (False for point clouds)."""
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    end = head.find(b"end_header")
    for line in head[: end if end >= 0 else len(head)].splitlines():
        words = line.split()
        if len(words) == 3 and words[0] == b"element" and words[1] == b"face":
            return int(words[2]) > 0
    return False


def is_point_cloud(path: str | os.PathLike) -> bool:
    """Whether ``load_object`` reads ``path`` as a point cloud (a faceless ``.ply``, ``.pcd``,
    ``.xyz``, ``.npy``)."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in POINT_CLOUD_EXTENSIONS or not p.is_file():
        return False
    if ext == ".ply":
        try:
            return not ply_has_faces(p)
        except (OSError, ValueError):
            return False
    return True


def _split_columns(path, data: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] not in (3, 6):
        raise _fail(path, f"expected (N,3) points or (N,6) points+normals, got {data.shape}")
    return data[:, :3], (data[:, 3:] if data.shape[1] == 6 else None)


def _read_pcd(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    text = path.read_bytes()
    fields, count, data_at = None, None, None
    lines = text.split(b"\n")
    for i, line in enumerate(lines):
        words = line.decode("latin-1").split()
        if not words or words[0].startswith("#"):
            continue
        key = words[0].upper()
        if key == "FIELDS":
            fields = [w.lower() for w in words[1:]]
        elif key == "POINTS":
            count = int(words[1])
        elif key == "DATA":
            if words[1:] != ["ascii"]:
                raise _fail(path, f"only ASCII PCD is read, got DATA {' '.join(words[1:])}")
            data_at = i + 1
            break
    if fields is None or data_at is None:
        raise _fail(path, "not a PCD file (no FIELDS / DATA header)")
    if not {"x", "y", "z"} <= set(fields):
        raise _fail(path, f"PCD has no x y z fields (fields: {' '.join(fields)})")
    rows = np.loadtxt([ln.decode("latin-1") for ln in lines[data_at:] if ln.strip()],
                      ndmin=2)
    if rows.shape[1] != len(fields):
        raise _fail(path, f"PCD rows have {rows.shape[1]} values, header names {len(fields)}")
    if count is not None and len(rows) != count:
        raise _fail(path, f"PCD header says {count} points, file has {len(rows)}")
    col = {f: rows[:, fields.index(f)] for f in fields}
    points = np.stack([col["x"], col["y"], col["z"]], axis=1)
    keys = ("normal_x", "normal_y", "normal_z")
    normals = np.stack([col[k] for k in keys], axis=1) if set(keys) <= set(fields) else None
    return points, normals


def _read_ply(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    geom = trimesh.load(path, file_type="ply", process=False)
    vertex = geom.metadata.get("_ply_raw", {}).get("vertex", {}).get("data", {})
    if not isinstance(vertex, dict) or not {"x", "y", "z"} <= set(vertex):
        raise _fail(path, "PLY has no vertex x y z properties")
    points = np.stack([np.asarray(vertex[k], np.float64).ravel() for k in "xyz"], axis=1)
    normals = None
    if {"nx", "ny", "nz"} <= set(vertex):
        normals = np.stack([np.asarray(vertex[k], np.float64).ravel()
                            for k in ("nx", "ny", "nz")], axis=1)
    return points, normals


def read_point_cloud(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Reads points (and normals when the file has them).

    Formats: PLY without faces (``nx ny nz`` vertex properties are normals), ASCII PCD
    (``normal_x normal_y normal_z`` fields), ``.xyz`` text (3 or 6 columns), ``.npy``
    (N,3) or (N,6).

    Returns:
      points (N,3) float64 in the file's units; normals (N,3) float64 or None.

    Raises:
      PointCloudError: missing/unreadable file, unknown extension, wrong columns, fewer than
        ``MIN_POINTS`` finite points, non-finite or zero normals.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if not p.is_file():
        raise _fail(path, "file not found" if not p.exists() else "not a regular file")
    if ext not in POINT_CLOUD_EXTENSIONS:
        raise _fail(path, f"unsupported point-cloud extension {p.suffix!r} "
                          f"(supported: {', '.join(POINT_CLOUD_EXTENSIONS)})")
    try:
        if ext == ".npy":
            points, normals = _split_columns(path, np.load(p, allow_pickle=False))
        elif ext == ".xyz":
            points, normals = _split_columns(path, np.loadtxt(p, ndmin=2))
        elif ext == ".pcd":
            points, normals = _read_pcd(p)
        else:
            points, normals = _read_ply(p)
    except PointCloudError:
        raise
    except Exception as e:  # parsers raise many types on junk input
        raise _fail(path, f"cannot parse as {ext[1:].upper()} point cloud: "
                          f"{type(e).__name__}: {e}") from None
    return check_points(path, points, normals)


def check_points(path, points, normals=None) -> tuple[np.ndarray, np.ndarray | None]:
    """Validates points (N,3) and optional normals (N,3); returns them as float64 with the
    normals unit length. ``path`` only names the source in errors."""
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise _fail(path, f"points must be (N,3), got {points.shape}")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise _fail(path, f"non-finite point coordinates ({int(bad.sum())} of {len(points)})")
    if len(points) < MIN_POINTS:
        raise _fail(path, f"{len(points)} points (need at least {MIN_POINTS})")
    if normals is not None:
        normals = np.asarray(normals, np.float64)
        if normals.shape != points.shape:
            raise _fail(path, f"normals {normals.shape} do not match points {points.shape}")
        norm = np.linalg.norm(normals, axis=1)
        if not (np.isfinite(norm).all() and (norm > 0).all()):
            raise _fail(path, "non-finite or zero normals")
        normals = normals / norm[:, None]
    return points, normals


# --------------------------------------------------------------------------- normals, areas


def estimate_normals(points: np.ndarray, *, k: int = NORMAL_NEIGHBOURS,
                     viewpoints: np.ndarray | None = None) -> np.ndarray:
    """Unit normals by PCA over the k nearest neighbours, consistently oriented, (N,3).

    Args:
      points: (N,3) metres.
      k: neighbours of the local plane fit.
      viewpoints: (N,3) or (3,) camera centres that saw each point: normals are turned
        towards them (right for any shape seen by that camera). None: turned away from the
        centroid (right for star-shaped closed clouds, e.g. convex objects).
    """
    points = np.asarray(points, np.float64)
    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nbr = points[idx] - points[idx].mean(axis=1, keepdims=True)  # (N,k,3)
    cov = np.einsum("nki,nkj->nij", nbr, nbr)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]  # eigenvector of the smallest eigenvalue
    towards = (np.broadcast_to(viewpoints, points.shape) - points if viewpoints is not None
               else points - points.mean(axis=0))
    flip = np.einsum("ij,ij->i", normals, towards) < 0
    return np.where(flip[:, None], -normals, normals)


def splat_radius(points: np.ndarray, k: int = AREA_NEIGHBOURS) -> np.ndarray:
    """Distance to the k-th nearest other point, (N,): the local sample spacing scale."""
    k = min(k, len(points) - 1)
    d, _ = cKDTree(points).query(points, k=k + 1)
    return d[:, -1]


def point_areas(points: np.ndarray, k: int = AREA_NEIGHBOURS) -> np.ndarray:
    """Surface area each point stands for, ``pi r_k^2 / k``, (N,) square metres."""
    return np.pi * splat_radius(points, k) ** 2 / min(k, len(points) - 1)


# --------------------------------------------------------------------------- distance


@dataclass(frozen=True, eq=False)
class OrientedCloud:
    """Oriented points and what the distance queries need (numpy, metres).

    Attributes:
      points: (N,3); normals: (N,3) unit, outward; areas: (N,) m^2; radius: (N,) splat radii
      (``SPLAT_RADIUS_FACTOR r_k``), metres.
    """

    points: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    radius: np.ndarray

    @classmethod
    def build(cls, points, normals) -> OrientedCloud:
        points = np.ascontiguousarray(points, np.float64)
        radius = splat_radius(points)
        return cls(points, np.ascontiguousarray(normals, np.float64),
                   np.pi * radius ** 2 / min(AREA_NEIGHBOURS, len(points) - 1),
                   SPLAT_RADIUS_FACTOR * radius)

    def winding(self, x) -> np.ndarray:
        """Point-cloud fast winding number at query points, (M,)."""
        return igl.fast_winding_number(self.points, self.normals, self.areas,
                                       np.ascontiguousarray(np.reshape(x, (-1, 3)), np.float64))

    def unsigned(self, x) -> np.ndarray:
        """Distance to the nearest splat (see the module docstring), (M,) metres."""
        x = np.reshape(np.asarray(x, np.float64), (-1, 3))
        k = min(SPLAT_NEIGHBOURS, len(self.points))
        _, idx = cKDTree(self.points).query(x, k=k)
        idx = idx.reshape(len(x), k)
        rel = x[:, None, :] - self.points[idx]  # (M,k,3)
        normal = np.einsum("mki,mki->mk", rel, self.normals[idx])
        tangential = np.sqrt(np.maximum(np.einsum("mki,mki->mk", rel, rel) - normal ** 2, 0))
        gap = np.maximum(tangential - self.radius[idx], 0.0)
        return np.sqrt(gap ** 2 + normal ** 2).min(axis=1)

    def signed_distance(self, x) -> np.ndarray:
        """Splat distance, negative where the winding number exceeds ``INSIDE_WINDING``, (M,)."""
        inside = self.winding(x) > INSIDE_WINDING
        d = self.unsigned(x)
        return np.where(inside, -d, d)


def _grid_nodes(lo, hi, resolution):
    spacing = (hi - lo) / (resolution - 1)
    axes = [lo[a] + spacing[a] * np.arange(resolution) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3), spacing


def marching_cubes(grid: np.ndarray, lo: np.ndarray, spacing: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Zero level set of an (R,R,R) grid (``grid[i,j,k]`` at ``lo + (i,j,k) * spacing``) as a
    triangle mesh with outward winding (libigl's marching cubes), vertices (V,3), faces (F,3)."""
    res = grid.shape
    nodes, _ = _grid_nodes(lo, lo + spacing * (np.asarray(res) - 1), res[0])
    # libigl wants x fastest: S(x + y nx + z nx ny); our nodes are z fastest (C order)
    order = np.arange(grid.size).reshape(res).ravel(order="F")
    v, f, _ = igl.marching_cubes(np.ascontiguousarray(grid.ravel()[order], np.float64),
                                 np.ascontiguousarray(nodes[order]), *res, 0.0)
    tm = trimesh.Trimesh(v, f, process=True, validate=False)
    if len(tm.faces) and tm.is_watertight and tm.volume < 0:
        tm.invert()
    return np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64)


# --------------------------------------------------------------------------- object


@dataclass(frozen=True, eq=False)
class SensedObject(_objects.GraspObject):
    """A :class:`GraspObject` built from sensed points.

    Extra attributes:
      cloud: the :class:`OrientedCloud` (input frame, metres).
      ground_truth: the true object (same input frame) to evaluate grasps on, or None.
    """

    cloud: OrientedCloud | None = None
    ground_truth: _objects.GraspObject | None = None


def points_on_truth_fraction(points: np.ndarray, truth: _objects.GraspObject,
                              near: float = TRUTH_NEAR_M) -> float:
    """Fraction of the sensed points within ``near`` of the true mesh's surface.

    Args:
      points: (N,3) sensed points, input frame, metres.
      truth: the ground-truth object (``mesh.vertices`` internal frame, plus ``mesh.offset``
        in the input frame).
      near: metres.
    """
    verts = np.asarray(truth.mesh.vertices, np.float64) + np.asarray(truth.mesh.offset)
    faces = np.asarray(truth.mesh.faces, np.int64)
    sq, _, _ = igl.point_mesh_squared_distance(np.asarray(points, np.float64), verts, faces)
    return float(np.mean(np.sqrt(np.maximum(sq, 0.0)) <= near))


def object_from_points(
    points: np.ndarray,
    normals: np.ndarray | None = None,
    *,
    name: str = "cloud",
    path: str | os.PathLike = "<points>",
    viewpoints: np.ndarray | None = None,
    resolution: int = 64,
    num_surface: int = 512,
    padding: float = 0.04,
    geometry: str = "union",
    decomposition: _decomposition.DecompositionConfig | None = None,
    cache_dir: str | os.PathLike | None = None,
    ground_truth: _objects.GraspObject | None = None,
    digest: str | None = None,
    scale: float = 1.0,
) -> SensedObject:
    """The grasp object of an oriented point cloud (see the module docstring).

    Args:
      points: (N,3) metres, input frame.
      normals: (N,3) outward normals, or None to estimate them (:func:`estimate_normals`).
      name, path: how the object is named (``mesh.name`` / ``mesh.path``) and errors start.
      viewpoints: (N,3) or (3,) camera centres for orienting estimated normals.
      resolution: grid nodes per axis R.
      num_surface: surface samples K (of the solid of ``geometry``).
      padding: grid margin around the points, metres.
      geometry: ``"union"`` (reconstruction ∪ its convex pieces), ``"mesh"``, ``"parts"``.
      decomposition: convex-decomposition parameters of the reconstructed surface.
      cache_dir: as :func:`graspd_jax.objects.load_object` (decompositions only; the point
        grid is recomputed: one fast-winding and one k-d tree query per node).
      ground_truth: the true object to evaluate on, kept on the result. It must be where the
        points are: under :data:`TRUTH_MIN_ON` of the points within :data:`TRUTH_NEAR_M` of
        its surface is an error (frames or units differ); the fraction is reported as
        ``geometry_report["points_on_truth_fraction"]``.
      digest: ``mesh.sha256`` (default: sha256 of the points and normals).
      scale: recorded as ``mesh.scale`` (the factor already applied to the points).

    Returns:
      :class:`SensedObject`: ``mesh`` is the marching-cubes surface (internal frame, centred
      on its bounding box, ``offset`` back to the input frame), ``sdf`` the point grid (in
      the union with the convex pieces for ``"union"``), ``collision_parts`` the pieces.
    """
    if geometry not in _solid.GEOMETRIES:
        raise ValueError(f"geometry must be one of {_solid.GEOMETRIES}, got {geometry!r}")
    points, normals = check_points(path, points, normals)
    lo_pts, hi_pts = points.min(0), points.max(0)
    diagonal = float(np.linalg.norm(hi_pts - lo_pts))
    if not _objects.MIN_DIAGONAL_M <= diagonal <= _objects.MAX_DIAGONAL_M:
        raise _fail(path, f"bounding-box diagonal {diagonal:.4g} m outside "
                          f"[{_objects.MIN_DIAGONAL_M:g}, {_objects.MAX_DIAGONAL_M:g}] m "
                          "(wrong scale?)")
    on_truth = None
    if ground_truth is not None:
        on_truth = points_on_truth_fraction(points, ground_truth)
        if on_truth < TRUTH_MIN_ON:
            raise _fail(path, f"the ground-truth mesh {ground_truth.mesh.path} is not where the "
                              f"points are: {on_truth:.0%} of the points within "
                              f"{TRUTH_NEAR_M * 1e3:g} mm of its surface (at least "
                              f"{TRUTH_MIN_ON:.0%} expected); different frames or units?")
    if normals is None:
        normals = estimate_normals(points, viewpoints=viewpoints)
    cloud = OrientedCloud.build(points, normals)
    nodes, spacing = _grid_nodes(lo_pts - padding, hi_pts + padding, resolution)
    grid = cloud.signed_distance(nodes).reshape((resolution,) * 3)
    verts, faces = marching_cubes(grid, lo_pts - padding, spacing)
    if len(faces) < _objects.MIN_FACES:
        raise _fail(path, "no enclosed volume: the winding number exceeds 1/2 nowhere "
                          "(normals pointing inwards, or a flat cloud?)")
    centre = 0.5 * (verts.min(0) + verts.max(0))
    tm = trimesh.Trimesh(verts, faces, process=False)
    if digest is None:
        h = hashlib.sha256(points.tobytes())
        h.update(normals.tobytes())
        digest = h.hexdigest()
    mesh = _objects.Mesh(
        vertices=np.ascontiguousarray(verts - centre), faces=faces, offset=centre,
        scale=float(scale), name=name, path=str(path), sha256=digest,
        watertight=bool(tm.is_watertight))
    parts_dir = Path(cache_dir).expanduser() / "coacd" if cache_dir is not None else None
    parts = _decomposition.collision_parts(mesh, decomposition, cache_dir=parts_dir)
    solid = _solid.Solid(mesh, _solid.convex_pieces(parts), geometry)
    internal_nodes = nodes - centre
    if geometry == "union":
        values = _solid.pieces_distance(solid.pieces, internal_nodes, upper=grid.ravel())
    elif geometry == "parts":
        values = _solid.pieces_distance(solid.pieces, internal_nodes)
    else:
        values = grid.ravel()
    surface, surface_normals = solid.sample_surface(num_surface)
    sdf = _sdf.ObjectSDF(
        grid=jnp.asarray(values.reshape((resolution,) * 3), jnp.float32),
        lo=jnp.asarray(lo_pts - padding - centre, jnp.float32),
        spacing=jnp.asarray(spacing, jnp.float32),
        surface=jnp.asarray(surface, jnp.float32),
        surface_normals=jnp.asarray(surface_normals, jnp.float32),
        edges=jnp.asarray(solid.sample_edges(_sdf.EDGE_SAMPLES), jnp.float32))
    report = solid.report()
    report.update(source="points", num_points=int(len(points)),
                  splat_radius_median_mm=float(np.median(cloud.radius) * 1e3))
    if on_truth is not None:
        report.update(points_on_truth_fraction=on_truth)
    return SensedObject(mesh=mesh, sdf=sdf, geometry=geometry,
                        collision_parts=solid.pieces.parts, geometry_report=report, solid=solid,
                        cloud=cloud, ground_truth=ground_truth)


def load_point_cloud_object(path: str | os.PathLike, scale: float = 1.0, *,
                            size: float | None = None, **kwargs) -> SensedObject:
    """:func:`object_from_points` of a point-cloud file (:func:`read_point_cloud`), its
    coordinates times ``scale`` (or rescaled to the bounding-box diagonal ``size``, metres)."""
    points, normals = read_point_cloud(path)
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0):
        raise _fail(path, f"scale must be a positive finite number, got {scale!r}")
    if size is not None:
        if scale != 1.0:
            raise _fail(path, f"give either size ({size:g} m) or scale ({scale:g}), not both")
        scale = float(size) / float(np.linalg.norm(np.ptp(points, axis=0)))
    h = hashlib.sha256(Path(path).read_bytes())
    h.update(f"scale={scale!r}".encode())
    return object_from_points(points * scale, normals, name=Path(path).stem,
                              path=str(Path(path).absolute()), digest=h.hexdigest(), scale=scale,
                              **kwargs)
