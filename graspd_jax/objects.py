"""Object meshes: load, validate, clean and centre; the object a grasp is planned on.

A :class:`Mesh` lives in the *internal frame*: metres (after ``scale``), translated so the
centre of its axis-aligned bounding box is at the origin. ``offset`` undoes that:
``input_frame = internal + offset``, where the input frame is the file's coordinates times the
applied scale (also when the scale comes from a requested ``size``). Every way a file can be
unusable raises :class:`MeshError` with a one-line message ``"<path>: <reason>"``.

:func:`load_object` also decomposes the mesh into the convex pieces the simulator collides
(:mod:`graspd_jax.decomposition`, cached) and builds the signed-distance grid of the solid
the optimiser sees (:mod:`graspd_jax.solid`: by default the mesh ∪ those pieces).
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from graspd_jax import decomposition as _decomposition
from graspd_jax import sdf as _sdf
from graspd_jax import solid as _solid
from graspd_jax.config import ObjectConfig

SUPPORTED_EXTENSIONS = (".obj", ".stl", ".ply", ".off", ".glb")
_TEXT_FORMATS = (".obj", ".off")
MAX_DIAGONAL_M = 1.0
"""Largest accepted bounding-box diagonal after scale (a household object), metres."""
MIN_DIAGONAL_M = 0.005
"""Smallest accepted bounding-box diagonal after scale, metres."""
MIN_THICKNESS_M = 0.001
"""Smallest accepted thickness of the oriented bounding box after scale, metres."""
MIN_FACES = 4
"""Fewest non-degenerate faces a closed-ish solid can have (a tetrahedron)."""
THICKNESS_SAMPLE = 2000
"""Most vertices used to orient the box of the flatness check."""
DEGENERATE_HEIGHT_M = 1e-9
"""Faces whose smallest height is below this (after scale) are dropped as degenerate."""


class MeshError(ValueError):
    """A mesh file that cannot be used; the message is ``"<path>: <reason>"``."""


@dataclass(frozen=True)
class Mesh:
    """A validated triangle mesh in the internal frame (numpy; not a pytree).

    Attributes:
      vertices: (V,3) float64 positions, metres, bounding-box centre at the origin.
      faces: (F,3) int64 vertex indices, no degenerate or duplicate faces.
      offset: (3,) float64; a point in the input file's frame (after scale) is
        ``internal + offset``.
      scale: factor applied to the file's coordinates to get metres (the one derived from
        ``size`` when a size was requested).
      name: file stem.
      path: absolute path of the file.
      sha256: hex digest of the file bytes and the scale.
      watertight: whether every edge is shared by exactly two faces.
    """

    vertices: np.ndarray
    faces: np.ndarray
    offset: np.ndarray
    scale: float
    name: str
    path: str
    sha256: str
    watertight: bool

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal, metres."""
        return float(np.linalg.norm(np.ptp(self.vertices, axis=0)))


@dataclass(frozen=True, eq=False)
class GraspObject:
    """What :func:`load_object` returns: the mesh, its collision pieces and the SDF grid.

    Attributes:
      mesh: the validated mesh (internal frame).
      sdf: the :class:`graspd_jax.sdf.ObjectSDF` of the solid chosen by ``geometry``
        (same frame).
      geometry: ``"union"`` (mesh ∪ collision pieces), ``"mesh"`` or ``"parts"``: what ``sdf``
        and :func:`surface_distance` describe.
      collision_parts: (V_i,3) float64 vertex arrays (internal frame), each collided by the
        simulator as its convex hull; None for objects built without them (the evaluator then
        decomposes with its own parameters).
      geometry_report: how the simulated shape deviates from the mesh
        (:meth:`graspd_jax.solid.Solid.report`: ``num_parts``, ``bulge_max_mm``,
        ``bulge_mean_mm``, ``mesh_outside_parts_max_mm``, ``volume_mesh_cm3``,
        ``volume_parts_cm3``, ``volume_union_cm3``, ``volume_excess_pct``, ``geometry``).
      solid: the numpy-side :class:`graspd_jax.solid.Solid` (exact distances); None with
        ``collision_parts`` None.
    """

    mesh: Mesh
    sdf: _sdf.ObjectSDF
    geometry: str = "mesh"
    collision_parts: tuple[np.ndarray, ...] | None = None
    geometry_report: dict = field(default_factory=dict)
    solid: _solid.Solid | None = field(default=None, repr=False)


