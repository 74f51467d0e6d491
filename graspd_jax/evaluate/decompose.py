"""The object's collision shape for simulation, with the evaluator's parameters.

The decomposition itself lives in :mod:`graspd_jax.decomposition` (``load_object`` computes it
once and keeps it as ``GraspObject.collision_parts``); this wrapper maps an
:class:`EvalConfig` onto it for objects that come without parts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspd_jax import decomposition
from graspd_jax.decomposition import default_cache_dir, is_convex
from graspd_jax.evaluate.config import EvalConfig
from graspd_jax.objects import Mesh

__all__ = ["collision_parts", "decomposition_config", "default_cache_dir", "is_convex"]


def decomposition_config(config: EvalConfig) -> decomposition.DecompositionConfig:
    """The decomposition parameters of an evaluation config."""
    return decomposition.DecompositionConfig(
        convex_tolerance=config.convex_tolerance, coacd_threshold=config.coacd_threshold,
        coacd_max_hulls=config.coacd_max_hulls, coacd_seed=config.coacd_seed)


def collision_parts(mesh: Mesh, config: EvalConfig) -> list[np.ndarray]:
    """Vertex sets of the convex pieces the simulated object collides through.

    Args:
      mesh: the object mesh (internal frame).
      config: ``convex_tolerance``, ``coacd_*`` and ``cache_dir`` (decompositions go in
        ``<cache_dir>/coacd``) are used.

    Returns:
      list of (V_i,3) float64 vertex arrays (internal frame), each collided as its convex hull:
      one entry (the mesh's hull vertices) for convex meshes, the CoACD parts otherwise.
    """
    folder = Path(config.cache_dir).expanduser() / "coacd" if config.cache_dir else None
    return decomposition.collision_parts(mesh, decomposition_config(config), cache_dir=folder)
