"""Signed-distance grids against analytic shapes, exact mesh distance and finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from graspd_jax import sdf as sdf_lib
from graspd_jax.objects import load_mesh

RESOLUTION = 32
NUM_SURFACE = 256
SPHERE_R = 0.035
BOX = np.array([0.05, 0.06, 0.08])
CYL_R, CYL_H = 0.03, 0.12
POLYGON_TOL = 2e-4  # how far the tessellated shapes stray from the analytic ones, m


def sphere_sdf(x):
    return np.linalg.norm(x, axis=-1) - SPHERE_R


def box_sdf(x):
    q = np.abs(x) - BOX / 2
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def cylinder_sdf(x):
    q = np.stack([np.linalg.norm(x[:, :2], axis=-1) - CYL_R, np.abs(x[:, 2]) - CYL_H / 2], -1)
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


ANALYTIC = {"sphere": sphere_sdf, "box": box_sdf, "cylinder": cylinder_sdf}


def _export(tmp, name, tm):
    path = tmp / f"{name}.obj"
    tm.export(path)
    return path


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    """name -> (Mesh, ObjectSDF), built once per module at RESOLUTION."""
    tmp = tmp_path_factory.mktemp("shapes")
    made = {
        "sphere": trimesh.creation.icosphere(subdivisions=4, radius=SPHERE_R),
        "box": trimesh.creation.box(extents=BOX),
        "cylinder": trimesh.creation.cylinder(radius=CYL_R, height=CYL_H, sections=128),
    }
    out = {}
    for name, tm in made.items():
        mesh = load_mesh(_export(tmp, name, tm))
        grid = sdf_lib.build_sdf(
            mesh, RESOLUTION, cache_dir=tmp / "cache", num_surface=NUM_SURFACE
        )
        out[name] = (mesh, grid)
    return out


def _half_voxel_diagonal(grid):
    return 0.5 * float(np.linalg.norm(np.asarray(grid.spacing)))


def _inside_points(grid, n, seed):
    rng = np.random.default_rng(seed)
    lo = np.asarray(grid.lo, np.float64)
    hi = lo + np.asarray(grid.spacing, np.float64) * (RESOLUTION - 1)
    return rng.uniform(lo, hi, size=(n, 3))


values = jax.jit(jax.vmap(sdf_lib.sdf_value, in_axes=(None, 0)))
values_and_grads = jax.jit(jax.vmap(sdf_lib.sdf_value_and_grad, in_axes=(None, 0)))
autodiff_grads = jax.jit(jax.vmap(jax.grad(sdf_lib.sdf_value, argnums=1), in_axes=(None, 0)))


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_grid_matches_analytic(shapes, name):
    mesh, grid = shapes[name]
    x = _inside_points(grid, 4000, seed=1)
    truth = ANALYTIC[name](x)
    got = np.asarray(values(grid, jnp.asarray(x, jnp.float32)))
    err = np.abs(got - truth)
    tol = _half_voxel_diagonal(grid)
    assert err.max() < tol, (err.max(), tol)
    near = np.abs(truth) < 0.01
    assert np.median(err[near]) < 0.1 * tol
    clear = np.abs(truth) > tol
    assert np.all(np.sign(got[clear]) == np.sign(truth[clear]))


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_mesh_distance_matches_analytic(shapes, name):
    mesh, grid = shapes[name]
    x = _inside_points(grid, 2000, seed=2)
    np.testing.assert_allclose(sdf_lib.mesh_distance(mesh, x), ANALYTIC[name](x), atol=POLYGON_TOL)


def test_grid_nodes_hold_exact_distances(shapes):
    mesh, grid = shapes["box"]
    idx = np.random.default_rng(3).integers(0, RESOLUTION, size=(200, 3))
    nodes = np.asarray(grid.lo, np.float64) + np.asarray(grid.spacing, np.float64) * idx
    stored = np.asarray(grid.grid)[idx[:, 0], idx[:, 1], idx[:, 2]]
    np.testing.assert_allclose(stored, sdf_lib.mesh_distance(mesh, nodes), atol=1e-6)
    np.testing.assert_allclose(stored, box_sdf(nodes), atol=1e-6)


def test_grid_frame_is_padded_bounding_box(shapes):
    mesh, grid = shapes["box"]
    padding = 0.04
    lo = np.asarray(grid.lo)
    hi = lo + np.asarray(grid.spacing) * (RESOLUTION - 1)
    np.testing.assert_allclose(lo, mesh.vertices.min(0) - padding, atol=1e-6)
    np.testing.assert_allclose(hi, mesh.vertices.max(0) + padding, atol=1e-6)


def _outward_rays(grid, n, seed):
    """Points from the grid border out to 0.5 m, along random directions: (n, S, 3)."""
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    lo = np.asarray(grid.lo, np.float64)
    hi = lo + np.asarray(grid.spacing, np.float64) * (RESOLUTION - 1)
    # distance along each ray to the grid box (the box contains the origin)
    exit_t = np.min(np.where(dirs > 0, hi / dirs, lo / dirs), axis=1)
    ts = exit_t[:, None] + np.linspace(1e-3, 0.5, 40)[None, :]
    return dirs, ts[..., None] * dirs[:, None, :]


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_outside_grid_grows_outwards(shapes, name):
    _, grid = shapes[name]
    dirs, x = _outward_rays(grid, 64, seed=4)
    flat = jnp.asarray(x.reshape(-1, 3), jnp.float32)
    v, g = values_and_grads(grid, flat)
    v = np.asarray(v).reshape(x.shape[:2])
    g = np.asarray(g).reshape(x.shape)
    truth = ANALYTIC[name](x.reshape(-1, 3)).reshape(x.shape[:2])
    voxel = 2 * _half_voxel_diagonal(grid)
    assert np.all(v >= truth - voxel)
    assert np.all(np.diff(v, axis=1) > 0)
    assert np.all(np.isfinite(g))
    assert np.all(np.einsum("nsk,nk->ns", g, dirs) > 0)


def _off_plane_points(grid, x, h):
    """Keeps points at least 2h (in index units) away from every grid plane."""
    u = (x - np.asarray(grid.lo, np.float64)) / np.asarray(grid.spacing, np.float64)
    frac = np.abs(u - np.round(u))
    margin = 2 * h / np.asarray(grid.spacing, np.float64)
    return x[np.all(frac > margin, axis=1)]


@pytest.mark.parametrize("where", ["inside", "outside"])
def test_gradient_matches_float64_finite_differences(shapes, where):
    _, grid = shapes["sphere"]
    h = 1e-6
    if where == "inside":
        x = _inside_points(grid, 300, seed=5)
    else:
        x = _outward_rays(grid, 20, seed=6)[1][:, ::4].reshape(-1, 3)
    x = _off_plane_points(grid, x, h)
    assert len(x) > 50
    with jax.enable_x64(True):

        @jax.jit
        def grads(grid, xs):
            eye = jnp.eye(3, dtype=jnp.float64)
            fd = jnp.stack(
                [
                    (sdf_lib.sdf_values(grid, xs + h * e) - sdf_lib.sdf_values(grid, xs - h * e))
                    / (2 * h)
                    for e in eye
                ],
                axis=-1,
            )
            _, analytic = jax.vmap(sdf_lib.sdf_value_and_grad, in_axes=(None, 0))(grid, xs)
            auto = jax.vmap(jax.grad(sdf_lib.sdf_value, argnums=1), in_axes=(None, 0))(grid, xs)
            return fd, analytic, auto

        grid64 = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), grid)
        fd, analytic, auto = grads(grid64, jnp.asarray(x, jnp.float64))
        assert fd.dtype == jnp.float64
        np.testing.assert_allclose(np.asarray(analytic), np.asarray(fd), atol=1e-6)
        np.testing.assert_allclose(np.asarray(auto), np.asarray(fd), atol=1e-6)


def _singular_points(grid):
    """Grid nodes, the centre, grid corners and faces, points far outside: (M,3) float32."""
    lo = np.asarray(grid.lo)
    sp = np.asarray(grid.spacing)
    hi = lo + sp * (RESOLUTION - 1)
    idx = np.random.default_rng(7).integers(0, RESOLUTION, size=(50, 3))
    nodes = lo + sp * idx
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                        for c in (lo[2], hi[2])])
    faces = np.array([lo * (1 - e) + e * np.where(np.arange(3) == k, hi, 0.0)
                      for k in range(3) for e in (0.0, 1.0)])
    far = np.array([[1.0, 0, 0], [0, -2.0, 0], [0, 0, 3.0], [1.0, 1.0, 1.0]])
    return np.concatenate([nodes, [[0.0, 0.0, 0.0]], corners, faces, far]).astype(np.float32)


def test_gradients_finite_at_singular_points(shapes):
    _, grid = shapes["sphere"]
    x = jnp.asarray(_singular_points(grid))
    v, g = values_and_grads(grid, x)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(g))
    assert np.all(np.isfinite(autodiff_grads(grid, x)))
    gradient = lambda g, p: sdf_lib.sdf_value_and_grad(g, p)[1]  # noqa: E731
    hess = jax.jit(jax.vmap(jax.jacfwd(gradient, argnums=1), in_axes=(None, 0)))(grid, x)
    assert np.all(np.isfinite(hess))
    np.testing.assert_allclose(np.asarray(v), np.asarray(values(grid, x)), atol=1e-7)


def test_analytic_gradient_matches_autodiff(shapes):
    _, grid = shapes["cylinder"]
    rng = np.random.default_rng(8)
    x = jnp.asarray(rng.uniform(-0.3, 0.3, size=(2000, 3)), jnp.float32)
    _, g = values_and_grads(grid, x)
    np.testing.assert_allclose(np.asarray(g), np.asarray(autodiff_grads(grid, x)), atol=1e-4)


def test_surface_samples_on_surface_with_outward_normals(shapes):
    mesh, grid = shapes["sphere"]
    surface = np.asarray(grid.surface, np.float64)
    normals = np.asarray(grid.surface_normals, np.float64)
    assert surface.shape == (NUM_SURFACE, 3) and normals.shape == (NUM_SURFACE, 3)
    assert np.abs(sdf_lib.mesh_distance(mesh, surface)).max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    radial = surface / np.linalg.norm(surface, axis=1, keepdims=True)
    assert np.min(np.sum(normals * radial, axis=1)) > 0.98


def test_same_shapes_and_dtypes_for_different_objects(shapes):
    structures = {
        name: jax.tree.map(lambda a: (a.shape, a.dtype), grid) for name, (_, grid) in shapes.items()
    }
    first = structures["sphere"]
    assert all(s == first for s in structures.values())
    assert first.grid == ((RESOLUTION,) * 3, jnp.float32)
    assert first.surface == ((NUM_SURFACE, 3), jnp.float32)


def _open_box(tmp_path):
    """A 6 cm box, subdivided, with its top (+z) faces removed."""
    tm = trimesh.creation.box(extents=[0.06, 0.06, 0.06]).subdivide().subdivide()
    keep = tm.face_normals[:, 2] < 0.5
    path = tmp_path / "open_box.obj"
    trimesh.Trimesh(tm.vertices, tm.faces[keep]).export(path)
    return path


def _holey_sphere(tmp_path):
    """A 4 cm sphere with a few faces removed."""
    tm = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    keep = np.ones(len(tm.faces), bool)
    keep[np.random.default_rng(9).choice(len(tm.faces), 12, replace=False)] = False
    path = tmp_path / "holey_sphere.obj"
    trimesh.Trimesh(tm.vertices, tm.faces[keep]).export(path)
    return path


@pytest.mark.parametrize("make", [_open_box, _holey_sphere], ids=["open_box", "holey_sphere"])
def test_open_mesh_is_negative_inside(tmp_path, make):
    mesh = load_mesh(make(tmp_path))
    assert not mesh.watertight
    grid = sdf_lib.build_sdf(mesh, RESOLUTION, cache_dir=tmp_path, num_surface=NUM_SURFACE)
    rng = np.random.default_rng(10)
    inner = rng.uniform(-0.015, 0.015, size=(500, 3))  # well inside both shapes
    assert np.all(sdf_lib.mesh_distance(mesh, inner) < 0)
    assert np.all(np.asarray(values(grid, jnp.asarray(inner, jnp.float32))) < 0)
    outer = np.array([[0.0, 0.0, -0.1], [0.1, 0.0, 0.0], [0.0, -0.1, 0.0]])
    assert np.all(sdf_lib.mesh_distance(mesh, outer) > 0)


def test_cache_hit_identical_and_corrupt_file_rebuilt(shapes, tmp_path, monkeypatch):
    mesh, _ = shapes["box"]
    first = sdf_lib.build_sdf(mesh, 16, cache_dir=tmp_path, num_surface=32)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp"))

    def no_compute(*args, **kwargs):
        raise AssertionError("cache miss")

    with monkeypatch.context() as m:
        m.setattr(sdf_lib, "_compute", no_compute)
        second = sdf_lib.build_sdf(mesh, 16, cache_dir=tmp_path, num_surface=32)
    jax.tree.map(np.testing.assert_array_equal, first, second)

    for junk in (b"not an npz file", files[0].read_bytes()[:100]):
        files[0].write_bytes(junk)
        rebuilt = sdf_lib.build_sdf(mesh, 16, cache_dir=tmp_path, num_surface=32)
        jax.tree.map(np.testing.assert_array_equal, first, rebuilt)
        assert sdf_lib.read_cache(files[0], 16, 32) is not None

    other = sdf_lib.build_sdf(mesh, 16, cache_dir=tmp_path, num_surface=32, padding=0.02)
    assert len(list(tmp_path.glob("*.npz"))) == 2
    assert float(other.lo[0]) > float(first.lo[0])


def test_cache_dir_from_environment(shapes, tmp_path, monkeypatch):
    monkeypatch.setenv(sdf_lib.CACHE_ENV_VAR, str(tmp_path))
    assert sdf_lib.default_cache_dir() == tmp_path / "sdf"
    mesh, _ = shapes["sphere"]
    sdf_lib.build_sdf(mesh, 8, num_surface=8)
    assert len(list((tmp_path / "sdf").glob("*.npz"))) == 1


def test_build_is_deterministic(shapes, tmp_path):
    mesh, _ = shapes["cylinder"]
    a = sdf_lib.build_sdf(mesh, 12, cache_dir=tmp_path / "a", num_surface=40)
    b = sdf_lib.build_sdf(mesh, 12, cache_dir=tmp_path / "b", num_surface=40)
    jax.tree.map(np.testing.assert_array_equal, a, b)
