"""Signed-distance grid of an object and its differentiable JAX lookup.

The grid covers the mesh's bounding box padded by ``padding`` metres on every side; node
``idx`` sits at ``lo + spacing * idx``. Values are exact point-to-mesh distances (libigl)
signed by the generalized (fast) winding number, so open (non-watertight) meshes get
sensible signs: negative inside. Lookups interpolate trilinearly; outside the grid the value is the
value at the clamped point plus the distance to the grid box, so it keeps growing outwards.
Grids are cached on disk as ``.npz`` keyed by the mesh content and the build parameters.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import igl
import jax
import jax.numpy as jnp
import numpy as np
import trimesh

if TYPE_CHECKING:
    from graspd_jax.objects import Mesh

CACHE_ENV_VAR = "GRASPD_JAX_CACHE"
"""Environment variable naming the graspd_jax cache root; SDF grids go in its ``sdf/``."""
DEFAULT_CACHE_ROOT = Path("~/.cache/graspd_jax")
CACHE_FORMAT_VERSION = 2
"""Bumped whenever the way grids are computed or stored changes (invalidates old caches)."""
SURFACE_SEED = 0
"""Seed of the area-weighted surface sampling (fixed: same mesh, same samples)."""
NORMAL_PROBE_FRACTION = 1e-3
"""Normal orientation probe step, as a fraction of the bounding-box diagonal."""
WINDING_MAX_EDGE_FRACTION = 0.05
"""Longest triangle edge, as a fraction of the diagonal, fed to the fast winding number."""

_CACHE_FIELDS = ("grid", "lo", "spacing", "surface", "surface_normals")


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ObjectSDF:
    """Signed-distance grid and surface samples of one object (a pytree; all float32).

    Attributes:
      grid: (R,R,R) signed distance at the grid nodes, metres, negative inside.
      lo: (3,) position of node [0,0,0], metres (internal object frame).
      spacing: (3,) node spacing per axis, metres.
      surface: (K,3) area-uniform surface samples.
      surface_normals: (K,3) outward unit normals at the samples.
    """

    grid: jax.Array
    lo: jax.Array
    spacing: jax.Array
    surface: jax.Array
    surface_normals: jax.Array


# --------------------------------------------------------------------------- building


def _fast_winding_number(vertices: np.ndarray, faces: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Generalized winding number at points (libigl's fast approximation), (M,).

    The far-field expansion only pays off when triangles are small compared with the mesh,
    so long triangles (cylinder caps, CAD slivers) are first split to edges of at most
    ``WINDING_MAX_EDGE_FRACTION`` of the bounding-box diagonal; the surface, hence the
    winding number, is unchanged.
    """
    max_edge = WINDING_MAX_EDGE_FRACTION * float(np.linalg.norm(np.ptp(vertices, axis=0)))
    v, f = trimesh.remesh.subdivide_to_size(vertices, faces, max_edge)
    return igl.fast_winding_number(
        np.ascontiguousarray(v, dtype=np.float64),
        np.ascontiguousarray(f, dtype=np.int64),
        np.ascontiguousarray(x, dtype=np.float64),
    )


def _grid_distance(vertices: np.ndarray, faces: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Exact unsigned distance, signed by the fast winding number (inside: |w| > 1/2), (M,)."""
    unsigned, _, _, _ = igl.signed_distance(
        np.ascontiguousarray(x, dtype=np.float64),
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64),
        igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_UNSIGNED,
    )
    inside = np.abs(_fast_winding_number(vertices, faces, x)) > 0.5
    return np.where(inside, -unsigned, unsigned)


def mesh_distance(mesh: Mesh, x: np.ndarray) -> np.ndarray:
    """Exact signed distance from points to the mesh surface (numpy, float64).

    Args:
      mesh: the object mesh (internal frame).
      x: (M,3) query points, same frame.

    Returns:
      (M,) distance to the closest surface point, negative where the exact generalized
      winding number says inside (|w| > 1/2), so open meshes are signed sensibly.
    """
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    signed, _, _, _ = igl.signed_distance(
        x,
        np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        np.ascontiguousarray(mesh.faces, dtype=np.int64),
        igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_WINDING_NUMBER,
    )
    return signed


def _surface_samples(mesh: Mesh, num_surface: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted surface samples and outward face normals, (K,3) each.

    Normals are oriented by the winding number (outside where it is smaller), so inverted or
    inconsistently wound faces of open meshes still give outward normals.
    """
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False, validate=False)
    points, face_index = trimesh.sample.sample_surface(tm, num_surface, seed=SURFACE_SEED)
    normals = np.asarray(tm.face_normals[face_index], dtype=np.float64)
    step = NORMAL_PROBE_FRACTION * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    probes = np.concatenate([points + step * normals, points - step * normals])
    winding = np.abs(_fast_winding_number(mesh.vertices, mesh.faces, probes))
    w_plus, w_minus = np.split(winding, 2)
    flip = w_plus > w_minus
    normals = np.where(flip[:, None], -normals, normals)
    return np.asarray(points), normals


