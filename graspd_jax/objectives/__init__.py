"""The loss terms, one module per method, each registering its terms (`registry`):

* `graspd`: Grasp'D (Turpin et al. 2022): the relaxation (`force_match`, `task`),
  penetration, self-collision, fingertip, opposition, antipodal and enclosure terms;
* `liu2020`: Liu et al. 2020: exp(-Q1), L_coll, L_self, L_guide and the grasp points;
* `q1`: the generalized Q1 bounds of Liu et al. 2020.

`graspd_jax.losses.grasp_terms` computes the registered terms of one grasp.
"""

from graspd_jax.objectives import graspd, liu2020, q1, registry

__all__ = ["graspd", "liu2020", "q1", "registry"]
