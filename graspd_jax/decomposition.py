"""The convex pieces an object is simulated with: its convex hull if convex, else CoACD parts.

MuJoCo collides each piece as the convex hull of its vertices. Decompositions are cached on
disk (:mod:`graspd_jax.cache`; key: mesh content, parameters, coacd / numpy versions), so
CoACD (seconds to a minute per object) runs once per mesh.
"""

from __future__ import annotations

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


def cache_key(mesh: Mesh, config: DecompositionConfig) -> str:
    """sha256 of the mesh content, the CoACD parameters and the library versions."""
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


def _coacd(mesh: Mesh, config: DecompositionConfig) -> list[np.ndarray]:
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
    path = folder / f"{cache_key(mesh, config)}{cache_lib.SUFFIX}"
    parts = _read_cache(path)
    if parts is None:
        parts = _coacd(mesh, config)
        if not parts:
            raise ValueError(f"{mesh.path}: convex decomposition produced no parts")
        _write_cache(path, parts)
    return parts
