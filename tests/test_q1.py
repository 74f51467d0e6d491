"""Generalized Q1 bounds (Liu et al. 2020 §IV-B): convex-hull oracle, finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspd_jax.objectives import q1

# Weights are 1 for these exact contacts (d = 0, hand normal = -object normal).
EXACT = dict(mu=0.7, metric_m=0.001)
EDGES = 24  # rim points per cone of the hull oracle


def contact_set(seed, n, radius=0.04, tilt=0.3):
    """n points near a sphere, normals tilted from radial; exact contacts (weights 1)."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    p = radius * v * rng.uniform(0.8, 1.2, size=(n, 1))
    nrm = v + tilt * rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return p, -nrm, np.zeros(n), nrm


def bounds(p, g, d, n, **kw):
    args = [jnp.asarray(x) for x in (p, g, d, n)]
    lo = float(q1.q1_lower_bound(*args, **kw))
    up = float(q1.q1_upper_bound(*args, **kw))
    inner = q1.q1_exact_reference(p, g, d, n, num_edges=EDGES, **kw)
    outer = q1.q1_exact_reference(p, g, d, n, num_edges=EDGES, outer=True, **kw)
    return lo, inner, outer, up


def test_directions_deterministic_nested_unit():
    d64 = q1.wrench_directions(64)
    d128 = q1.wrench_directions(128)
    np.testing.assert_allclose(np.linalg.norm(d128, axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(d128[:64], d64)
    np.testing.assert_array_equal(np.abs(d64[:12]).sum(axis=1), 1.0)  # the 12 signed axes
    assert len({tuple(np.round(x, 9)) for x in d128}) == 128


@pytest.mark.parametrize("seed,n,torque_scale", [(4, 4, 1.0), (3, 6, 1.0), (2, 5, 1000.0)])
def test_lower_exact_upper(seed, n, torque_scale):
    with jax.enable_x64(True):
        lo, inner, outer, up = bounds(*contact_set(seed, n), torque_scale=torque_scale, **EXACT)
    assert inner > 0.0
    # Inscribed pyramids <= quadratic-cone Q1 <= circumscribed pyramids.
    assert lo <= outer * (1 + 1e-6)
    assert inner <= up * (1 + 1e-6)
    assert lo >= 0.5 * inner  # the SOCP bound is tight here (measured ~0.9 .. 1.0)


def test_upper_bound_nonincreasing_in_directions():
    p, g, d, n = contact_set(5, 5)
    with jax.enable_x64(True):
        ups = [
            float(q1.q1_upper_bound(p, g, d, n, num_directions=k, torque_scale=1000.0, **EXACT))
            for k in (64, 256, 1024, 4096)
        ]
        exact = q1.q1_exact_reference(p, g, d, n, num_edges=EDGES, torque_scale=1000.0, **EXACT)
    assert all(b <= a + 1e-12 for a, b in zip(ups, ups[1:]))
    assert ups[-1] < ups[0]
    assert ups[-1] >= exact


def test_more_directions_tighten_lower_bound():
    p, g, d, n = contact_set(6, 5)
    with jax.enable_x64(True):
        lo = [float(q1.q1_lower_bound(p, g, d, n, num_directions=k, **EXACT)) for k in (12, 64)]
    assert 0.0 < lo[0] <= lo[1] * (1 + 1e-6)


def one_sided(kind):
    rng = np.random.default_rng(7)
    if kind == "cap":  # all contacts on the top cap: every force pushes down
        theta = rng.uniform(0, 0.6, 6)
        phi = rng.uniform(0, 2 * np.pi, 6)
        n = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
        p = 0.04 * n
    else:  # all object normals parallel
        p = rng.normal(scale=0.03, size=(6, 3))
        n = np.tile([1.0, 0.0, 0.0], (6, 1))
    return p, -n, np.zeros(6), n


@pytest.mark.parametrize("kind", ["cap", "parallel"])
def test_no_force_closure_gives_zero(kind):
    p, g, d, n = one_sided(kind)
    with jax.enable_x64(True):
        lo, inner, outer, up = bounds(p, g, d, n, **EXACT)
    assert outer <= 1e-9
    assert abs(lo) <= 1e-6 and abs(up) <= 1e-6


def fd_check(fn, args, argnum, eps=1e-6, rtol=0.03):
    """Gradient of fn w.r.t. args[argnum] vs central differences (float64)."""
    x0 = np.asarray(args[argnum], np.float64)

    def of_x(x):
        return fn(*[x if k == argnum else args[k] for k in range(len(args))])

    value = jax.jit(of_x)
    grad = np.asarray(jax.jit(jax.grad(of_x))(jnp.asarray(x0)))
    fd = np.zeros_like(x0)
    for ix in np.ndindex(x0.shape):
        e = np.zeros_like(x0)
        e[ix] = eps
        fd[ix] = (float(value(x0 + e)) - float(value(x0 - e))) / (2 * eps)
    assert np.all(np.isfinite(grad))
    scale = np.abs(fd).max()
    assert scale > 0
    np.testing.assert_allclose(grad, fd, atol=rtol * scale)
    return grad


def inexact_set(seed=11, n=7):
    """Generic inexact contacts: distances, misaligned hand normals, all weights < 1."""
    p, g, d, n_ = contact_set(seed, n)
    rng = np.random.default_rng(seed + 1)
    d = rng.uniform(-0.01, 0.01, n)
    g = g + 0.2 * rng.normal(size=g.shape)
    return p, g, d, n_


@pytest.mark.parametrize("bound", ["lower", "upper"])
def test_gradients_match_finite_differences(bound):
    fn = q1.q1_lower_bound if bound == "lower" else q1.q1_upper_bound
    kw = dict(alpha=60.0, beta=8.0, torque_scale=1000.0, num_directions=32, **EXACT)
    with jax.enable_x64(True):
        args = [jnp.asarray(x) for x in inexact_set(n=6)]
        assert float(fn(*args, **kw)) > 0.0
        grads = [fd_check(lambda *a: fn(*a, **kw), args, k) for k in range(4)]
    if bound == "lower":  # the smooth bound spreads gradient over (almost) every contact
        assert np.sum(np.linalg.norm(grads[0], axis=1) > 1e-8) >= 5


def test_finite_gradients_at_singular_points():
    # Normals along the axes: a_par = 0 for the axis directions; d = 0 exactly.
    p = 0.04 * np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0.0]])
    n = p / 0.04
    exact_axes = [jnp.asarray(x, jnp.float32) for x in (p, -n, np.zeros(6), n)]
    no_closure = [jnp.asarray(x, jnp.float32) for x in one_sided("parallel")]
    for fn in (q1.q1_upper_bound, q1.q1_lower_bound):
        grad_fn = jax.jit(jax.grad(fn, argnums=(0, 1, 2, 3)))
        for args in (exact_axes, no_closure):  # the second: both bounds 0
            grads = grad_fn(*args)
            assert all(np.all(np.isfinite(np.asarray(gr))) for gr in grads)


