"""Point clouds and multi-view depth: SDF from points vs analytic shapes, partial clouds,
camera conventions, a ray-cast box fused back, file/folder loading."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from graspd_jax import depth, pointcloud
from graspd_jax.decomposition import DecompositionConfig
from graspd_jax.objects import MeshError, load_object

CENTRE = np.array([0.1, -0.05, 0.2])
RADIUS = 0.04
HALF = np.array([0.03, 0.04, 0.05])  # box half extents


def _sphere_points(n=3000, seed=0, cap=None):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if cap is not None:
        d = d[d[:, 2] > cap]
    return CENTRE + RADIUS * d, d


def _box_points(n=4000, seed=0):
    """Area-uniform points on the box surface and their outward normals."""
    tm = trimesh.creation.box(extents=2 * HALF)
    pts, face = trimesh.sample.sample_surface(tm, n, seed=seed)
    return np.asarray(pts) + CENTRE, np.asarray(tm.face_normals[face])


def _box_sdf(x):
    q = np.abs(x - CENTRE) - HALF
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def _near_queries(sdf, spacing, n=3000, seed=1):
    x = CENTRE + np.random.default_rng(seed).uniform(-0.07, 0.07, size=(n, 3))
    true = sdf(x)
    keep = np.abs(true) < 2 * spacing
    return x[keep], true[keep]


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_sdf_from_points_within_a_voxel(shape):
    spacing = 0.004  # the voxel of a 64^3 grid over a ~25 cm box
    if shape == "sphere":
        pts, normals = _sphere_points()

        def sdf(x):
            return np.linalg.norm(x - CENTRE, axis=1) - RADIUS
    else:
        pts, normals = _box_points()
        sdf = _box_sdf
    cloud = pointcloud.OrientedCloud.build(pts, normals)
    x, true = _near_queries(sdf, spacing)
    assert len(x) > 300
    err = np.abs(cloud.signed_distance(x) - true)
    assert err.max() < spacing, err.max()
    assert np.median(err) < 0.2 * spacing


def test_sign_of_closed_cloud_with_estimated_normals():
    pts, true_normals = _sphere_points()
    normals = pointcloud.estimate_normals(pts)
    assert np.einsum("ij,ij->i", normals, true_normals).min() > 0.98  # outward, accurate
    cloud = pointcloud.OrientedCloud.build(pts, normals)
    x = CENTRE + np.random.default_rng(2).uniform(-0.08, 0.08, size=(2000, 3))
    r = np.linalg.norm(x - CENTRE, axis=1)
    clear = np.abs(r - RADIUS) > 0.003
    sd = cloud.signed_distance(x[clear])
    np.testing.assert_array_equal(sd < 0, r[clear] < RADIUS)
    w = cloud.winding(np.array([CENTRE, CENTRE + [0.2, 0, 0]]))
    np.testing.assert_allclose(w, [1.0, 0.0], atol=0.02)


def test_partial_cloud_ends_on_the_rim_spanning_surface():
    """Upper cap of a sphere (z > 0 side seen): the solid is the half ball; below the cut
    plane, inside the true ball, the SDF says outside (nothing invented behind the rim)."""
    pts, normals = _sphere_points(n=4000, cap=0.0)
    cloud = pointcloud.OrientedCloud.build(pts, normals)
    u = np.random.default_rng(3).normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    ball = CENTRE + 0.6 * RADIUS * u * np.random.default_rng(4).uniform(0, 1, (400, 1)) ** (1 / 3)
    above = ball[ball[:, 2] - CENTRE[2] > 0.3 * RADIUS]
    below = ball[ball[:, 2] - CENTRE[2] < -0.3 * RADIUS]
    assert (cloud.winding(above) > 0.6).all()
    assert (cloud.winding(below) < 0.4).all()
    assert (cloud.signed_distance(above) < 0).all()
    assert (cloud.signed_distance(below) > 0).all()
    # on the cut disk the winding number is 1/2: the level set spans the rim
    disk = CENTRE + np.array([[0, 0, 0], [0.5 * RADIUS, 0, 0], [0, -0.5 * RADIUS, 0]])
    np.testing.assert_allclose(cloud.winding(disk), 0.5, atol=0.06)


def _look_at(eye, target=CENTRE, up=(0.0, 0.0, 1.0)):
    """OpenCV camera-to-world (x right, y down, z forward) at ``eye`` looking at ``target``."""
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    t = np.eye(4)
    t[:3, :3] = np.stack([r, np.cross(f, r), f], axis=1)
    t[:3, 3] = eye
    return t


K = np.array([[150.0, 0, 31.5], [0, 150.0, 23.5], [0, 0, 1]])
SHAPE = (48, 64)


def _render_box(t_cw):
    """z-depth image of the box (slab ray casting) for an OpenCV camera, 0 where missed."""
    v, u = np.mgrid[: SHAPE[0], : SHAPE[1]]
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(SHAPE)], -1)
    d = d_cam.reshape(-1, 3) @ t_cw[:3, :3].T  # z component 1 in camera: t is z-depth
    o = t_cw[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (CENTRE - HALF - o) / d
        t2 = (CENTRE + HALF - o) / d
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (far >= near) & (near > 0)
    return np.where(hit, near, 0.0).reshape(SHAPE)


HULL = DecompositionConfig(convex_tolerance=0.5)  # one convex piece: no CoACD in tests
EYES = np.array([[0.35, 0.1, 0.35], [-0.3, 0.2, 0.1], [0.05, -0.35, 0.35], [-0.1, 0.1, -0.1]])


@pytest.mark.parametrize("convention", depth.CONVENTIONS)
def test_camera_conventions(convention):
    t_cv = _look_at(np.array([0.3, 0.0, 0.2]))
    t = t_cv @ np.diag([1.0, -1, -1, 1]) if convention == "opengl" else t_cv
    # a point right of and below the optical axis, 0.2 m in front, on pixel centre (38, 27)
    p_cam_cv = np.array([6.5 / 150 * 0.2, 3.5 / 150 * 0.2, 0.2])
    p = t_cv[:3, :3] @ p_cam_cv + t_cv[:3, 3]
    uv, z = depth.project(p[None], K, t, convention)
    np.testing.assert_allclose(uv[0], [38.0, 27.0], atol=1e-9)
    np.testing.assert_allclose(z, [0.2], atol=1e-12)
    if convention == "opengl":  # the GL camera's own axes: y up, looking along -z
        cam_gl = np.linalg.inv(t) @ np.append(p, 1.0)
        np.testing.assert_allclose(cam_gl[:3], p_cam_cv * [1, -1, -1], atol=1e-12)
    img = np.zeros(SHAPE)
    img[int(round(uv[0, 1])), int(round(uv[0, 0]))] = 0.2
    back, pix = depth.backproject(img, K, t, convention)
    np.testing.assert_allclose(pix, [[38.0, 27.0]])
    np.testing.assert_allclose(back[0], p, atol=1e-12)


def test_fused_box_render_matches_box():
    views = [_look_at(CENTRE + e) for e in EYES]
    depths = [_render_box(t) for t in views]
    assert all((d > 0).sum() > 300 for d in depths)
    points, normals = depth.fuse_depths(depths, K, views)
    assert np.abs(_box_sdf(points)).max() < 1e-3  # within 1 mm of the surface
    np.testing.assert_allclose(points.min(0), CENTRE - HALF, atol=2e-3)
    np.testing.assert_allclose(points.max(0), CENTRE + HALF, atol=2e-3)
    # normals point away from the box (towards the cameras that saw them)
    assert (np.einsum("ij,ij->i", normals, points - CENTRE) > 0).mean() > 0.99


def _write_depth_folder(folder, convention="opencv", truth_shift=(0.0, 0.0, 0.0), views=None):
    folder.mkdir()
    from PIL import Image

    eyes = EYES if views is None else EYES[:views]
    views, names = [_look_at(CENTRE + e) for e in eyes], []
    for i, t in enumerate(views):
        mm = np.round(_render_box(t) * 1e4).astype(np.uint16)  # 0.1 mm units
        Image.fromarray(mm).save(folder / f"{i}.png")
        names.append(f"{i}.png")
    if convention == "opengl":
        views = [t @ np.diag([1.0, -1, -1, 1]) for t in views]
    box = trimesh.creation.box(extents=2 * HALF)
    box.apply_translation(CENTRE + np.asarray(truth_shift))
    box.export(folder / "gt.obj")
    (folder / "views.json").write_text(json.dumps(dict(
        intrinsics=K.tolist(), extrinsics=[t.tolist() for t in views], convention=convention,
        depth_scale=1e-4, views=names, gt_mesh="gt.obj")))


@pytest.mark.parametrize("convention", depth.CONVENTIONS)
def test_depth_folder_loads_with_ground_truth(tmp_path, convention):
    folder = tmp_path / "boxscan"
    _write_depth_folder(folder, convention)
    obj = load_object(folder, resolution=24, num_surface=64, cache_dir=tmp_path / "cache",
                      decomposition=HULL)
    assert isinstance(obj, pointcloud.SensedObject) and obj.mesh.name == "boxscan"
    gt = obj.ground_truth
    np.testing.assert_allclose(gt.mesh.offset, CENTRE, atol=1e-9)
    np.testing.assert_allclose(obj.mesh.offset, CENTRE, atol=3e-3)  # same world frame
    spacing = float(np.max(np.asarray(obj.sdf.spacing)))
    ext = np.ptp(obj.mesh.vertices, axis=0)
    np.testing.assert_allclose(ext, 2 * HALF, atol=spacing)
    assert obj.mesh.watertight and obj.geometry_report["source"] == "points"
    assert obj.geometry_report["points_on_truth_fraction"] > 0.99


def test_ground_truth_off_the_points_is_refused(tmp_path):
    """Oracle: the fused points against the true box. Seen from one side they are all on it;
    the same truth 4 cm off along a face (frames differ; 17 % of the points stay on its
    coplanar faces) is refused with one line naming the folder and the mesh."""
    kw = dict(resolution=24, num_surface=64, cache_dir=tmp_path / "cache", decomposition=HULL)
    _write_depth_folder(tmp_path / "one", views=1)
    obj = load_object(tmp_path / "one", **kw)
    assert obj.geometry_report["points_on_truth_fraction"] > 0.99
    _write_depth_folder(tmp_path / "off", truth_shift=(0.04, 0.0, 0.0))
    with pytest.raises(MeshError) as e:
        load_object(tmp_path / "off", **kw)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str((tmp_path / "off").absolute()))
    assert "gt.obj" in msg and "different frames or units" in msg


def test_sweep_discovers_depth_folders(tmp_path):
    from graspd_jax.sweep import discover

    (tmp_path / "data").mkdir()
    _write_depth_folder(tmp_path / "data" / "scan_a")
    trimesh.creation.box().export(tmp_path / "data" / "mesh.obj")
    entries, _ = discover([tmp_path / "data"])
    assert [e.object_id for e in entries] == ["mesh", "scan_a"]
    assert entries[1].path == tmp_path / "data" / "scan_a"
    entries, _ = discover([tmp_path / "data" / "scan_a"])  # the folder named directly
    assert [e.object_id for e in entries] == ["scan_a"]


@pytest.mark.parametrize("ext", ["xyz", "npy", "ply", "pcd"])
def test_point_cloud_files_load(tmp_path, ext):
    pts, normals = _sphere_points(n=1500)
    path = tmp_path / f"ball.{ext}"
    data = np.hstack([pts, normals])
    if ext == "xyz":
        np.savetxt(path, pts)  # no normals: estimated
    elif ext == "npy":
        np.save(path, data)
    elif ext == "ply":
        head = (f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\n"
                + "".join(f"property float {c}\n" for c in ("x", "y", "z", "nx", "ny", "nz"))
                + "end_header\n")
        path.write_text(head + "\n".join(" ".join(f"{v:.9g}" for v in r) for r in data))
    else:
        head = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z normal_x normal_y normal_z\n"
                "SIZE 4 4 4 4 4 4\nTYPE F F F F F F\nCOUNT 1 1 1 1 1 1\n"
                f"WIDTH {len(pts)}\nHEIGHT 1\nPOINTS {len(pts)}\nDATA ascii\n")
        path.write_text(head + "\n".join(" ".join(f"{v:.9g}" for v in r) for r in data))
    assert pointcloud.is_point_cloud(path)
    read, read_normals = pointcloud.read_point_cloud(path)
    np.testing.assert_allclose(read, pts, atol=1e-6)
    assert (read_normals is None) == (ext == "xyz")
    if ext != "xyz":  # one full load (normals estimated) is enough; the rest test reading
        return
    obj = load_object(path, resolution=20, num_surface=32, cache_dir=tmp_path / "cache",
                      decomposition=HULL)
    np.testing.assert_allclose(obj.mesh.offset, CENTRE, atol=2e-3)
    spacing = float(np.max(np.asarray(obj.sdf.spacing)))
    np.testing.assert_allclose(np.ptp(obj.mesh.vertices, axis=0), 2 * RADIUS, atol=spacing)


def test_mesh_ply_is_not_a_point_cloud(tmp_path):
    path = tmp_path / "box.ply"
    trimesh.creation.box().export(path)
    assert not pointcloud.is_point_cloud(path)


def test_bad_point_clouds_give_one_line_errors(tmp_path):
    few = tmp_path / "few.xyz"
    np.savetxt(few, np.random.default_rng(0).random((10, 3)) * 0.1)
    with pytest.raises(MeshError, match=r"few\.xyz: 10 points \(need at least 32\)"):
        load_object(few)
    cols = tmp_path / "cols.npy"
    np.save(cols, np.zeros((50, 4)))
    with pytest.raises(MeshError, match=r"cols\.npy: expected \(N,3\) points"):
        pointcloud.read_point_cloud(cols)
    binary = tmp_path / "b.pcd"
    binary.write_text("FIELDS x y z\nPOINTS 1\nDATA binary\n")
    with pytest.raises(MeshError, match=r"b\.pcd: only ASCII PCD"):
        pointcloud.read_point_cloud(binary)
    folder = tmp_path / "scan"
    folder.mkdir()
    (folder / "views.json").write_text('{"views": []}')
    with pytest.raises(MeshError, match=r"views\.json: missing keys: intrinsics, extrinsics"):
        load_object(folder)
