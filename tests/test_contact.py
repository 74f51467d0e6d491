"""Grasp'D contact model: leaky gradient against float64 finite differences; cones; wrenches."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspd_jax import contact, numerics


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
    gn = jax.jacobian(numerics.safe_normalize)(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(gn)))


def test_desired_forces_inside_friction_cone():
    key = jax.random.key(0)
    n = numerics.safe_normalize(jax.random.normal(key, (50, 3)))
    logits = jax.random.normal(jax.random.key(1), (6, 50)) * 3
    b = jax.random.normal(jax.random.key(2), (6, 50, 2)) * 10
    f, fn = contact.desired_forces(n, logits, b, mu=0.5)
    normal_part = -jnp.einsum("wpi,pi->wp", f, n)
    tang = f + normal_part[..., None] * n
    np.testing.assert_allclose(normal_part, fn, rtol=1e-5, atol=1e-7)
    assert np.all(np.linalg.norm(np.asarray(tang), axis=-1) <= 0.5 * np.asarray(fn) + 1e-6)
    t1, t2 = numerics.tangent_basis(n)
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


def test_task_residual_counts_only_forces_where_the_hand_touches():
    from graspd_jax.objectives.graspd import task_residual

    # two samples on the x axis either side of the object; one task: a 1 N pull along +x
    # (ext is the external wrench, the forces must cancel it)
    pts = jnp.array([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]])
    ext = jnp.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    forces = jnp.array([[[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])  # the +x sample pushes -x
    length = jnp.asarray(0.05)
    args = dict(band=0.005, softness=0.002)
    touching = task_residual(pts, forces, jnp.array([0.0, 0.0]), ext, length, **args)
    a = 1.0 / (1.0 + np.exp(-2.5))  # sigmoid((5 mm - 0) / 2 mm)
    np.testing.assert_allclose(touching, (1.0 - a) ** 2, rtol=1e-5)
    # the same force from a sample 3 cm off the surface holds (almost) nothing
    far = task_residual(pts, forces, jnp.array([0.03, 0.0]), ext, length, **args)
    np.testing.assert_allclose(far, (1.0 - 1.0 / (1.0 + np.exp(12.5))) ** 2, rtol=1e-5)
    # band 0: every sample's force counts wherever it is (the original relaxation)
    np.testing.assert_allclose(
        task_residual(pts, forces, jnp.array([0.03, 0.0]), ext, length, band=0.0,
                      softness=0.002), 0.0, atol=1e-12)
    # a force off the axis leaves a torque, scaled by 1 / length
    off = jnp.array([[[0.0, -1.0, 0.0], [0.0, 0.0, 0.0]]])
    ext_y = jnp.array([[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        task_residual(pts, off, jnp.zeros(2), ext_y, length, band=0.0, softness=0.002),
        (0.05 / 0.05) ** 2, rtol=1e-5)


def _sphere_samples(n=4000, radius=0.05):
    v = np.random.default_rng(0).normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * radius, v


@pytest.mark.parametrize("cap, expected", [(-1.0, 0.0), (0.0, 0.25), (0.5, 0.5625)])
def test_enclosure_of_spherical_caps_matches_the_closed_form(cap, expected):
    # contacts on the cap z > cap of a sphere: the mean inward unit normal has length
    # (1 + cap) / 2 (the area-mean of n_z over a cap of uniform samples), no torque, so the
    # loss is ((1 + cap) / 2)^2.
    from graspd_jax.objectives import graspd

    pts, n = _sphere_samples()
    d = np.where(n[:, 2] > cap, 0.0, 0.05)
    e = graspd.enclosure(jnp.asarray(pts), jnp.asarray(n), jnp.asarray(d), jnp.asarray(0.05),
                         band=0.005, softness=1e-4)
    assert float(e) == pytest.approx(expected, abs=0.01)


def test_enclosure_torque_and_float64_gradient():
    from graspd_jax.objectives import graspd

    with jax.enable_x64(True):
        # two contacts pushing +y and -y at x = +-0.1 (a couple): no net force, torque 0.2
        pts = jnp.array([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]], jnp.float64)
        n = jnp.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]], jnp.float64)
        d = jnp.zeros(2, jnp.float64)
        kw = dict(band=0.005, softness=0.002)
        e = graspd.enclosure(pts, n, d, jnp.float64(0.1), **kw)
        assert float(e) == pytest.approx(1.0, rel=1e-4)  # |tau| / (A L) = 0.2 / (2 * 0.1)

        f = lambda dd: graspd.enclosure(pts, n, dd, jnp.float64(0.1), **kw)  # noqa: E731
        x = jnp.array([0.001, -0.002], jnp.float64)
        g = jax.grad(f)(x)
        for i in range(2):
            e_i = jnp.zeros(2, jnp.float64).at[i].set(1e-7)
            assert float(g[i]) == pytest.approx(float((f(x + e_i) - f(x - e_i)) / 2e-7),
                                                rel=1e-5, abs=1e-9)
        # no contact anywhere and zero normals: finite value and gradient
        z = jnp.zeros((3, 3), jnp.float64)
        g0 = jax.grad(lambda p: graspd.enclosure(p, z, jnp.ones(3), 0.1, **kw))(z)
        assert np.all(np.isfinite(np.asarray(g0)))


def test_escape_margin_of_one_sided_and_surrounding_contacts():
    from graspd_jax import execution

    _, n = _sphere_samples(2000)
    n = jnp.asarray(n, jnp.float32)
    # contacts on the cap z > 0.5 (within 60 deg of +z): the object escapes along -z,
    # leaving every contact at >= 30 deg to its tangent plane: margin sin(30 deg) = 0.5
    cap = jnp.asarray(n[:, 2] > 0.5)
    assert 0.46 <= float(execution.escape_margin(n, cap)) <= 0.5
    # contacts all round: no escape
    assert float(execution.escape_margin(n, jnp.ones(len(n), bool))) < -0.9
    # two opposed contacts (a pinch): the object can still slide along the plane between them
    pinch = jnp.array([[1.0, 0, 0], [-1.0, 0, 0]])
    assert float(execution.escape_margin(pinch, jnp.ones(2, bool))) == pytest.approx(0.0,
                                                                                      abs=0.01)
    # no contact
    assert float(execution.escape_margin(n, jnp.zeros(len(n), bool))) == 1.0


def test_enclosure_by_group_counts_each_finger_once():
    from graspd_jax.objectives import graspd

    # ten palm samples press along +x, one fingertip sample along -x, all at the surface
    n = np.zeros((11, 3))
    n[:10, 0], n[10, 0] = -1.0, 1.0  # outward normals
    pts = -0.05 * n
    d = np.zeros(11)
    kw = dict(band=0.005, softness=0.002)
    args = (jnp.asarray(pts), jnp.asarray(n), jnp.asarray(d), jnp.asarray(0.05))
    a = 1.0 / (1.0 + np.exp(-2.5))  # sigmoid(band / softness)
    per_sample = (9 * a / (11 * a)) ** 2
    assert float(graspd.enclosure(*args, **kw)) == pytest.approx(per_sample, rel=1e-4)
    w_palm, w_tip = 10 * a / (10 * a + 1), a / (a + 1)
    grouped = ((w_palm - w_tip) / (w_palm + w_tip)) ** 2
    groups = np.array([0] * 10 + [1])
    assert float(graspd.enclosure(*args, **kw, groups=groups)) == pytest.approx(grouped,
                                                                                rel=1e-4)
    assert grouped < per_sample


def _cube_sdf(h: float):
    """The exact signed distance of the cube [-h, h]^3 (its gradient undefined on the faces)."""
    def box(x):
        q = jnp.abs(x) - h
        return jnp.linalg.norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q), 0.0)
    return box


def _ring(angles, radius=0.05, z=0.0):
    return jnp.array([[radius * np.cos(a), radius * np.sin(a), z] for a in angles], jnp.float64)


def test_opposition_wrench_closed_forms():
    from graspd_jax.objectives import graspd

    with jax.enable_x64(True):
        r = 0.05
        near = jnp.array([0.0, 0.0, 0.0, 0.02], jnp.float64)  # tip 3 is the far one
        # thumb at angle 0, the 2 closest fingers at pi +- 0.3 on a sphere (normals radial:
        # no torque); the far finger at angle 1 does not count
        p = _ring([0.0, np.pi - 0.3, np.pi + 0.3, 1.0])
        e = graspd.opposition_wrench(p, p / r, near, 0, 2, jnp.float64(r))
        assert float(e) == pytest.approx(((1.0 - np.cos(0.3)) / 2) ** 2, rel=1e-9)
        # every tip on one side: |(1 + 1/2 + 1/2) / 2|^2 = 1
        p = _ring([0.0, 0.0, 0.0, 2.0])
        assert float(graspd.opposition_wrench(p, p / r, near, 0, 2, r)) == pytest.approx(1.0)
        # the thumb may be any index; k = 1 opposes it to the single closest finger
        p = _ring([np.pi, 0.0, 2.0, 1.0])
        d = jnp.array([0.0, 0.01, 0.03, 0.02], jnp.float64)
        assert float(graspd.opposition_wrench(p, p / r, d, 1, 1, r)) == pytest.approx(0.0,
                                                                                   abs=1e-20)
        # balanced forces on parallel lines a distance 2 h apart (a couple): torque only,
        # |2 h * 1| / (2 L) with the thumb pressing -y at x = h and the finger +y at x = -h
        h = 0.02
        p = jnp.array([[h, 0.0, 0.0], [-h, 0.0, 0.0]], jnp.float64)
        n = jnp.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]], jnp.float64)
        e = graspd.opposition_wrench(p, n, jnp.zeros(2), 0, 1, jnp.float64(0.1))
        assert float(e) == pytest.approx((2 * h / (2 * 0.1)) ** 2, rel=1e-9)


def test_opposition_wrench_float64_gradient_and_finite_at_zero_normals():
    from graspd_jax.objectives import graspd

    with jax.enable_x64(True):
        d = jnp.array([0.0, 0.001, 0.002, 0.02], jnp.float64)

        def f(p):  # normals of a sphere at the points, as the SDF gradient gives them
            n = p / jnp.linalg.norm(p, axis=1, keepdims=True)
            return graspd.opposition_wrench(p, n, d, 0, 2, jnp.float64(0.08))

        p = _ring([0.3, 2.0, 2.9, 1.0]) + jnp.array([0.0, 0.0, 0.01])
        g = np.asarray(jax.grad(f)(p))
        assert np.abs(g).max() > 1.0  # the thumb is pulled round, not left where it is
        for i in range(4):
            for j in range(3):
                e = jnp.zeros((4, 3), jnp.float64).at[i, j].set(1e-7)
                assert g[i, j] == pytest.approx(float((f(p + e) - f(p - e)) / 2e-7),
                                                rel=1e-5, abs=1e-8)
        z = jnp.zeros((4, 3), jnp.float64)
        g0 = jax.grad(lambda p: graspd.opposition_wrench(p, z, d, 0, 2, 0.1))(z)
        assert np.all(np.isfinite(np.asarray(g0)))


def test_antipodality_closed_forms_on_a_sphere_and_a_box():
    from graspd_jax.objectives import graspd

    with jax.enable_x64(True):
        r = 0.05
        sphere = lambda x: jnp.linalg.norm(x) - r  # noqa: E731
        near = jnp.array([0.0, 0.0, 0.0, 0.02], jnp.float64)  # tip 3 is the far one
        # the thumb opposite both fingers (a diameter each): 0; the far finger does not count
        p = _ring([0.0, np.pi, np.pi, 1.0])
        assert float(graspd.antipodality(p, near, 0, 2, sphere)) == pytest.approx(0.0,
                                                                                 abs=1e-12)
        # a quarter turn apart: midpoint r / sqrt 2 from the centre, half distance r / sqrt 2
        p = _ring([0.0, np.pi / 2, np.pi / 2, 1.0])
        rho = (r - r / np.sqrt(2)) / (r / np.sqrt(2))
        assert float(graspd.antipodality(p, near, 0, 2, sphere)) == pytest.approx(
            (1 - rho) ** 2, rel=1e-9)
        # the thumb may be any index; k = 1 takes the closest finger (index 3 here)
        p = _ring([1.0, 0.3, 2.0, 0.3 + np.pi])
        d = jnp.array([0.02, 0.0, 0.03, 0.005], jnp.float64)
        assert float(graspd.antipodality(p, d, 1, 1, sphere)) == pytest.approx(0.0, abs=1e-12)
        # a 4 cm cube: opposite faces 0; adjacent faces 5 mm from their shared edge: midpoint
        # 2.5 mm deep, half distance 2.5 sqrt 2 mm, rho = 1 / sqrt 2; two points of one face
        # (midpoint on the surface): 1
        h = 0.02
        box = _cube_sdf(h)

        t = jnp.array([[-h, 0.0, 0.0], [h, 0.0, 0.0]], jnp.float64)
        assert float(graspd.antipodality(t, jnp.zeros(2), 0, 1, box)) == pytest.approx(0.0,
                                                                                   abs=1e-12)
        t = jnp.array([[-h, -h + 0.005, 0.0], [-h + 0.005, -h, 0.0]], jnp.float64)
        e = float(graspd.antipodality(t, jnp.zeros(2), 0, 1, box))
        assert e == pytest.approx((1 - 1 / np.sqrt(2)) ** 2, rel=1e-6)
        t = jnp.array([[-h, 0.0, 0.0], [-h, 0.01, 0.0]], jnp.float64)
        assert float(graspd.antipodality(t, jnp.zeros(2), 0, 1, box)) == pytest.approx(1.0)


def test_cone_violation_closed_forms_on_a_box_and_a_sphere():
    from graspd_jax.objectives import graspd

    mu = 0.5
    c = 1.0 / np.sqrt(1.0 + mu * mu)  # cos(atan mu)
    with jax.enable_x64(True):
        h, e = 0.02, 1e-4  # a 4 cm cube; contacts 0.1 mm outside (the SDF's normal defined)
        box = _cube_sdf(h)

        z = jnp.zeros(2, jnp.float64)
        # opposite faces, and anywhere on them within the cone: 0
        t = jnp.array([[-h - e, 0.0, 0.0], [h + e, 0.0, 0.0]], jnp.float64)
        assert float(graspd.cone_violation(t, z, 0, 1, box, mu)) == pytest.approx(0.0, abs=1e-12)
        # opposite faces, offset 3 cm along them: u 36.7 degrees off the normals, outside
        t = jnp.array([[-h - e, -0.015, 0.0], [h + e, 0.015, 0.0]], jnp.float64)
        u = np.array([2 * (h + e), 0.03, 0.0]) / np.hypot(2 * (h + e), 0.03)
        out = c - u[0]
        assert out > 0.05
        assert float(graspd.cone_violation(t, z, 0, 1, box, mu)) == pytest.approx(
            (2 * out) ** 2 / c**2, rel=1e-6, abs=1e-12)
        # adjacent faces 5 mm from their edge: the segment at 45 degrees to both normals
        t = jnp.array([[-h - e, -h + 0.005, 0.0], [-h + 0.005, -h - e, 0.0]], jnp.float64)
        assert float(graspd.cone_violation(t, z, 0, 1, box, mu)) == pytest.approx(
            (2 * (c - 1 / np.sqrt(2))) ** 2 / c**2, rel=1e-6)
        # both on one face: the segment along the face, 1 + 1 outside, 4
        t = jnp.array([[-h - e, 0.0, 0.0], [-h - e, 0.01, 0.0]], jnp.float64)
        assert float(graspd.cone_violation(t, z, 0, 1, box, mu)) == pytest.approx(4.0)
        # a sphere: any diameter 0; k = 2 of 3 fingers, the far one (index 3) not counted
        sphere = lambda x: jnp.linalg.norm(x) - 0.05  # noqa: E731
        near = jnp.array([0.0, 0.0, 0.0, 0.02], jnp.float64)
        p = _ring([0.0, np.pi, np.pi, 1.0])
        assert float(graspd.cone_violation(p, near, 0, 2, sphere, mu)) == pytest.approx(
            0.0, abs=1e-12)
        # a chord at angle a apart: u at (pi - a) / 2 to each normal
        a = np.pi / 2
        p = _ring([0.0, a, a, 1.0])
        out = max(c - np.cos((np.pi - a) / 2), 0.0)
        assert float(graspd.cone_violation(p, near, 0, 2, sphere, mu)) == pytest.approx(
            (2 * out) ** 2 / c**2, rel=1e-9)


@pytest.mark.parametrize("term, angles", [("antipodality", [0.3, 2.0, 2.9, 1.0]),
                                          ("cone_violation", [0.3, 2.0, 2.5, 1.0])])
def test_thumb_terms_float64_gradient_and_finite_at_coincident_contacts(term, angles):
    from graspd_jax.objectives import graspd

    extra = (0.5,) if term == "cone_violation" else ()  # mu
    with jax.enable_x64(True):
        d = jnp.array([0.0, 0.001, 0.002, 0.02], jnp.float64)
        sphere = lambda x: jnp.linalg.norm(x) - 0.05  # noqa: E731

        def f(p):
            return getattr(graspd, term)(p, d, 0, 2, sphere, *extra)

        p = _ring(angles) + jnp.array([0.0, 0.0, 0.01])
        g = np.asarray(jax.grad(f)(p))
        assert np.abs(g[0]).max() > 1.0  # the thumb is pulled round
        for i in range(4):
            for j in range(3):
                e = jnp.zeros((4, 3), jnp.float64).at[i, j].set(1e-7)
                assert g[i, j] == pytest.approx(float((f(p + e) - f(p - e)) / 2e-7),
                                                rel=1e-5, abs=1e-8)
        same = _ring([0.5, 0.5, 0.5, 0.5])
        assert np.all(np.isfinite(np.asarray(jax.grad(f)(same))))
