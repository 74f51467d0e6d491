"""The object's collision shape for simulation: its convex hull if convex, else CoACD parts.

Decompositions are cached on disk (key: mesh content + parameters), written atomically.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import trimesh

from graspd_jax.evaluate.config import EvalConfig
from graspd_jax.objects import Mesh
from graspd_jax.sdf import CACHE_ENV_VAR, DEFAULT_CACHE_ROOT

CACHE_FORMAT_VERSION = 1


def default_cache_dir() -> Path:
    """``$GRASPD_JAX_CACHE/coacd`` if the variable is set, else ``~/.cache/graspd_jax/coacd``."""
    root = os.environ.get(CACHE_ENV_VAR)
    return (Path(root) if root else DEFAULT_CACHE_ROOT).expanduser() / "coacd"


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


def _cache_key(mesh: Mesh, config: EvalConfig) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(f"t={config.coacd_threshold!r};n={config.coacd_max_hulls};s={config.coacd_seed};"
             f"v={CACHE_FORMAT_VERSION}".encode())
    return h.hexdigest()


def _read_cache(path: Path) -> list[np.ndarray] | None:
    try:
        with np.load(path) as f:
            verts, splits = f["vertices"], f["splits"]
    except (OSError, KeyError, ValueError):
        return None
    return [np.asarray(p, np.float64) for p in np.split(verts, splits)]


def _write_cache(path: Path, parts: list[np.ndarray]) -> None:
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        splits = np.cumsum([len(p) for p in parts])[:-1]
        with os.fdopen(fd, "wb") as f:
            np.savez(f, vertices=np.concatenate(parts), splits=splits)
        os.replace(tmp, path)
    except OSError as e:
        warnings.warn(f"{path}: decomposition cache not written: {e}", stacklevel=3)
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def _coacd(mesh: Mesh, config: EvalConfig) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)),
        threshold=config.coacd_threshold,
        max_convex_hull=config.coacd_max_hulls,
        seed=config.coacd_seed,
    )
    return [np.asarray(v, np.float64) for v, _ in parts if len(v) >= 4]


def collision_parts(mesh: Mesh, config: EvalConfig) -> list[np.ndarray]:
    """Vertex sets of the convex pieces the simulated object collides through.

    Args:
      mesh: the object mesh (internal frame).
      config: ``convex_tolerance``, ``coacd_*`` and ``cache_dir`` are used.

    Returns:
      list of (V_i,3) float64 vertex arrays (internal frame), each collided as its convex hull:
      one entry (the mesh's hull vertices) for convex meshes, the CoACD parts otherwise.
    """
    if is_convex(mesh, config.convex_tolerance):
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        return [np.asarray(tm.convex_hull.vertices, np.float64)]
    cache_dir = Path(config.cache_dir).expanduser() / "coacd" if config.cache_dir else (
        default_cache_dir())
    path = cache_dir / f"{_cache_key(mesh, config)}.npz"
    parts = _read_cache(path) if path.exists() else None
    if parts is None:
        parts = _coacd(mesh, config)
        if not parts:
            raise ValueError(f"{mesh.path}: convex decomposition produced no parts")
        _write_cache(path, parts)
    return parts
