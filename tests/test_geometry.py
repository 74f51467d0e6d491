"""Analytic primitive SDFs and surface sampling against independent numpy oracles."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from graspd_jax import geometry

SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
BOX = int(mujoco.mjtGeom.mjGEOM_BOX)

# (type, MuJoCo geom_size) of the shapes under test, metres.
SHAPES = [
    (SPHERE, np.array([0.013, 0.0, 0.0])),
    (CAPSULE, np.array([0.009, 0.02, 0.0])),
    (CAPSULE, np.array([0.0105, 0.0, 0.0])),  # zero-length capsule = sphere
    (BOX, np.array([0.031, 0.0035, 0.049])),
    (BOX, np.array([0.01, 0.01, 0.01])),
]
SHAPE_IDS = ["sphere", "capsule", "capsule_h0", "box_flat", "cube"]


def oracle_sdf(geom_type: int, size: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Signed distance by projection onto the shape (numpy, float64). x (M, 3) -> (M,)."""
    if geom_type == SPHERE:
        return np.linalg.norm(x, axis=1) - size[0]
    if geom_type == CAPSULE:
        r, h = size[0], size[1]
        nearest = np.zeros_like(x)
        nearest[:, 2] = np.clip(x[:, 2], -h, h)  # closest point of the axis segment
        return np.linalg.norm(x - nearest, axis=1) - r
    half = size[:3]
    inside = np.all(np.abs(x) <= half, axis=1)
    out_dist = np.linalg.norm(x - np.clip(x, -half, half), axis=1)  # to the projection
    in_dist = np.min(half - np.abs(x), axis=1)  # to the nearest face
    return np.where(inside, -in_dist, out_dist)


def _sdf_batch(geom_type: int):
    return jax.jit(jax.vmap(lambda s, x: geometry.primitive_sdf(geom_type, s, x), (None, 0)))


def _grad_batch(geom_type: int):
    f = jax.grad(lambda x, s: geometry.primitive_sdf(geom_type, s, x))
    return jax.jit(jax.vmap(f, (0, None)))


@pytest.mark.parametrize("geom_type, size", SHAPES, ids=SHAPE_IDS)
def test_sdf_matches_oracle_inside_and_outside(geom_type, size):
    rng = np.random.default_rng(0)
    extent = np.maximum(size, size[0]) + 0.02
    x = rng.uniform(-extent, extent, size=(2000, 3))
    with jax.enable_x64(True):
        got = np.asarray(_sdf_batch(geom_type)(jnp.asarray(size), jnp.asarray(x)))
    want = oracle_sdf(geom_type, size, x)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.any(want < 0) and np.any(want > 0)
    # float32 path, the one the optimiser uses
    got32 = _sdf_batch(geom_type)(jnp.asarray(size, jnp.float32), jnp.asarray(x, jnp.float32))
    np.testing.assert_allclose(got32, want, atol=1e-7)


@pytest.mark.parametrize("geom_type, size", SHAPES, ids=SHAPE_IDS)
def test_gradient_is_unit_and_matches_finite_differences(geom_type, size):
    rng = np.random.default_rng(1)
    extent = np.maximum(size, size[0]) + 0.02
    x = rng.uniform(-extent, extent, size=(300, 3))
    with jax.enable_x64(True):
        g = np.asarray(_grad_batch(geom_type)(jnp.asarray(x), jnp.asarray(size)))
        eps = 1e-7
        plus = [oracle_sdf(geom_type, size, x + eps * e) for e in np.eye(3)]
        minus = [oracle_sdf(geom_type, size, x - eps * e) for e in np.eye(3)]
        fd = (np.stack(plus, axis=1) - np.stack(minus, axis=1)) / (2 * eps)
    # Away from the medial axis the SDF is smooth with a unit gradient.
    smooth = np.all(np.isfinite(fd), axis=1) & (np.abs(np.linalg.norm(fd, axis=1) - 1) < 1e-4)
    assert smooth.mean() > 0.9
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(g[smooth], fd[smooth], atol=1e-5)


