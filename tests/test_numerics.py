"""graspd_jax.numerics (safe norms, tangent basis, sphere tracing), the pytree rule and the
loss-term registry."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import numerics, pytree
from graspd_jax.config import LossWeights
from graspd_jax.objectives import graspd, liu2020, registry


def test_safe_normalize_unit_and_finite_gradient_at_zero():
    v = jnp.asarray([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(numerics.safe_normalize(v), [[0.6, 0.8, 0.0], [0.0, 0.0, 0.0]],
                               atol=1e-7)
    g = jax.jacobian(lambda x: numerics.safe_normalize(x))(jnp.zeros(3))
    assert np.all(np.asarray(g) == 0.0)
    norm, unit = numerics.norm_and_unit(jnp.zeros(3))
    assert float(norm) == 0.0 and np.all(np.asarray(unit) == 0.0)


def test_tangent_basis_is_right_handed():
    n = numerics.safe_normalize(jax.random.normal(jax.random.key(0), (64, 3)))
    t1, t2 = numerics.tangent_basis(n)
    np.testing.assert_allclose(jnp.cross(t1, t2), n, atol=1e-6)
    np.testing.assert_allclose(jnp.linalg.norm(t1, axis=-1), 1.0, atol=1e-6)


def test_sphere_trace_hits_a_sphere():
    sdf = lambda x: jnp.linalg.norm(x) - 0.05  # noqa: E731
    u = jnp.asarray([0.0, 0.6, 0.8])
    t = numerics.sphere_trace(sdf, u, jnp.asarray(0.3), 32)
    np.testing.assert_allclose(float(t), 0.05, atol=1e-6)


def test_pytree_static_fields_are_structure():
    @pytree.dataclass
    class Thing:
        x: jax.Array
        ids: np.ndarray = pytree.static()
        name: str = pytree.static(default="a")

    a = Thing(jnp.ones(2), np.arange(3))
    leaves, tree = jax.tree_util.tree_flatten(a)
    assert len(leaves) == 1
    b = Thing(jnp.zeros(2), np.arange(3))
    assert jax.tree_util.tree_structure(b) == tree  # equal static arrays: one structure
    assert jax.tree_util.tree_structure(Thing(jnp.ones(2), np.arange(4))) != tree
    back = jax.tree_util.tree_unflatten(tree, leaves)
    assert back.name == "a" and np.array_equal(back.ids, a.ids)
    path = jax.tree_util.tree_flatten_with_path(a)[0][0][0]
    assert jax.tree_util.keystr(path) == ".x"


def test_every_weight_has_one_registered_term_of_one_method():
    weights = [f.name for f in dataclasses.fields(LossWeights)]
    assert set(registry.TERMS) == set(weights)
    methods = {t.name: t.method for t in registry.TERMS.values()}
    assert {methods[k] for k in ("q1", "coll", "self_liu", "guide")} == {liu2020.METHOD}
    assert {methods[k] for k in ("force_match", "task", "antipodal")} == {graspd.METHOD}
