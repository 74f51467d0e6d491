"""Signed-distance grid of an object and its differentiable JAX lookup.

The grid covers the solid's bounding box padded by ``padding`` metres on every side; node
``idx`` sits at ``lo + spacing * idx``. Values are exact point-to-surface distances (libigl):
of the mesh alone, signed by the generalized (fast) winding number so open (non-watertight)
meshes get sensible signs, or of a :class:`graspd_jax.solid.Solid` (the mesh ∪ its convex
collision pieces, by default, when built through ``load_object``): negative inside. Lookups
interpolate trilinearly; outside the grid the value is the value at the clamped point plus the
distance to the grid box, so it keeps growing outwards. Grids are cached on disk as ``.npz``
(:mod:`graspd_jax.cache`) keyed by the mesh content, the solid (geometry, pieces), the build
parameters and the library versions; an unreadable entry is rebuilt with a warning.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import igl
import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from graspd_jax import cache as cache_lib
from graspd_jax import pytree
from graspd_jax.cache import CACHE_ENV_VAR, CACHE_FORMAT_VERSION, DEFAULT_CACHE_ROOT
from graspd_jax.numerics import norm_and_unit

if TYPE_CHECKING:
    from graspd_jax.objects import Mesh
    from graspd_jax.solid import Solid

__all__ = ["CACHE_ENV_VAR", "CACHE_FORMAT_VERSION", "DEFAULT_CACHE_ROOT", "ObjectSDF",
           "build_sdf", "build_sdf_and_report", "default_cache_dir", "mesh_distance",
           "mesh_surface_samples", "outward_normals", "sdf_value", "sdf_value_and_grad",
           "sdf_values", "winding_signed_distance"]

SURFACE_SEED = 0
"""Seed of the area-weighted surface sampling (fixed: same mesh, same samples)."""
NORMAL_PROBE_FRACTION = 1e-3
"""Normal orientation probe step, as a fraction of the bounding-box diagonal."""
WINDING_MAX_EDGE_FRACTION = 0.05
"""Longest triangle edge, as a fraction of the diagonal, fed to the fast winding number."""

EDGE_SAMPLES = 256
"""Samples of the solid's sharp edges and corners in every ObjectSDF (`Solid.sample_edges`;
a fixed count, so one compiled step serves every object)."""
_CACHE_FIELDS = ("grid", "lo", "spacing", "surface", "surface_normals")
_REPORT_FIELD = "report"
_LIBRARIES = ("libigl", "trimesh", "numpy", "scipy")


@pytree.dataclass
class ObjectSDF:
    """Signed-distance grid and surface samples of one object (a pytree; all float32).

    Attributes:
      grid: (R,R,R) signed distance at the grid nodes, metres, negative inside.
      lo: (3,) position of node [0,0,0], metres (internal object frame).
      spacing: (3,) node spacing per axis, metres.
      surface: (K,3) area-uniform samples of the solid's surface.
      surface_normals: (K,3) outward unit normals at the samples.
      edges: (E,3) samples of the solid's sharp edges and corners (`EDGE_SAMPLES`,
        :meth:`graspd_jax.solid.Solid.sample_edges`; surface samples on a smooth solid).
    """

    grid: jax.Array
    lo: jax.Array
    spacing: jax.Array
    surface: jax.Array
    surface_normals: jax.Array
    edges: jax.Array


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


def winding_signed_distance(vertices: np.ndarray, faces: np.ndarray, x: np.ndarray, *,
                            sign_only: bool = False) -> np.ndarray:
    """Exact unsigned distance to a triangle mesh, signed by the fast winding number, (M,).

    Inside where ``|w| > 1/2``. With ``sign_only`` only the sign is computed (-1 inside,
    +1 outside), for volume estimates.
    """
    x = np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1, 3))
    inside = np.abs(_fast_winding_number(vertices, faces, x)) > 0.5
    if sign_only:
        return np.where(inside, -1.0, 1.0)
    unsigned, _, _, _ = igl.signed_distance(
        x,
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64),
        igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_UNSIGNED,
    )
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


def outward_normals(mesh: Mesh, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Face normals at surface points flipped to point outwards, (K,3).

    Orientation by the winding number (outside where it is smaller, probed a step of
    ``NORMAL_PROBE_FRACTION`` of the diagonal each way), so inverted or inconsistently wound
    faces of open meshes still give outward normals.
    """
    step = NORMAL_PROBE_FRACTION * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    probes = np.concatenate([points + step * normals, points - step * normals])
    winding = np.abs(_fast_winding_number(mesh.vertices, mesh.faces, probes))
    w_plus, w_minus = np.split(winding, 2)
    flip = w_plus > w_minus
    return np.where(flip[:, None], -normals, normals)