@pytest.mark.parametrize(
    "geom_type, size, x",
    [
        (SPHERE, np.array([0.01, 0, 0]), np.zeros(3)),
        (CAPSULE, np.array([0.01, 0.02, 0]), np.zeros(3)),
        (CAPSULE, np.array([0.01, 0.02, 0]), np.array([0.0, 0.0, 0.015])),
        (CAPSULE, np.array([0.01, 0.02, 0]), np.array([0.0, 0.0, 0.02])),  # segment end
        (CAPSULE, np.array([0.01, 0.0, 0]), np.zeros(3)),
        (BOX, np.array([0.01, 0.02, 0.03]), np.zeros(3)),
        (BOX, np.array([0.01, 0.01, 0.01]), np.zeros(3)),  # cube: all faces tie
        (BOX, np.array([0.01, 0.02, 0.03]), np.array([0.01, 0.02, 0.03])),  # corner
        (BOX, np.array([0.01, 0.02, 0.03]), np.array([0.01, 0.0, 0.0])),  # on a face
    ],
)
def test_gradient_finite_at_singular_points(geom_type, size, x):
    f = jax.grad(lambda x: geometry.primitive_sdf(geom_type, jnp.asarray(size, jnp.float32), x))
    g = np.asarray(f(jnp.asarray(x, jnp.float32)))
    assert np.all(np.isfinite(g))


def test_box_gradient_on_a_face_is_the_face_normal():
    size = jnp.asarray([0.01, 0.02, 0.03], jnp.float32)
    g = jax.grad(lambda x: geometry.box_sdf(x, size))(jnp.asarray([0.002, -0.02, 0.01]))
    np.testing.assert_allclose(g, [0.0, -1.0, 0.0], atol=1e-7)


def test_safe_norm():
    v = jnp.asarray([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(geometry.safe_norm(v), [5.0, 0.0])
    g = jax.jacobian(lambda v: geometry.safe_norm(v).sum())(v)
    np.testing.assert_allclose(g, [[0.6, 0.8, 0.0], [0.0, 0.0, 0.0]], atol=1e-7)


def test_primitive_area():
    np.testing.assert_allclose(geometry.primitive_area(SPHERE, np.array([0.5, 0, 0])), np.pi)
    cap = geometry.primitive_area(CAPSULE, np.array([0.5, 1.0, 0]))
    np.testing.assert_allclose(cap, np.pi + 2 * np.pi * 0.5 * 2.0)
    np.testing.assert_allclose(geometry.primitive_area(BOX, np.array([0.5, 1.0, 1.5])), 22.0)


@pytest.mark.parametrize("geom_type, size", SHAPES, ids=SHAPE_IDS)
def test_surface_samples_on_surface_normals_are_sdf_gradient(geom_type, size):
    p, n = geometry.sample_primitive_surface(geom_type, size, 500, np.random.default_rng(2))
    assert p.shape == n.shape == (500, 3)
    np.testing.assert_allclose(np.abs(oracle_sdf(geom_type, size, p)), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    with jax.enable_x64(True):
        g = np.asarray(_grad_batch(geom_type)(jnp.asarray(p), jnp.asarray(size)))
    # Box edges/corners have a set of normals; random points avoid them almost surely.
    np.testing.assert_allclose(g, n, atol=1e-9)


def test_capsule_samples_are_area_uniform():
    size = np.array([0.01, 0.03, 0.0])
    p, _ = geometry.sample_primitive_surface(CAPSULE, size, 20000, np.random.default_rng(3))
    on_side = np.abs(p[:, 2]) < size[1]
    side_fraction = 4 * np.pi * size[0] * size[1] / geometry.primitive_area(CAPSULE, size)
    assert abs(on_side.mean() - side_fraction) < 0.015  # ~4 sigma of a binomial at n = 20000
    # uniform along the side: z of side points has the variance of U(-h, h)
    np.testing.assert_allclose(np.var(p[on_side, 2]), size[1] ** 2 / 3, rtol=0.05)


def test_box_samples_are_area_uniform():
    half = np.array([0.01, 0.02, 0.04])
    p, n = geometry.sample_primitive_surface(BOX, half, 20000, np.random.default_rng(4))
    face_area = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
    fraction = np.array([np.mean(np.abs(n[:, i]) > 0.5) for i in range(3)])
    np.testing.assert_allclose(fraction, face_area / face_area.sum(), atol=0.015)


def test_farthest_point_subset_spreads_points():
    rng = np.random.default_rng(5)
    cand, _ = geometry.sample_primitive_surface(SPHERE, np.array([1.0, 0, 0]), 800, rng)
    keep = geometry.farthest_point_subset(cand, 50)
    assert len(set(keep.tolist())) == 50

    def min_gap(pts):
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        return d[~np.eye(len(pts), dtype=bool)].min()

    assert min_gap(cand[keep]) > 2 * min_gap(cand[rng.choice(800, 50, replace=False)])