def _grid_frame(mesh: Mesh, resolution: int, padding: float) -> tuple[np.ndarray, np.ndarray]:
    lo = mesh.vertices.min(axis=0) - padding
    hi = mesh.vertices.max(axis=0) + padding
    return lo, (hi - lo) / (resolution - 1)


def _compute(mesh: Mesh, resolution: int, num_surface: int, padding: float) -> dict:
    lo, spacing = _grid_frame(mesh, resolution, padding)
    idx = np.arange(resolution, dtype=np.float64)
    axes = [lo[a] + spacing[a] * idx for a in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = _grid_distance(mesh.vertices, mesh.faces, nodes).reshape((resolution,) * 3)
    surface, normals = _surface_samples(mesh, num_surface)
    arrays = dict(grid=grid, lo=lo, spacing=spacing, surface=surface, surface_normals=normals)
    return {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}


def _cache_key(mesh: Mesh, resolution: int, num_surface: int, padding: float) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(f"R={resolution};pad={padding!r};K={num_surface};v={CACHE_FORMAT_VERSION}".encode())
    return h.hexdigest()


def default_cache_dir() -> Path:
    """``$GRASPD_JAX_CACHE/sdf`` if the variable is set, else ``~/.cache/graspd_jax/sdf``."""
    root = os.environ.get(CACHE_ENV_VAR)
    return (Path(root) if root else DEFAULT_CACHE_ROOT).expanduser() / "sdf"


def _read_cache(path: Path, resolution: int, num_surface: int) -> dict | None:
    """Arrays of a cache file, or None when it is missing, corrupt or of the wrong shape."""
    if not path.is_file():
        return None
    shapes = dict(
        grid=(resolution,) * 3, lo=(3,), spacing=(3,),
        surface=(num_surface, 3), surface_normals=(num_surface, 3),
    )
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: np.array(f[k]) for k in _CACHE_FIELDS}
    except Exception:
        return None
    for k, v in arrays.items():
        if v.shape != shapes[k] or v.dtype != np.float32 or not np.isfinite(v).all():
            return None
    return arrays


def _write_cache(path: Path, arrays: dict) -> None:
    """Writes atomically (temporary file + os.replace); a failure only warns."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except OSError as e:
        warnings.warn(f"{path}: SDF cache not written: {e}", stacklevel=3)
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def build_sdf(
    mesh: Mesh,
    resolution: int = 64,
    *,
    cache_dir: str | os.PathLike | None = None,
    num_surface: int = 512,
    padding: float = 0.04,
) -> ObjectSDF:
    """Builds the signed-distance grid of a mesh, or reads it from the disk cache.

    Args:
      mesh: the object mesh (internal frame).
      resolution: grid nodes per axis R (>= 2).
      cache_dir: folder of cached grids; default ``$GRASPD_JAX_CACHE/sdf`` or
        ``~/.cache/graspd_jax/sdf``. Files are keyed by the sha256 of the vertices, faces,
        resolution, padding, num_surface and ``CACHE_FORMAT_VERSION``; corrupt files are
        ignored and rebuilt.
      num_surface: surface samples K.
      padding: margin added to the bounding box on every side, metres.

    Returns:
      :class:`ObjectSDF` with grid (R,R,R), lo (3,), spacing (3,), surface (K,3),
      surface_normals (K,3), all float32.
    """
    if resolution < 2:
        raise ValueError(f"resolution must be >= 2, got {resolution}")
    if num_surface < 1:
        raise ValueError(f"num_surface must be >= 1, got {num_surface}")
    if not padding >= 0:
        raise ValueError(f"padding must be >= 0, got {padding}")
    cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = cache / f"{_cache_key(mesh, resolution, num_surface, padding)}.npz"
    arrays = _read_cache(path, resolution, num_surface)
    if arrays is None:
        arrays = _compute(mesh, resolution, num_surface, padding)
        _write_cache(path, arrays)
    return ObjectSDF(**{k: jnp.asarray(arrays[k]) for k in _CACHE_FIELDS})


# --------------------------------------------------------------------------- lookup


def _safe_norm(v: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Norm of v and its gradient v/|v|, both finite (0 and 0) at v = 0, also under autodiff."""
    sq = jnp.sum(v * v)
    positive = sq > 0
    norm = jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)
    unit = jnp.where(positive, v / jnp.where(positive, norm, 1.0), 0.0)
    return norm, unit


