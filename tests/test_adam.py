"""Adam against a hand-computed reference; per-leaf rates; no coupling across a vmapped batch."""

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax.optim import adam


def _reference(grad_fn, x0, lr, steps, b1=0.9, b2=0.999, eps=1e-8):
    """Adam written out in float64 numpy from the paper's Algorithm 1."""
    x = np.array(x0, np.float64)
    m = np.zeros_like(x)
    v = np.zeros_like(x)
    xs = []
    for t in range(1, steps + 1):
        g = grad_fn(x)
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        mhat = m / (1 - b1**t)
        vhat = v / (1 - b2**t)
        x = x - lr * mhat / (np.sqrt(vhat) + eps)
        xs.append(x.copy())
    return np.array(xs)


def test_adam_matches_reference_on_quadratic():
    a = np.array([1.0, 10.0, 0.1])
    grad = lambda x: 2 * a * (x - 3.0)  # noqa: E731
    ref = _reference(grad, [0.0, 1.0, -2.0], lr=0.1, steps=50)
    with jax.enable_x64(True):
        x = jnp.array([0.0, 1.0, -2.0], jnp.float64)
        state = adam.init(x)
        upd = jax.jit(lambda g, s: adam.update(g, s, lr=0.1))
        out = []
        for _ in range(50):
            u, state = upd(2 * jnp.asarray(a) * (x - 3.0), state)
            x = adam.apply_updates(x, u)
            out.append(np.asarray(x))
    np.testing.assert_allclose(np.array(out), ref, rtol=1e-10, atol=1e-12)
    # First step moves every coordinate by exactly lr (bias-corrected Adam).
    np.testing.assert_allclose(np.abs(ref[0] - [0.0, 1.0, -2.0]), 0.1, rtol=1e-6)
    assert int(state.count) == 50


def test_per_leaf_learning_rates():
    params = {"a": jnp.zeros(2), "b": jnp.zeros(3)}
    grads = {"a": jnp.ones(2), "b": -jnp.ones(3)}
    u, _ = adam.update(grads, adam.init(params), lr={"a": 0.5, "b": 0.01})
    np.testing.assert_allclose(u["a"], -0.5, rtol=1e-5)
    np.testing.assert_allclose(u["b"], 0.01, rtol=1e-5)


def test_vmapped_update_is_independent_per_grasp():
    g = jnp.array([[1.0, 2.0], [100.0, -3.0], [0.0, 1e-3]])
    x = jnp.zeros_like(g)
    u_batch, _ = jax.vmap(lambda gg, xx: adam.update(gg, adam.init(xx), lr=0.1))(g, x)
    for i in range(3):
        u_i, _ = adam.update(g[i], adam.init(x[i]), lr=0.1)
        np.testing.assert_allclose(u_batch[i], u_i, rtol=1e-6)
    assert np.all(np.isfinite(np.asarray(u_batch)))
