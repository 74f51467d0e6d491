"""Moved to `graspd_jax.objectives.liu2020`; re-exported here for
``from graspd_jax import liu_losses``."""

from graspd_jax.objectives.liu2020 import (
    grasp_point_frames,
    has_grasp_points,
    l_coll,
    l_guide,
    l_self,
    link_exclusion_mask,
    load_grasp_points,
    read_grasp_points,
)

__all__ = ["grasp_point_frames", "has_grasp_points", "l_coll", "l_guide", "l_self",
           "link_exclusion_mask", "load_grasp_points", "read_grasp_points"]
