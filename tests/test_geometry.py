"""Analytic primitive SDFs, the convex-polytope SDF and surface sampling against independent
numpy / trimesh oracles."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from graspd_jax import geometry, numerics

SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)

# (type, MuJoCo geom_size) of the shapes under test, metres.
SHAPES = [
    (SPHERE, np.array([0.013, 0.0, 0.0])),
    (CAPSULE, np.array([0.009, 0.02, 0.0])),
    (CAPSULE, np.array([0.0105, 0.0, 0.0])),  # zero-length capsule = sphere
    (BOX, np.array([0.031, 0.0035, 0.049])),
    (BOX, np.array([0.01, 0.01, 0.01])),
    (CYLINDER, np.array([0.0135, 0.015, 0.0])),  # Menagerie wrist axle
    (CYLINDER, np.array([0.011, 0.005, 0.0])),  # a flat disc
]
SHAPE_IDS = ["sphere", "capsule", "capsule_h0", "box_flat", "cube", "cylinder", "disc"]


def oracle_sdf(geom_type: int, size: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Signed distance by projection onto the shape (numpy, float64). x (M, 3) -> (M,)."""
    if geom_type == SPHERE:
        return np.linalg.norm(x, axis=1) - size[0]
    if geom_type == CAPSULE:
        r, h = size[0], size[1]
        nearest = np.zeros_like(x)
        nearest[:, 2] = np.clip(x[:, 2], -h, h)  # closest point of the axis segment
        return np.linalg.norm(x - nearest, axis=1) - r
    if geom_type == CYLINDER:
        r, h = size[0], size[1]
        rho = np.linalg.norm(x[:, :2], axis=1)
        inside = (rho <= r) & (np.abs(x[:, 2]) <= h)
        # projection onto the solid cylinder: clamp the radius and the height
        scale = np.where(rho > r, r / np.maximum(rho, 1e-300), 1.0)
        proj = np.concatenate([x[:, :2] * scale[:, None], np.clip(x[:, 2:], -h, h)], axis=1)
        return np.where(inside, -np.minimum(r - rho, h - np.abs(x[:, 2])),
                        np.linalg.norm(x - proj, axis=1))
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
        (CYLINDER, np.array([0.01, 0.02, 0]), np.zeros(3)),  # centre
        (CYLINDER, np.array([0.01, 0.02, 0]), np.array([0.0, 0.0, 0.015])),  # on the axis
        (CYLINDER, np.array([0.01, 0.01, 0]), np.array([0.0, 0.0, 0.0])),  # r = h: ties
        (CYLINDER, np.array([0.01, 0.02, 0]), np.array([0.01, 0.0, 0.02])),  # rim
        (CYLINDER, np.array([0.01, 0.02, 0]), np.array([0.0, 0.0, 0.03])),  # above the axis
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
    np.testing.assert_allclose(numerics.safe_norm(v), [5.0, 0.0])
    g = jax.jacobian(lambda v: numerics.safe_norm(v).sum())(v)
    np.testing.assert_allclose(g, [[0.6, 0.8, 0.0], [0.0, 0.0, 0.0]], atol=1e-7)


def test_primitive_area():
    np.testing.assert_allclose(geometry.primitive_area(SPHERE, np.array([0.5, 0, 0])), np.pi)
    cap = geometry.primitive_area(CAPSULE, np.array([0.5, 1.0, 0]))
    np.testing.assert_allclose(cap, np.pi + 2 * np.pi * 0.5 * 2.0)
    np.testing.assert_allclose(geometry.primitive_area(BOX, np.array([0.5, 1.0, 1.5])), 22.0)
    cyl = geometry.primitive_area(CYLINDER, np.array([0.5, 1.0, 0]))
    np.testing.assert_allclose(cyl, 2 * np.pi * 0.25 + 2 * np.pi * 0.5 * 2.0)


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


# ------------------------------------------------------------------ convex polytopes (mesh)


@pytest.fixture(scope="module")
def polytope():
    """A random convex polytope: hull vertices (V,3), faces (F,3), planes (F,4) and qhull's
    own outward plane equations (F,4) as (n, -d)."""
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(60, 3)) * np.array([0.008, 0.009, 0.015])
    verts = pts[ConvexHull(pts).vertices]
    hull = ConvexHull(verts)
    return verts, hull.simplices, geometry.hull_planes(verts, hull.simplices), hull.equations


