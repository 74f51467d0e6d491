"""Moved to `graspd_jax.optim.adam`; re-exported here for ``from graspd_jax import adam``."""

from graspd_jax.optim.adam import AdamState, apply_updates, init, update

__all__ = ["AdamState", "apply_updates", "init", "update"]
