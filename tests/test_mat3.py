"""`graspd_jax.mat3` against numpy's matmul, broadcasting included, and its gradient."""

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import mat3


def _rand(*shape, seed=0):
    return np.random.default_rng(seed).normal(size=shape)


def test_products_equal_numpy_matmul_with_broadcasting():
    m, v = _rand(4, 5, 3, 3), _rand(4, 5, 3, seed=1)
    np.testing.assert_allclose(mat3.apply(m, v), np.einsum("abij,abj->abi", m, v), atol=1e-12)
    np.testing.assert_allclose(mat3.apply_t(m, v), np.einsum("abji,abj->abi", m, v),
                               atol=1e-12)
    b = _rand(4, 5, 3, 3, seed=2)
    np.testing.assert_allclose(mat3.matmul(m, b), m @ b, atol=1e-12)
    # one frame (3, 3) applied to many rows (n, 3), and frames (G, 3, 3) at points (M, G, 3)
    one, rows, p = _rand(3, 3, seed=3), _rand(7, 3, seed=4), _rand(3, seed=5)
    np.testing.assert_allclose(mat3.transform(rows, one, p), rows @ one.T + p, atol=1e-12)
    frames, pts = _rand(6, 3, 3, seed=6), _rand(9, 6, 3, seed=7)
    np.testing.assert_allclose(mat3.apply_t(frames, pts),
                               np.einsum("mgi,gij->mgj", pts, frames), atol=1e-12)


def test_gradient_equals_the_einsum_gradient():
    with jax.enable_x64(True):
        m, v = jnp.asarray(_rand(5, 3, 3)), jnp.asarray(_rand(5, 3, seed=1))
        w = jnp.asarray(_rand(5, 3, seed=2))

        def ours(m, v):
            return jnp.sum(w * mat3.apply_t(m, v)) + jnp.sum(mat3.matmul(m, m) ** 2)

        def reference(m, v):
            return (jnp.sum(w * jnp.einsum("kji,kj->ki", m, v))
                    + jnp.sum(jnp.matmul(m, m) ** 2))

        for a, b in zip(jax.grad(ours, (0, 1))(m, v), jax.grad(reference, (0, 1))(m, v)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