def mesh_surface_samples(mesh: Mesh, num_surface: int, seed: int = SURFACE_SEED
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted samples of the mesh surface and outward face normals, (K,3) each."""
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False, validate=False)
    points, face_index = trimesh.sample.sample_surface(tm, num_surface, seed=seed)
    normals = np.asarray(tm.face_normals[face_index], dtype=np.float64)
    return np.asarray(points), outward_normals(mesh, np.asarray(points), normals)


def _compute(mesh: Mesh, resolution: int, num_surface: int, padding: float,
             solid: Solid | None = None) -> dict:
    if solid is None:
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    else:
        lo, hi = solid.bounds()
    lo, hi = lo - padding, hi + padding
    spacing = (hi - lo) / (resolution - 1)
    idx = np.arange(resolution, dtype=np.float64)
    axes = [lo[a] + spacing[a] * idx for a in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if solid is None:
        grid = winding_signed_distance(mesh.vertices, mesh.faces, nodes)
        surface, normals = mesh_surface_samples(mesh, num_surface)
        report = {"geometry": "mesh"}
    else:
        grid = solid.distance(nodes, fast=True)
        surface, normals = solid.sample_surface(num_surface)
        report = solid.report()
    arrays = dict(grid=grid.reshape((resolution,) * 3), lo=lo, spacing=spacing,
                  surface=surface, surface_normals=normals)
    arrays = {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}
    arrays[_REPORT_FIELD] = np.array(json.dumps(report, sort_keys=True))
    return arrays


def cache_key(mesh: Mesh, resolution: int, num_surface: int, padding: float,
               solid: Solid | None = None) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(f"R={resolution};pad={padding!r};K={num_surface};"
             f"{cache_lib.library_versions(*_LIBRARIES)}".encode())
    h.update(b"solid=" + (solid.key() if solid is not None else b"mesh"))
    return h.hexdigest()


def default_cache_dir() -> Path:
    """``$GRASPD_JAX_CACHE/sdf`` if the variable is set, else ``~/.cache/graspd_jax/sdf``."""
    return cache_lib.cache_root() / "sdf"


def read_cache(path: Path, resolution: int, num_surface: int) -> dict | None:
    """Arrays of a cache file; None when missing, or (with a warning naming the file) when
    unreadable, truncated, or of the wrong keys, shapes or dtypes."""
    shapes = dict(
        grid=(resolution,) * 3, lo=(3,), spacing=(3,),
        surface=(num_surface, 3), surface_normals=(num_surface, 3),
    )

    def check(arrays: dict) -> str | None:
        for k in _CACHE_FIELDS:
            v = arrays[k]
            if v.shape != shapes[k] or v.dtype != np.float32:
                return f"{k} has shape {v.shape} and dtype {v.dtype}, expected {shapes[k]}"
            if not np.isfinite(v).all():
                return f"non-finite values in {k}"
        report = arrays[_REPORT_FIELD]
        if report.shape != () or report.dtype.kind != "U":
            return "malformed report"
        try:
            if not isinstance(json.loads(str(report)), dict):
                return "malformed report"
        except ValueError:
            return "malformed report"
        return None

    return cache_lib.read_entry(path, check, _CACHE_FIELDS + (_REPORT_FIELD,), what="SDF grid")


def build_sdf_and_report(
    mesh: Mesh,
    resolution: int = 64,
    *,
    cache_dir: str | os.PathLike | None = None,
    num_surface: int = 512,
    padding: float = 0.04,
    solid: Solid | None = None,
) -> tuple[ObjectSDF, dict]:
    """:func:`build_sdf`, also returning the solid's deviation report
    (:meth:`graspd_jax.solid.Solid.report`; ``{"geometry": "mesh"}`` without a solid),
    cached with the grid."""
    if resolution < 2:
        raise ValueError(f"resolution must be >= 2, got {resolution}")
    if num_surface < 1:
        raise ValueError(f"num_surface must be >= 1, got {num_surface}")
    if not padding >= 0:
        raise ValueError(f"padding must be >= 0, got {padding}")
    cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = cache / f"{cache_key(mesh, resolution, num_surface, padding, solid)}.npz"
    arrays = read_cache(path, resolution, num_surface)
    if arrays is None:
        arrays = _compute(mesh, resolution, num_surface, padding, solid)
        cache_lib.write_entry(path, arrays, what="SDF")
    if solid is None:
        from graspd_jax.solid import Solid

        solid = Solid(mesh, None, "mesh")
    edges = jnp.asarray(solid.sample_edges(EDGE_SAMPLES), jnp.float32)
    sdf = ObjectSDF(**{k: jnp.asarray(arrays[k]) for k in _CACHE_FIELDS}, edges=edges)
    return sdf, json.loads(str(arrays[_REPORT_FIELD]))


def build_sdf(
    mesh: Mesh,
    resolution: int = 64,
    *,
    cache_dir: str | os.PathLike | None = None,
    num_surface: int = 512,
    padding: float = 0.04,
    solid: Solid | None = None,
) -> ObjectSDF:
    """Builds the signed-distance grid of a mesh (or of a solid), or reads it from the cache.

    Args:
      mesh: the object mesh (internal frame).
      resolution: grid nodes per axis R (>= 2).
      cache_dir: folder of cached grids; default ``$GRASPD_JAX_CACHE/sdf`` or
        ``~/.cache/graspd_jax/sdf``. Files are keyed by the sha256 of the vertices, faces,
        resolution, padding, num_surface, the solid (geometry and pieces), the libigl /
        trimesh / numpy / scipy versions and ``CACHE_FORMAT_VERSION``; unreadable files are
        rebuilt with a warning naming them.
      num_surface: surface samples K.
      padding: margin added to the bounding box on every side, metres.
      solid: the :class:`graspd_jax.solid.Solid` whose distance the grid holds (its mesh must
        be ``mesh``); None: the mesh alone.

    Returns:
      :class:`ObjectSDF` with grid (R,R,R), lo (3,), spacing (3,), surface (K,3),
      surface_normals (K,3), edges (E,3), all float32.
    """
    return build_sdf_and_report(mesh, resolution, cache_dir=cache_dir, num_surface=num_surface,
                                padding=padding, solid=solid)[0]


# --------------------------------------------------------------------------- lookup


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
        outside, _ = norm_and_unit(delta)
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
        outside, outward = norm_and_unit(delta)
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
