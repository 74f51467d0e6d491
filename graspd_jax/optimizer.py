"""Moved to `graspd_jax.optim.optimizer`; re-exported here for
``from graspd_jax.optimizer import Grasps``."""

from graspd_jax.optim.optimizer import Grasps, optimize

__all__ = ["Grasps", "optimize"]
