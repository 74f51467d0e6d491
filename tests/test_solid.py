"""The optimiser's solid (mesh ∪ convex collision pieces) against brute-force oracles; sizes;
geometry report; caches that heal."""

from __future__ import annotations

import dataclasses
import re

import igl
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from graspd_jax import cache as cache_lib
from graspd_jax import decomposition
from graspd_jax import sdf as sdf_lib
from graspd_jax import solid as solid_lib
from graspd_jax.objects import MeshError, load_mesh, load_object, surface_distance

BOX = np.array([0.05, 0.06, 0.08])
L_POLYGON = [(0, 0), (0.08, 0), (0.08, 0.03), (0.03, 0.03), (0.03, 0.07), (0, 0.07)]
L_HEIGHT = 0.04
RESOLUTION = 16
values = jax.jit(jax.vmap(sdf_lib.sdf_value, in_axes=(None, 0)))


def box_sdf(x):
    q = np.abs(x) - BOX / 2
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def l_prism() -> trimesh.Trimesh:
    """A watertight L-shaped prism (concave: its hull fills a 5 x 4 cm notch)."""
    poly = np.asarray(L_POLYGON, float)
    n = len(poly)
    v = np.concatenate([np.c_[poly, np.zeros(n)], np.c_[poly, np.full(n, L_HEIGHT)]])
    cap = [(0, 1, 2), (0, 2, 3), (0, 3, 5), (3, 4, 5)]
    f = [(a + n, b + n, c + n) for a, b, c in cap] + [(a, c, b) for a, b, c in cap]
    for i in range(n):
        j = (i + 1) % n
        f += [(i, j, j + n), (i, j + n, i + n)]
    return trimesh.Trimesh(v, f, process=True)


