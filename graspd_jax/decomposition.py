"""The convex pieces an object is simulated with: its convex hull if convex, else CoACD parts.

MuJoCo collides each piece as the convex hull of its vertices. Decompositions are cached on
disk (:mod:`graspd_jax.cache`; key: mesh content at unit bounding-box diagonal, parameters,
coacd / numpy versions), so CoACD (seconds to two minutes per object) runs once per mesh, not
once per size: CoACD normalises its input, so the pieces of a mesh scaled by s are s times the
pieces of the mesh (measured on the bundled mug and bowl at 0.5x and 1.7x: the same 24 / 32
pieces, vertices equal to 1e-17 of the diagonal), and a sweep over ``--size D1,D2,...``
decomposes each object once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from graspd_jax import cache as cache_lib

if TYPE_CHECKING:
    from graspd_jax.objects import Mesh

_FIELDS = ("vertices", "splits")
_LIBRARIES = ("coacd", "numpy", "trimesh")


@dataclass(frozen=True)
class DecompositionConfig:
    """How a mesh is split into convex pieces.

    Attributes:
      convex_tolerance: a watertight mesh whose volume is at least ``1 - convex_tolerance`` of
        its convex hull's is one piece, that hull.
      coacd_threshold: CoACD concavity threshold (its ``threshold`` parameter); smaller gives
        more, tighter pieces.
      coacd_max_hulls: CoACD ``max_convex_hull`` (-1: unlimited).
      coacd_seed: CoACD random seed (decompositions are deterministic given it).
    """

    convex_tolerance: float = 0.01
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = -1
    coacd_seed: int = 0


def default_cache_dir() -> Path:
    """``<cache root>/coacd`` (see :func:`graspd_jax.cache.cache_root`)."""
    return cache_lib.cache_root() / "coacd"


def is_convex(mesh: Mesh, tolerance: float) -> bool:
    """Whether a watertight mesh fills at least ``1 - tolerance`` of its convex hull.

    Args:
      mesh: the object mesh.
      tolerance: allowed relative volume deficit.

    Returns:
      True for (near-)convex watertight meshes; False for open or concave ones.
    """
    if not mesh.watertight:
        return False
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    hull_volume = tm.convex_hull.volume
    return bool(hull_volume > 0 and abs(tm.volume) >= (1.0 - tolerance) * hull_volume)


def _diagonal(mesh: Mesh) -> float:
    """The bounding-box diagonal of the mesh (1 for a degenerate, zero-extent mesh)."""
    d = float(np.linalg.norm(np.ptp(np.asarray(mesh.vertices, np.float64), axis=0)))
    return d if np.isfinite(d) and d > 0 else 1.0


_UNIT_DECIMALS = 9
"""Unit-mesh coordinates are rounded to 1e-9 of the diagonal, so the same shape at another
scale (whose division differs in the last bits) has the same bytes, hence the same key."""


def unit_mesh(mesh: Mesh) -> Mesh:
    """The mesh scaled to a bounding-box diagonal of 1, coordinates rounded to
    :data:`_UNIT_DECIMALS` decimals (what is decomposed and cached)."""
    unit = np.asarray(mesh.vertices, np.float64) / _diagonal(mesh)
    return dataclasses.replace(mesh, vertices=np.round(unit, _UNIT_DECIMALS))


def cache_key(mesh: Mesh, config: DecompositionConfig) -> str:
    """sha256 of the mesh content (as given; :func:`collision_parts` keys :func:`unit_mesh`),
    the CoACD parameters and the library versions."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(f"t={config.coacd_threshold!r};n={config.coacd_max_hulls};s={config.coacd_seed};"
             f"{cache_lib.library_versions(*_LIBRARIES)}".encode())
    return h.hexdigest()


def _check(arrays: dict) -> str | None:
    verts, splits = arrays["vertices"], arrays["splits"]
    if verts.ndim != 2 or verts.shape[1] != 3 or verts.dtype != np.float64:
        return f"vertices of shape {verts.shape} and dtype {verts.dtype}"
    if not np.isfinite(verts).all():
        return "non-finite vertices"
    if splits.ndim != 1 or splits.dtype.kind not in "iu":
        return f"splits of shape {splits.shape} and dtype {splits.dtype}"
    sizes = np.diff(np.concatenate([[0], splits, [len(verts)]]))
    if sizes.min(initial=len(verts)) < 4:
        return "a piece with fewer than 4 vertices"
    return None


def _read_cache(path: Path) -> list[np.ndarray] | None:
    arrays = cache_lib.read_entry(path, _check, _FIELDS, what="decomposition")
    if arrays is None:
        return None
    return [np.asarray(p, np.float64) for p in np.split(arrays["vertices"], arrays["splits"])]


def _write_cache(path: Path, parts: list[np.ndarray]) -> None:
    splits = np.cumsum([len(p) for p in parts])[:-1].astype(np.int64)
    cache_lib.write_entry(path, dict(vertices=np.concatenate(parts).astype(np.float64),
                                     splits=splits), what="decomposition")


def decompose_coacd(mesh: Mesh, config: DecompositionConfig) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)),
        threshold=config.coacd_threshold,
        max_convex_hull=config.coacd_max_hulls,
        seed=config.coacd_seed,
    )
    return [np.asarray(v, np.float64) for v, _ in parts if len(v) >= 4]


def collision_parts(mesh: Mesh, config: DecompositionConfig | None = None, *,
                    cache_dir: str | os.PathLike | None = None) -> list[np.ndarray]:
    """Vertex sets of the convex pieces the simulated object collides through.

    Args:
      mesh: the object mesh (internal frame).
      config: decomposition parameters (``None``: the defaults).
      cache_dir: folder of cached decompositions (default :func:`default_cache_dir`).

    Returns:
      list of (V_i,3) float64 vertex arrays (internal frame), each collided as its convex hull:
      one entry (the mesh's hull vertices) for convex meshes, the CoACD parts otherwise.

    Raises:
      ValueError: "<mesh path>: convex decomposition produced no parts".
    """
    config = DecompositionConfig() if config is None else config
    if is_convex(mesh, config.convex_tolerance):
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        return [np.asarray(tm.convex_hull.vertices, np.float64)]
    folder = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    unit = unit_mesh(mesh)  # one entry for every size of the mesh (CoACD is scale-free)
    path = folder / f"{cache_key(unit, config)}{cache_lib.SUFFIX}"
    parts = _read_cache(path)
    if parts is None:
        parts = decompose_coacd(unit, config)
        if not parts:
            raise ValueError(f"{mesh.path}: convex decomposition produced no parts")
        _write_cache(path, parts)
    scale = _diagonal(mesh)
    return [p * scale for p in parts]