@pytest.mark.parametrize("bound", ["lower", "upper"])
def test_jit_vmap_grad(bound):
    fn = q1.q1_lower_bound if bound == "lower" else q1.q1_upper_bound
    sets = [inexact_set(seed, 6) for seed in (21, 22, 23)]
    batch = [jnp.asarray(np.stack([s[k] for s in sets]), jnp.float32) for k in range(4)]
    vg = jax.jit(jax.vmap(jax.value_and_grad(fn, argnums=(0, 1, 2, 3))))
    values, grads = vg(*batch)
    assert values.shape == (3,)
    assert all(np.all(np.isfinite(np.asarray(gr))) for gr in grads)
    for i in range(3):
        single = float(fn(*[b[i] for b in batch]))
        np.testing.assert_allclose(float(values[i]), single, rtol=1e-4, atol=1e-7)


def test_upper_bound_has_no_callback_lower_bound_has_one():
    args = [jnp.asarray(x, jnp.float32) for x in inexact_set()]
    up = str(jax.make_jaxpr(jax.value_and_grad(q1.q1_upper_bound))(*args))
    lo = str(jax.make_jaxpr(q1.q1_lower_bound)(*args))
    assert "callback" not in up
    assert "callback" in lo


def test_weights_follow_eq2():
    d = jnp.array([0.0, 0.01, 0.0])
    n = jnp.array([[0.0, 0, 1], [0, 0, 1], [0, 0, 1]])
    g = jnp.array([[0.0, 0, -1], [0, 0, -1], [0, 1, 0]])
    w = q1.contact_weights(d, n, g, alpha=6.0, beta=8.0)
    np.testing.assert_allclose(np.asarray(w), [1.0, np.exp(-0.06), np.exp(-8.0)], rtol=1e-6)