def _fail(path: str | os.PathLike, reason: str) -> MeshError:
    reason = " ".join(str(reason).split())  # one line
    return MeshError(f"{os.fspath(path)}: {reason}")


def _read_bytes(path: str | os.PathLike) -> bytes:
    """Reads a mesh file, turning every file-system problem into a MeshError."""
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise _fail(path, "symlink loop") from None
        if e.errno == errno.ENOENT:
            if p.is_symlink():
                raise _fail(path, "broken symlink (target does not exist)") from None
            raise _fail(path, "file not found") from None
        raise _fail(path, f"cannot access file: {e.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise _fail(path, "is a directory, not a mesh file")
    if not stat.S_ISREG(st.st_mode):
        raise _fail(path, "not a regular file")
    ext = p.suffix.lower()
    if ext not in SUPPORTED_EXTENSIONS:
        supported = ", ".join(SUPPORTED_EXTENSIONS)
        raise _fail(path, f"unsupported extension {p.suffix!r} (supported: {supported})")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise _fail(path, f"cannot read file: {e.strerror}") from None
    if not data:
        raise _fail(path, "empty file (0 bytes)")
    return data


def _parse(path: str | os.PathLike, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Parses file bytes into raw (vertices, faces), scenes concatenated."""
    ext = Path(path).suffix.lower()
    kind = ext[1:].upper()
    if ext in _TEXT_FORMATS:
        if b"\x00" in data:
            raise _fail(path, f"unreadable: binary data in a text {kind} file")
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:  # legacy 8-bit text: names may be garbled, numbers are not
            data = data.decode("latin-1").encode("utf-8")
    try:
        geom = trimesh.load(io.BytesIO(data), file_type=ext[1:], force="mesh", process=False)
    except (UnicodeError, ImportError):  # text fallback of a binary format met binary junk
        raise _fail(path, f"unreadable: not a valid {kind} file (binary junk?)") from None
    except Exception as e:  # trimesh raises many types on junk input
        raise _fail(path, f"cannot parse as {kind}: {type(e).__name__}: {e}") from None
    if not isinstance(geom, trimesh.Trimesh):
        raise _fail(path, f"no triangle mesh in file (got {type(geom).__name__})")
    vertices = np.asarray(geom.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(geom.faces, dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def _thickness(vertices: np.ndarray) -> float:
    """Smallest extent of an oriented bounding box of the points, metres.

    The box orientation comes from trimesh's minimum-volume oriented box of at most
    ``THICKNESS_SAMPLE`` of the points (its cost grows with the hull size); the extents are
    then measured on all points, so the box always contains the whole mesh.
    """
    sample = vertices
    if len(vertices) > THICKNESS_SAMPLE:
        pick = np.random.default_rng(0).choice(len(vertices), THICKNESS_SAMPLE, replace=False)
        sample = vertices[pick]
    try:
        to_origin, _ = trimesh.bounds.oriented_bounds(sample)
        rotation = to_origin[:3, :3]
    except Exception:  # qhull fails on coplanar / collinear points: principal axes instead
        _, _, rotation = np.linalg.svd(sample - sample.mean(axis=0), full_matrices=False)
    return float(np.min(np.ptp(vertices @ rotation.T, axis=0)))


def load_mesh(path: str | os.PathLike, scale: float = 1.0, size: float | None = None) -> Mesh:
    """Loads, validates, cleans and centres a triangle mesh.

    Formats: OBJ, STL, PLY, OFF, GLB (scenes are concatenated with their transforms).
    Cleaning merges duplicate vertices, drops degenerate and duplicate faces and
    unreferenced vertices; a closed mesh with inverted winding is flipped. Non-watertight
    meshes are accepted (``watertight=False``; signs then come from the winding number).

    Args:
      path: mesh file.
      scale: factor from file units to metres (0.001 for millimetres).
      size: if given, the bounding-box diagonal in metres to rescale the cleaned mesh to;
        the scale that achieves it is applied and recorded in ``Mesh.scale``. Excludes a
        ``scale`` other than 1.

    Returns:
      The :class:`Mesh` in the internal frame (bounding-box centre at the origin).

    Raises:
      MeshError: missing file, directory, symlink loop, unsupported extension, unparsable
        bytes, no faces, non-finite vertices, fewer than ``MIN_FACES`` non-degenerate faces,
        zero area, bounding-box diagonal outside [``MIN_DIAGONAL_M``, ``MAX_DIAGONAL_M``],
        oriented-bounding-box thickness below ``MIN_THICKNESS_M``, ``size`` with a scale
        other than 1, ``size`` not positive and finite.
    """
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0):
        raise _fail(path, f"scale must be a positive finite number, got {scale!r}")
    if size is not None:
        size = float(size)
        if not (np.isfinite(size) and size > 0):
            raise _fail(path, f"size must be a positive finite diagonal in metres, got {size!r}")
        if scale != 1.0:
            raise _fail(path, f"give either size ({size:g} m) or scale ({scale:g}), not both")
        if not MIN_DIAGONAL_M <= size <= MAX_DIAGONAL_M:
            raise _fail(path, f"size {size:g} m outside [{MIN_DIAGONAL_M:g}, "
                              f"{MAX_DIAGONAL_M:g}] m (bounding-box diagonal in metres)")
    data = _read_bytes(path)
    vertices, faces = _parse(path, data)
    if len(faces) == 0:
        raise _fail(path, "empty mesh (no faces)")
    if len(vertices) == 0 or faces.min() < 0 or faces.max() >= len(vertices):
        raise _fail(path, "face indices out of range of the vertex list")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise _fail(path, f"non-finite vertex coordinates ({int(bad.sum())} of {len(vertices)})")

    mesh = trimesh.Trimesh(vertices * scale, faces, process=True, validate=False)
    mesh.update_faces(mesh.nondegenerate_faces(height=DEGENERATE_HEIGHT_M))
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < MIN_FACES:
        raise _fail(
            path,
            f"degenerate: {len(mesh.faces)} non-degenerate faces (need at least {MIN_FACES})",
        )
    if not mesh.area > 0:
        raise _fail(path, "degenerate: zero surface area")

    lo, hi = mesh.bounds
    diagonal = float(np.linalg.norm(hi - lo))
    if size is not None and diagonal > 0:  # cleaned at scale 1, then rescaled exactly
        factor = size / diagonal
        mesh.apply_scale(factor)
        scale *= factor
        lo, hi = mesh.bounds
        diagonal = float(np.linalg.norm(hi - lo))
    if diagonal > MAX_DIAGONAL_M:
        raise _fail(
            path,
            f"bounding-box diagonal {diagonal:.4g} m > {MAX_DIAGONAL_M} m after scale {scale:g}: "
            "looks like millimetres: pass --scale 0.001",
        )
    if diagonal < MIN_DIAGONAL_M:
        raise _fail(
            path,
            f"bounding-box diagonal {diagonal * 1e3:.3g} mm < {MIN_DIAGONAL_M * 1e3:g} mm after "
            f"scale {scale:g}: too small for a hand (wrong --scale?)",
        )
    thickness = _thickness(np.asarray(mesh.vertices))
    if thickness < MIN_THICKNESS_M:
        raise _fail(
            path,
            f"flat / zero volume: oriented bounding box is {thickness * 1e3:.3g} mm thick "
            f"(< {MIN_THICKNESS_M * 1e3:g} mm) after scale {scale:g}",
        )

    watertight = bool(mesh.is_watertight)
    if watertight and mesh.volume < 0:
        mesh.invert()
    centre = 0.5 * (lo + hi)
    digest = hashlib.sha256(data)
    digest.update(f"scale={scale!r}".encode())
    return Mesh(
        vertices=np.ascontiguousarray(mesh.vertices - centre, dtype=np.float64),
        faces=np.ascontiguousarray(mesh.faces, dtype=np.int64),
        offset=np.asarray(centre, dtype=np.float64),
        scale=scale,
        name=Path(path).stem,
        path=str(Path(path).absolute()),
        sha256=digest.hexdigest(),
        watertight=watertight,
    )


def load_object(
    path: str | os.PathLike,
    scale: float = 1.0,
    *,
    resolution: int = ObjectConfig.resolution,
    cache_dir: str | os.PathLike | None = None,
    num_surface: int = ObjectConfig.num_surface,
    size: float | None = None,
    geometry: str = ObjectConfig.geometry,
    decomposition: _decomposition.DecompositionConfig | None = None,
) -> GraspObject:
    """Loads a mesh, its convex collision pieces and the SDF grid of the solid to optimise on.

    The collision pieces (:func:`graspd_jax.decomposition.collision_parts`: the hull of a
    convex mesh, CoACD pieces otherwise) are computed once here, cached on disk, and kept on
    the object so the evaluator simulates exactly them. The grid, the surface samples and
    :func:`surface_distance` describe the solid chosen by ``geometry``.

    Point clouds (a faceless ``.ply``, ``.pcd``, ``.xyz``, ``.npy``) and multi-view depth
    folders (a folder with ``views.json``) go to :func:`graspd_jax.depth.load_sensed`.

    Args:
      path: mesh file (see :func:`load_mesh`), point cloud or depth folder.
      scale: factor from file units to metres.
      resolution: grid nodes per axis R.
      cache_dir: SDF cache folder (decompositions go in its ``coacd`` sub-folder); default:
        ``<cache root>/sdf`` and ``<cache root>/coacd`` (:mod:`graspd_jax.cache`).
      num_surface: surface samples K.
      size: bounding-box diagonal in metres to rescale the mesh to (excludes ``scale``);
        poses stay in the input file's frame times the applied scale (``mesh.scale``).
      geometry: ``"union"`` (mesh ∪ pieces, default), ``"mesh"`` (the mesh alone; ablation)
        or ``"parts"`` (the pieces alone).
      decomposition: CoACD / convexity parameters (``None``: the defaults).

    Returns:
      :class:`GraspObject` with the mesh, its ``ObjectSDF`` (grid (R,R,R), surface (K,3)),
      ``collision_parts`` and ``geometry_report``.
    """
    if geometry not in _solid.GEOMETRIES:
        raise ValueError(f"geometry must be one of {_solid.GEOMETRIES}, got {geometry!r}")
    from graspd_jax import depth as _depth  # sensed inputs: point clouds, depth folders

    if _depth.is_sensed_input(path):
        return _depth.load_sensed(path, scale, resolution=resolution, cache_dir=cache_dir,
                                  num_surface=num_surface, size=size, geometry=geometry,
                                  decomposition=decomposition)
    mesh = load_mesh(path, scale, size)
    parts_dir = Path(cache_dir).expanduser() / "coacd" if cache_dir is not None else None
    parts = _decomposition.collision_parts(mesh, decomposition, cache_dir=parts_dir)
    solid = _solid.Solid(mesh, _solid.convex_pieces(parts), geometry)
    grid, report = _sdf.build_sdf_and_report(mesh, resolution, cache_dir=cache_dir,
                                             num_surface=num_surface, solid=solid)
    return GraspObject(mesh=mesh, sdf=grid, geometry=geometry,
                       collision_parts=solid.pieces.parts, geometry_report=report, solid=solid)


def object_kwargs(config: ObjectConfig) -> dict:
    """``load_object`` keyword arguments of a :class:`graspd_jax.config.ObjectConfig`:
    ``load_object(path, scale, size=size, **object_kwargs(cfg.object))``."""
    return dict(
        resolution=config.resolution, num_surface=config.num_surface, geometry=config.geometry,
        decomposition=_decomposition.DecompositionConfig(
            convex_tolerance=config.convex_tolerance, coacd_threshold=config.coacd_threshold,
            coacd_max_hulls=config.coacd_max_hulls, coacd_seed=config.coacd_seed))


def surface_distance(obj: GraspObject, x: np.ndarray) -> np.ndarray:
    """Exact signed distance from points to the object's solid (numpy, float64).

    The same solid as ``obj.sdf`` (``obj.geometry``): for ``"union"`` the minimum of the exact
    mesh distance (sign by the exact winding number) and the hulls' exact distances.

    Args:
      obj: the object.
      x: (M,3) points, internal frame.

    Returns:
      (M,) metres, negative inside.
    """
    if obj.solid is None:
        return _sdf.mesh_distance(obj.mesh, x)
    return obj.solid.distance(x)
