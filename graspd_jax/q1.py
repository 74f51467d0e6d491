"""Moved to `graspd_jax.objectives.q1`; re-exported here for ``from graspd_jax import q1``."""

from graspd_jax.objectives.q1 import (
    WRENCH_DIM,
    contact_weights,
    contact_wrench_basis,
    q1_exact_reference,
    q1_lower_bound,
    q1_upper_bound,
    solve_radial_extents,
    wrench_directions,
)

__all__ = ["WRENCH_DIM", "contact_weights", "contact_wrench_basis", "q1_exact_reference",
           "q1_lower_bound", "q1_upper_bound", "solve_radial_extents", "wrench_directions"]
