"""Object meshes: load, validate, clean and centre; the object a grasp is planned on.

A :class:`Mesh` lives in the *internal frame*: metres (after ``scale``), translated so the
centre of its axis-aligned bounding box is at the origin. ``offset`` undoes that:
``input_frame = internal + offset``. Every way a file can be unusable raises
:class:`MeshError` with a one-line message ``"<path>: <reason>"``.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from graspd_jax import sdf as _sdf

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
      scale: factor applied to the file's coordinates to get metres.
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


@dataclass(frozen=True)
class GraspObject:
    """What :func:`load_object` returns: the mesh and its signed-distance grid.

    Attributes:
      mesh: the validated mesh (internal frame).
      sdf: its :class:`graspd_jax.sdf.ObjectSDF` (same frame).
    """

    mesh: Mesh
    sdf: _sdf.ObjectSDF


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


def load_mesh(path: str | os.PathLike, scale: float = 1.0) -> Mesh:
    """Loads, validates, cleans and centres a triangle mesh.

    Formats: OBJ, STL, PLY, OFF, GLB (scenes are concatenated with their transforms).
    Cleaning merges duplicate vertices, drops degenerate and duplicate faces and
    unreferenced vertices; a closed mesh with inverted winding is flipped. Non-watertight
    meshes are accepted (``watertight=False``; signs then come from the winding number).

    Args:
      path: mesh file.
      scale: factor from file units to metres (0.001 for millimetres).

    Returns:
      The :class:`Mesh` in the internal frame (bounding-box centre at the origin).

    Raises:
      MeshError: missing file, directory, symlink loop, unsupported extension, unparsable
        bytes, no faces, non-finite vertices, fewer than ``MIN_FACES`` non-degenerate faces,
        zero area, bounding-box diagonal outside [``MIN_DIAGONAL_M``, ``MAX_DIAGONAL_M``],
        oriented-bounding-box thickness below ``MIN_THICKNESS_M``.
    """
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0):
        raise _fail(path, f"scale must be a positive finite number, got {scale!r}")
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
    resolution: int = 64,
    cache_dir: str | os.PathLike | None = None,
    num_surface: int = 512,
) -> GraspObject:
    """Loads a mesh and builds (or reads from cache) its signed-distance grid.

    Args:
      path: mesh file (see :func:`load_mesh`).
      scale: factor from file units to metres.
      resolution: grid nodes per axis R.
      cache_dir: SDF cache folder (default: see :func:`graspd_jax.sdf.build_sdf`).
      num_surface: surface samples K.

    Returns:
      :class:`GraspObject` with the mesh and its ``ObjectSDF`` (grid (R,R,R), surface (K,3)).
    """
    mesh = load_mesh(path, scale)
    grid = _sdf.build_sdf(mesh, resolution, cache_dir=cache_dir, num_surface=num_surface)
    return GraspObject(mesh=mesh, sdf=grid)