def hull_oracle(points, x):
    """Signed distance to the convex hull of points: libigl pseudonormal sign (closed hull)."""
    hull = trimesh.Trimesh(points).convex_hull
    d, _, _, _ = igl.signed_distance(
        np.asarray(x, np.float64), np.asarray(hull.vertices, np.float64),
        np.asarray(hull.faces, np.int64), igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    return d


def _grid_nodes(grid):
    r = grid.grid.shape[0]
    lo, sp = np.asarray(grid.lo, np.float64), np.asarray(grid.spacing, np.float64)
    axes = [lo[a] + sp[a] * np.arange(r) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("solid")
    trimesh.creation.box(extents=BOX).export(tmp / "box.obj")
    l_prism().export(tmp / "ell.obj")
    return tmp


@pytest.fixture(scope="module")
def box_obj(files):
    return load_object(files / "box.obj", resolution=RESOLUTION, num_surface=64,
                       cache_dir=files / "cache")


@pytest.fixture(scope="module")
def ell_obj(files):
    """The L through load_object: CoACD parts (cached in the module's folder)."""
    return load_object(files / "ell.obj", resolution=RESOLUTION, num_surface=64,
                       cache_dir=files / "cache")


# --------------------------------------------------------------------------- convex: a box


def test_box_union_is_the_box(box_obj):
    assert box_obj.geometry == "union" and len(box_obj.collision_parts) == 1
    x = np.random.default_rng(0).uniform(-0.08, 0.08, size=(3000, 3))
    got = np.asarray(values(box_obj.sdf, jnp.asarray(x, jnp.float32)))
    half_voxel = 0.5 * float(np.linalg.norm(np.asarray(box_obj.sdf.spacing)))
    assert np.abs(got - box_sdf(x)).max() < half_voxel
    nodes = _grid_nodes(box_obj.sdf)
    np.testing.assert_allclose(np.asarray(box_obj.sdf.grid).ravel(), box_sdf(nodes), atol=1e-6)
    np.testing.assert_allclose(surface_distance(box_obj, x), box_sdf(x), atol=1e-9)


def test_box_report_is_zero(box_obj):
    r = box_obj.geometry_report
    assert r["num_parts"] == 1 and r["geometry"] == "union"
    assert r["bulge_max_mm"] < 1e-6 and r["mesh_outside_parts_max_mm"] < 1e-6
    assert abs(r["volume_mesh_cm3"] - np.prod(BOX) * 1e6) < 1e-6
    assert abs(r["volume_excess_pct"]) < 0.5
    assert abs(r["volume_parts_cm3"] / r["volume_mesh_cm3"] - 1) < 0.02


def test_box_edge_samples_are_its_corners_and_evenly_spread_edges(box_obj):
    """Oracle: a box's sharp edges are its 12 edges (two coordinates at +-half), its corners
    the 8 sign combinations. `ObjectSDF.edges` holds every corner, every point lies on an
    edge, each edge carries samples in proportion to its length (within 2 samples)."""
    e = np.asarray(box_obj.sdf.edges, np.float64)
    assert e.shape == (sdf_lib.EDGE_SAMPLES, 3)
    at_face = np.abs(np.abs(e) - BOX / 2) < 1e-6  # (E, 3) which coordinates are at +-half
    assert np.all(at_face.sum(1) >= 2)
    corners = e[at_face.all(1)]
    assert len(np.unique(np.sign(corners), axis=0)) == 8
    free = np.argmin(at_face, axis=1)  # the edge's direction (any for a corner)
    on_edge = ~at_face.all(1)
    per_axis = np.bincount(free[on_edge], minlength=3)
    expected = (sdf_lib.EDGE_SAMPLES - 8) * BOX / BOX.sum()  # 4 edges of each direction
    assert np.all(np.abs(per_axis - expected) <= 2 * 4), (per_axis, expected)


def test_edge_samples_of_a_union_lie_on_its_boundary(ell_hull_solid, files):
    """The L with its hull as the piece: the notch's inner edges lie inside the hull, so no
    sample is there; every sample is on the union's surface (|distance| < 1e-9). A smooth
    sphere has no sharp edge: its samples are surface samples."""
    mesh, solid = ell_hull_solid
    e = solid.sample_edges(128)
    assert e.shape == (128, 3)
    assert np.abs(solid.distance(e)).max() < 1e-9
    inner = np.array([0.03, 0.03]) - mesh.offset[:2]  # the notch's concave edge, along z
    on_mesh = solid_lib.Solid(mesh, None, "mesh").sample_edges(128)
    assert np.min(np.linalg.norm(on_mesh[:, :2] - inner, axis=1)) < 1e-9  # the mesh's has it
    mid = np.abs(e[:, 2]) < L_HEIGHT / 2 - 1e-3  # its ends lie on the union's caps
    assert np.min(np.linalg.norm(e[mid, :2] - inner, axis=1)) > 1e-3
    trimesh.creation.icosphere(subdivisions=3, radius=0.04).export(files / "ball.obj")
    s = solid_lib.Solid(load_mesh(files / "ball.obj"), None, "mesh").sample_edges(32)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 0.04, atol=1e-3)


# --------------------------------------------------------------------------- concave: an L


@pytest.fixture(scope="module")
def ell_hull_solid(files):
    """The L and one piece, its convex hull, which fills the notch (worst-case bulge)."""
    mesh = load_mesh(files / "ell.obj")
    hull = trimesh.Trimesh(mesh.vertices, mesh.faces).convex_hull
    return mesh, solid_lib.Solid(mesh, solid_lib.convex_pieces([hull.vertices]), "union")


def test_union_distance_equals_brute_force_min(ell_hull_solid, ell_obj):
    mesh, solid = ell_hull_solid
    x = np.random.default_rng(1).uniform(-0.07, 0.07, size=(4000, 3))
    mesh_d = sdf_lib.mesh_distance(mesh, x)
    hull_d = hull_oracle(solid.pieces.parts[0], x)
    np.testing.assert_allclose(solid.distance(x), np.minimum(mesh_d, hull_d), atol=1e-9)
    np.testing.assert_allclose(solid_lib.pieces_distance(solid.pieces, x), hull_d, atol=1e-9)
    # the notch is filled: (4, 4, 2) cm is 1 cm outside the L, inside the hull as deep as its
    # distance to the hull's slanted face through (8, 3) and (3, 7) cm
    notch = np.array([[0.04, 0.04, 0.02]]) - mesh.offset
    assert sdf_lib.mesh_distance(mesh, notch)[0] == pytest.approx(0.01, abs=1e-9)
    normal = np.array([0.04, 0.05]) / np.linalg.norm([0.04, 0.05])
    depth = float(normal @ (np.array([0.08, 0.03]) - [0.04, 0.04]))
    assert solid.distance(notch)[0] == pytest.approx(-depth, abs=1e-9)
    # the CoACD pieces of load_object: union = min(mesh, every hull), brute force
    parts = ell_obj.collision_parts
    assert len(parts) >= 2
    oracle = np.min([sdf_lib.mesh_distance(ell_obj.mesh, x)]
                    + [hull_oracle(p, x) for p in parts], axis=0)
    np.testing.assert_allclose(surface_distance(ell_obj, x), oracle, atol=1e-9)


def test_union_grid_below_mesh_grid_and_exact_at_nodes(files, ell_hull_solid):
    mesh, solid = ell_hull_solid
    union = sdf_lib.build_sdf(mesh, RESOLUTION, cache_dir=files / "c2", num_surface=64,
                              solid=solid)
    bounds = solid.bounds()
    assert np.allclose(bounds[0], mesh.vertices.min(0)) and np.allclose(bounds[1],
                                                                         mesh.vertices.max(0))
    plain = sdf_lib.build_sdf(mesh, RESOLUTION, cache_dir=files / "c2", num_surface=64)
    u, p = np.asarray(union.grid), np.asarray(plain.grid)
    assert np.all(u <= p + 1e-7)
    assert np.any(u < p - 0.005)  # the filled notch
    nodes = _grid_nodes(union)
    oracle = np.minimum(sdf_lib.mesh_distance(mesh, nodes), hull_oracle(solid.pieces.parts[0],
                                                                        nodes))
    np.testing.assert_allclose(u.ravel(), oracle, atol=1e-6)


def test_union_surface_samples_on_union_surface_outward(ell_hull_solid):
    mesh, solid = ell_hull_solid
    pts, normals = solid.sample_surface(400)
    assert pts.shape == (400, 3)
    assert np.abs(solid.distance(pts)).max() < 1e-7
    step = 1e-4
    assert np.all(solid.distance(pts + step * normals) > 0.5 * step)
    assert np.all(solid.distance(pts - step * normals) < 0)
    assert np.all(hull_oracle(solid.pieces.parts[0], pts) > -1e-7)  # none inside the hull
    # area-uniform over the union (here: the hull): the share of samples off the L is the
    # share of hull area over the notch (slanted face + two triangular lids)
    off = sdf_lib.mesh_distance(mesh, pts) > 1e-6
    slanted = np.hypot(0.05, 0.04) * L_HEIGHT
    lids = 2 * 0.5 * 0.05 * 0.04
    hull_area = trimesh.Trimesh(solid.pieces.parts[0]).convex_hull.area
    assert off.mean() == pytest.approx((slanted + lids) / hull_area, abs=0.08)


def test_ell_report_measures_the_bulge(ell_hull_solid):
    mesh, solid = ell_hull_solid
    r = solid.report()
    notch_cm3 = 0.5 * 0.05 * 0.04 * L_HEIGHT * 1e6  # the triangle the hull adds, extruded
    assert r["volume_mesh_cm3"] == pytest.approx(trimesh.load(mesh.path).volume * 1e6, rel=1e-9)
    assert r["volume_union_cm3"] - r["volume_mesh_cm3"] == pytest.approx(notch_cm3, rel=0.03)
    # the slanted face's farthest point from the L is 2.22 cm from both inner walls
    assert 18.0 < r["bulge_max_mm"] < 22.3
    assert r["bulge_mean_mm"] > 0.5


def test_geometry_setting(files, ell_obj):
    mesh_only = load_object(files / "ell.obj", resolution=RESOLUTION, num_surface=64,
                            cache_dir=files / "cache", geometry="mesh")
    plain = sdf_lib.build_sdf(mesh_only.mesh, RESOLUTION, cache_dir=files / "c3", num_surface=64)
    jax.tree.map(np.testing.assert_array_equal, mesh_only.sdf, plain)  # the ablation = before
    assert mesh_only.collision_parts is not None  # the evaluator still simulates the pieces
    parts = load_object(files / "ell.obj", resolution=RESOLUTION, num_surface=64,
                        cache_dir=files / "cache", geometry="parts")
    x = np.random.default_rng(2).uniform(-0.06, 0.06, size=(500, 3))
    oracle = np.min([hull_oracle(p, x) for p in parts.collision_parts], axis=0)
    np.testing.assert_allclose(surface_distance(parts, x), oracle, atol=1e-9)
    with pytest.raises(ValueError, match="geometry"):
        load_object(files / "ell.obj", resolution=RESOLUTION, geometry="hull")


# --------------------------------------------------------------------------- sizes


def test_size_rescales_to_diagonal(files, tmp_path):
    mm = tmp_path / "mm.obj"
    trimesh.creation.box(extents=BOX * 1e3).export(mm)  # millimetres
    for target in (0.05, 0.2):
        mesh = load_mesh(mm, size=target)
        assert mesh.diagonal == pytest.approx(target, rel=1e-12)
        assert mesh.scale == pytest.approx(target / (np.linalg.norm(BOX) * 1e3), rel=1e-12)
    obj = load_object(mm, size=0.1, resolution=8, num_surface=8, cache_dir=tmp_path / "c")
    assert obj.mesh.diagonal == pytest.approx(0.1, rel=1e-12)
    assert load_mesh(mm, size=0.1).sha256 != load_mesh(mm, size=0.2).sha256
    with pytest.raises(MeshError, match="not both"):
        load_mesh(mm, scale=0.001, size=0.1)
    with pytest.raises(MeshError, match="size"):
        load_mesh(mm, size=3.0)


# --------------------------------------------------------------------------- caches


@pytest.mark.parametrize("damage", ["zero_length", "truncated"])
def test_damaged_sdf_cache_rebuilt_with_warning(files, tmp_path, damage):
    mesh = load_mesh(files / "box.obj")
    first = sdf_lib.build_sdf(mesh, 8, cache_dir=tmp_path, num_surface=8)
    (path,) = tmp_path.glob("*.npz")
    path.write_bytes(b"" if damage == "zero_length" else path.read_bytes()[:200])
    with pytest.warns(UserWarning, match=re.escape(str(path))):
        again = sdf_lib.build_sdf(mesh, 8, cache_dir=tmp_path, num_surface=8)
    jax.tree.map(np.testing.assert_array_equal, first, again)
    assert sdf_lib.read_cache(path, 8, 8) is not None  # rewritten


@pytest.mark.parametrize("damage", ["zero_length", "truncated", "wrong_keys"])
def test_damaged_decomposition_cache_rebuilt_with_warning(files, tmp_path, damage,
                                                          monkeypatch):
    mesh = load_mesh(files / "ell.obj")
    fake = [np.array(p) for p in ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]],
                                  [[2, 0, 0], [3, 0, 0], [2, 1, 0], [2, 0, 1.0]])]
    calls = []
    monkeypatch.setattr(decomposition, "decompose_coacd", lambda m, c: calls.append(1) or fake)
    parts = decomposition.collision_parts(mesh, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.npz")
    if damage == "wrong_keys":
        np.savez(path, something=np.zeros(3))
    else:
        path.write_bytes(b"" if damage == "zero_length" else path.read_bytes()[:100])
    with pytest.warns(UserWarning, match=re.escape(str(path))):
        again = decomposition.collision_parts(mesh, cache_dir=tmp_path)
    assert len(calls) == 2 and all(np.array_equal(a, b) for a, b in zip(parts, again))
    decomposition.collision_parts(mesh, cache_dir=tmp_path)
    assert len(calls) == 2  # healed entry is read back


def test_decomposition_is_cached_once_for_every_size(files, tmp_path, monkeypatch):
    """Oracle: CoACD itself on the scaled mesh. The mesh at 2.5x reuses the entry of the mesh
    at 1x (CoACD runs once) and its pieces equal CoACD's own on the scaled mesh."""
    mesh = load_mesh(files / "ell.obj")
    big = dataclasses.replace(mesh, vertices=mesh.vertices * 2.5)
    calls, real = [], decomposition.decompose_coacd
    monkeypatch.setattr(decomposition, "decompose_coacd",
                        lambda m, c: calls.append(1) or real(m, c))
    parts = decomposition.collision_parts(mesh, cache_dir=tmp_path)
    big_parts = decomposition.collision_parts(big, cache_dir=tmp_path)
    assert len(calls) == 1 and len(list(tmp_path.glob("*.npz"))) == 1
    direct = real(big, decomposition.DecompositionConfig())
    assert len(big_parts) == len(direct) == len(parts) > 1
    for got, want, small in zip(big_parts, direct, parts):
        np.testing.assert_allclose(np.sort(got, 0), np.sort(want, 0), atol=1e-9)
        np.testing.assert_allclose(got, 2.5 * small, rtol=1e-12, atol=1e-15)


def test_cache_keys_carry_library_versions(files, monkeypatch):
    mesh = load_mesh(files / "ell.obj")
    key = decomposition.cache_key(mesh, decomposition.DecompositionConfig())
    grid_key = sdf_lib.cache_key(mesh, 8, 8, 0.04)
    real = cache_lib.library_versions
    monkeypatch.setattr(cache_lib, "library_versions", lambda *p: real(*p) + ";coacd=9.9")
    assert decomposition.cache_key(mesh, decomposition.DecompositionConfig()) != key
    assert sdf_lib.cache_key(mesh, 8, 8, 0.04) != grid_key
    assert "numpy=" in real("numpy") and f"graspd_cache={cache_lib.CACHE_FORMAT_VERSION}" in (
        real("numpy"))


def test_cache_info_and_clear(files, tmp_path, monkeypatch):
    monkeypatch.setenv(cache_lib.CACHE_ENV_VAR, str(tmp_path))
    mesh = load_mesh(files / "box.obj")
    assert cache_lib.cache_info() == {
        "path": str(tmp_path), "bytes": 0, "entries": 0,
        "sdf": {"path": str(tmp_path / "sdf"), "bytes": 0, "entries": 0},
        "coacd": {"path": str(tmp_path / "coacd"), "bytes": 0, "entries": 0}}
    sdf_lib.build_sdf(mesh, 8, num_surface=8)
    sdf_lib.build_sdf(mesh, 9, num_surface=8)
    (tmp_path / "keep.txt").write_text("not a cache entry")
    info = cache_lib.cache_info()
    size = sum(p.stat().st_size for p in (tmp_path / "sdf").glob("*.npz"))
    assert info["entries"] == 2 and info["sdf"]["entries"] == 2 and info["bytes"] == size > 0
    assert cache_lib.clear_cache() == 2
    assert cache_lib.cache_info()["entries"] == 0 and (tmp_path / "keep.txt").exists()
