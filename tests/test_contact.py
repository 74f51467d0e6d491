"""Grasp'D contact model: leaky gradient against float64 finite differences; cones; wrenches."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspd_jax import contact


def _fd(f, x, eps=1e-7):
    return (f(x + eps) - f(x - eps)) / (2 * eps)


def _fd_coord(f, p, i, alpha, eps=1e-7):
    e = jnp.zeros(3).at[i].set(eps)
    return float((f(p + e, alpha) - f(p - e, alpha)) / (2 * eps))


@pytest.mark.parametrize("d", [-0.02, -1e-4, -3.0])
def test_leaky_matches_finite_differences_where_active(d):
    with jax.enable_x64(True):
        f = lambda x: contact.leaky_penetration(x, jnp.float64(0.3))  # noqa: E731
        g = jax.grad(f)(jnp.float64(d))
        assert float(g) == pytest.approx(float(_fd(f, jnp.float64(d))), rel=1e-8)
        assert float(g) == -1.0


def test_leaky_gradient_is_alpha_scaled_outside():
    """A point outside the object (d > 0): the true derivative is 0 (FD), the leaky one is
    alpha times the active-branch derivative, through the whole chain k_n * pen(sdf(p) - r)."""
    with jax.enable_x64(True):
        k_n = 1000.0
        center = jnp.zeros(3)

        def force(p, alpha):  # sphere of radius 5 cm
            d = jnp.linalg.norm(p - center) - 0.05
            return k_n * contact.leaky_penetration(d - 0.0, alpha)

        p_out = jnp.array([0.07, 0.01, -0.02])
        for alpha in (0.1, 0.01):
            g = jax.grad(force)(p_out, jnp.float64(alpha))
            # active-branch derivative of k_n * (-(|p| - R)) is -k_n * p/|p|
            expected = -alpha * k_n * p_out / jnp.linalg.norm(p_out)
            np.testing.assert_allclose(g, expected, rtol=1e-10)
            fd = [_fd_coord(force, p_out, i, alpha) for i in range(3)]
            np.testing.assert_allclose(fd, 0.0, atol=1e-9)  # the true gradient vanishes
        g0 = jax.grad(force)(p_out, jnp.float64(0.0))
        np.testing.assert_allclose(g0, 0.0)
        # inside: leaky == true gradient (finite differences)
        p_in = jnp.array([0.03, 0.0, 0.01])
        g_in = jax.grad(force)(p_in, jnp.float64(0.1))
        fd_in = [_fd_coord(force, p_in, i, 0.1) for i in range(3)]
        np.testing.assert_allclose(g_in, fd_in, rtol=1e-6)


def test_leaky_finite_at_zero_distance():
    g = jax.grad(lambda d: contact.leaky_penetration(d, 0.1))(0.0)
    assert np.isfinite(g)
    gn = jax.jacobian(contact.safe_normalize)(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(gn)))


def test_desired_forces_inside_friction_cone():
    key = jax.random.key(0)
    n = contact.safe_normalize(jax.random.normal(key, (50, 3)))
    logits = jax.random.normal(jax.random.key(1), (6, 50)) * 3
    b = jax.random.normal(jax.random.key(2), (6, 50, 2)) * 10
    f, fn = contact.desired_forces(n, logits, b, mu=0.5)
    normal_part = -jnp.einsum("wpi,pi->wp", f, n)
    tang = f + normal_part[..., None] * n
    np.testing.assert_allclose(normal_part, fn, rtol=1e-5, atol=1e-7)
    assert np.all(np.linalg.norm(np.asarray(tang), axis=-1) <= 0.5 * np.asarray(fn) + 1e-6)
    t1, t2 = contact.tangent_basis(n)
    np.testing.assert_allclose(jnp.sum(t1 * n, -1), 0.0, atol=1e-6)
    np.testing.assert_allclose(jnp.sum(t2 * t1, -1), 0.0, atol=1e-6)


def test_net_wrench_and_tasks():
    pts = jnp.array([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]])
    forces = jnp.array([[[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]])
    w = contact.net_wrench(pts, forces, jnp.zeros(3))
    np.testing.assert_allclose(w[0], [0, 2, 0, 0, 0, 0], atol=1e-7)
    forces = jnp.array([[[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]])
    w = contact.net_wrench(pts, forces, jnp.zeros(3))
    np.testing.assert_allclose(w[0], [0, 0, 0, 0, 0, 0.2], atol=1e-7)
    tasks = contact.task_wrenches(0.1, 9.81, torques=True, torque=0.01)
    assert tasks.shape == (12, 6)
    np.testing.assert_allclose(jnp.linalg.norm(tasks[:6, :3], axis=1), 0.981, rtol=1e-6)