def _closest_on_triangles(x, tri):
    """(M, F) distances of points x (M,3) to triangles tri (F,3,3), by projection onto the
    plane clamped into the triangle (Ericson, Real-Time Collision Detection 5.1.5)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    out = np.empty((x.shape[0], tri.shape[0]))
    for i, p in enumerate(x):
        ab, ac, ap = b - a, c - a, p - a
        d1, d2 = np.einsum("fi,fi->f", ab, ap), np.einsum("fi,fi->f", ac, ap)
        bp, cp = p - b, p - c
        d3, d4 = np.einsum("fi,fi->f", ab, bp), np.einsum("fi,fi->f", ac, bp)
        d5, d6 = np.einsum("fi,fi->f", ab, cp), np.einsum("fi,fi->f", ac, cp)
        va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        q = a + ab * v[:, None] + ac * w[:, None]  # interior projection
        with np.errstate(divide="ignore", invalid="ignore"):
            e_ab = a + ab * (d1 / (d1 - d3))[:, None]
            e_ac = a + ac * (d2 / (d2 - d6))[:, None]
            e_bc = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]
        cases = [
            (d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (d6 >= 0) & (d5 <= d6),
            (vc <= 0) & (d1 >= 0) & (d3 <= 0), (vb <= 0) & (d2 >= 0) & (d6 <= 0),
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
        ]
        choices = [a, b, c, e_ab, e_ac, e_bc]
        for cond, val in zip(cases[::-1], choices[::-1]):
            q = np.where(cond[:, None], val, q)
        out[i] = np.linalg.norm(p - q, axis=1)
    return out


def _brute_polytope_sdf(verts, faces, equations, x):
    """Exact signed distance: to the nearest point of any face; inside by qhull's planes."""
    dist = _closest_on_triangles(x, verts[faces]).min(axis=1)
    inside = np.all(x @ equations[:, :3].T + equations[:, 3] <= 0, axis=1)
    return np.where(inside, -dist, dist)


def test_hull_planes_outward_and_tight(polytope):
    verts, faces, planes, equations = polytope
    np.testing.assert_allclose(np.linalg.norm(planes[:, :3], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(planes[:, :3], equations[:, :3], atol=1e-9)  # qhull: outward
    np.testing.assert_allclose(planes[:, 3], -equations[:, 3], atol=1e-12)
    heights = verts @ planes[:, :3].T - planes[:, 3]  # (V, F)
    assert heights.max() < 1e-12  # every vertex inside every plane
    np.testing.assert_allclose(heights[faces, np.arange(len(faces))[:, None]], 0.0, atol=1e-12)


def test_convex_sdf_exact_inside_lower_bound_outside(polytope):
    verts, faces, planes, equations = polytope
    rng = np.random.default_rng(6)
    x = rng.uniform(-0.03, 0.03, size=(1500, 3))
    want = _brute_polytope_sdf(verts, faces, equations, x)
    with jax.enable_x64(True):
        f = jax.jit(jax.vmap(geometry.convex_sdf, (0, None)))
        got = np.asarray(f(jnp.asarray(x), jnp.asarray(planes)))
    inside = want < 0
    assert inside.sum() > 20 and (~inside).sum() > 100
    np.testing.assert_allclose(got[inside], want[inside], atol=1e-12)
    assert np.all(got[~inside] > 0) and np.all(got[~inside] <= want[~inside] + 1e-12)
    # the bound is exact where the nearest point is inside a face: a good share of points
    assert np.mean(np.abs(got[~inside] - want[~inside]) < 1e-12) > 0.1


def test_convex_sdf_gradient_is_face_normal_and_finite_at_singular_points(polytope):
    verts, faces, planes, _ = polytope
    grad = jax.jit(jax.grad(lambda x: geometry.convex_sdf(x, jnp.asarray(planes, jnp.float32))))
    centroid = verts.mean(axis=0)
    tri = verts[faces[0]]
    points = [centroid, verts[0], 0.5 * (tri[0] + tri[1]), tri.mean(axis=0),
              centroid + np.array([0.0, 0.0, 0.1])]  # centre, vertex, edge, face, far
    for x in points:
        g = np.asarray(grad(jnp.asarray(x, jnp.float32)))
        assert np.all(np.isfinite(g)) and 0.99 < np.linalg.norm(g) < 1.01
    g = np.asarray(grad(jnp.asarray(tri.mean(axis=0), jnp.float32)))  # face centre
    np.testing.assert_allclose(g, planes[0, :3], atol=1e-5)


def test_hull_samples_on_surface_area_uniform(polytope):
    verts, faces, planes, _ = polytope
    n_samples = 20000
    p, n = geometry.sample_hull_surface(verts, faces, n_samples, np.random.default_rng(7))
    with jax.enable_x64(True):
        d = np.asarray(jax.vmap(geometry.convex_sdf, (0, None))(jnp.asarray(p), planes))
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    tri = verts[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    np.testing.assert_allclose(geometry.triangle_areas(verts, faces), area, rtol=1e-12)
    face = np.argmax(n @ planes[:, :3].T, axis=1)  # each sample's normal is its face's
    share = np.bincount(face, minlength=len(faces)) / n_samples
    big = np.argsort(area)[-5:]
    np.testing.assert_allclose(share[big], (area / area.sum())[big], atol=0.01)