def _corners(sdf: ObjectSDF, x: jax.Array):
    """Cell corner values, fractional position in the cell, inside-mask and outside offset.

    Returns:
      corners (2,2,2), t (3,) in [0,1], inside (3,) bool (x within the grid along the axis),
      delta (3,) = x - clamp(x) (zero inside the grid).
    """
    res = jnp.asarray(sdf.grid.shape)
    u = (x - sdf.lo) / sdf.spacing
    u_clamped = jnp.clip(u, 0.0, res - 1)
    i0 = jnp.clip(jnp.floor(u_clamped), 0, res - 2).astype(jnp.int32)
    t = u_clamped - i0
    ix, iy, iz = (jnp.stack([i0[a], i0[a] + 1]) for a in range(3))
    corners = sdf.grid[ix[:, None, None], iy[None, :, None], iz[None, None, :]]
    inside = (u >= 0) & (u <= res - 1)
    delta = (u - u_clamped) * sdf.spacing  # exactly zero along axes inside the grid
    return corners, t, inside, delta


def sdf_value(sdf: ObjectSDF, x: jax.Array) -> jax.Array:
    """Signed distance at one point: trilinear inside the grid, border value + box distance
    outside.

    Args:
      sdf: the object's grid.
      x: (3,) point, metres, internal object frame.

    Returns:
      () signed distance, metres (negative inside). Differentiable; finite gradients
      everywhere (grid nodes, outside the grid).
    """
    with jax.named_scope("sdf_value"):
        corners, t, _, delta = _corners(sdf, x)
        w = jnp.stack([1.0 - t, t])  # (2,3): weight of the low / high corner per axis
        value = jnp.einsum("ijk,i,j,k->", corners, w[:, 0], w[:, 1], w[:, 2])
        outside, _ = _safe_norm(delta)
        return value + outside


def sdf_value_and_grad(sdf: ObjectSDF, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Signed distance and its spatial gradient at one point (analytic trilinear gradient).

    Args:
      sdf: the object's grid.
      x: (3,) point, metres.

    Returns:
      value (), gradient (3,) d value / d x. On a grid plane the one-sided gradient of the
      cell that starts at that plane is used; outside the grid the interpolation part is
      constant along clamped axes and the box-distance part adds the outward unit vector.
    """
    with jax.named_scope("sdf_value_and_grad"):
        corners, t, inside, delta = _corners(sdf, x)
        w = jnp.stack([1.0 - t, t])
        dw = jnp.stack([-jnp.ones_like(t), jnp.ones_like(t)])  # d w / d t
        value = jnp.einsum("ijk,i,j,k->", corners, w[:, 0], w[:, 1], w[:, 2])
        dt = jnp.stack([
            jnp.einsum("ijk,i,j,k->", corners, dw[:, 0], w[:, 1], w[:, 2]),
            jnp.einsum("ijk,i,j,k->", corners, w[:, 0], dw[:, 1], w[:, 2]),
            jnp.einsum("ijk,i,j,k->", corners, w[:, 0], w[:, 1], dw[:, 2]),
        ])
        outside, outward = _safe_norm(delta)
        grad = jnp.where(inside, dt / sdf.spacing, 0.0) + outward
        return value + outside, grad


def sdf_values(sdf: ObjectSDF, xs: jax.Array) -> jax.Array:
    """:func:`sdf_value` at many points.

    Args:
      sdf: the object's grid.
      xs: (M,3) points.

    Returns:
      (M,) signed distances.
    """
    return jax.vmap(sdf_value, in_axes=(None, 0))(sdf, xs)
