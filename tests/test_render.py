"""render: the numpy rasteriser on analytic scenes, tessellation against MuJoCo C poses."""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
import pytest

from graspd_jax import render
from graspd_jax.hand import DEFAULT_HAND_PATH


def _look_down_x(distance, width=200, height=150, fovy=40.0):
    """A camera at (-distance, 0, 0) looking at the origin along +x, z up."""
    return render.Camera(np.array([-distance, 0.0, 0.0]), np.zeros(3), np.array([0, 0, 1.0]),
                         fovy, width, height)


def test_sphere_silhouette_area_matches_projected_disc():
    r, d = 0.1, 0.5
    cam = _look_down_x(d)
    v, f, _ = render.sphere_mesh(r, segments=128, rings=64)
    ras = render.rasterize(cam.project(v), f, cam.width, cam.height)
    # a sphere seen from distance d is a disc of angular radius asin(r/d)
    rho = cam.focal_px * r / math.sqrt(d * d - r * r)
    covered = int(np.sum(ras.face >= 0))
    assert covered == pytest.approx(math.pi * rho * rho, rel=0.01)
    # nearest point of the sphere at the image centre: depth d - r
    centre = ras.depth[cam.height // 2 - 1:cam.height // 2 + 1, cam.width // 2 - 1:
                       cam.width // 2 + 1]
    np.testing.assert_allclose(centre, d - r, atol=2e-4)


def test_box_depth_and_outline():
    h, d = 0.1, 0.6
    cam = _look_down_x(d)
    v, f, n = render.box_mesh([h, h, h])
    ras = render.rasterize(cam.project(v), f, cam.width, cam.height)
    # the face x = -h is perpendicular to the view axis: constant depth d - h
    c = ras.depth[cam.height // 2 - 3:cam.height // 2 + 3, cam.width // 2 - 3:cam.width // 2 + 3]
    np.testing.assert_allclose(c, d - h, rtol=1e-6)
    side = 2 * cam.focal_px * h / (d - h)  # the square's side in pixels
    assert np.sum(ras.face >= 0) == pytest.approx(side * side, rel=0.02)
    # outward faces: every normal points away from the centre of the face
    centroid = v[f].mean(1)
    fn = np.cross(v[f][:, 1] - v[f][:, 0], v[f][:, 2] - v[f][:, 0])
    assert np.all(np.sum(fn * centroid, axis=1) > 0)


def test_two_triangles_of_a_quad_leave_no_cracks_and_no_overlap():
    v = np.array([[10.2, 5.3, 1.0], [90.7, 5.3, 1.0], [90.7, 60.9, 1.0], [10.2, 60.9, 1.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    ras = render.rasterize(v, f, 100, 70)
    cols = np.arange(100) + 0.5
    rows = np.arange(70) + 0.5
    inside = ((rows[:, None] >= 5.3) & (rows[:, None] <= 60.9)
              & (cols[None] >= 10.2) & (cols[None] <= 90.7))
    np.testing.assert_array_equal(ras.face >= 0, inside)
    np.testing.assert_allclose(ras.bary[inside].sum(1), 1.0, atol=1e-6)


def test_nearer_triangle_wins():
    far = np.array([[0, 0, 2.0], [50, 0, 2.0], [0, 50, 2.0]])
    near = np.array([[0, 0, 1.0], [50, 0, 1.0], [0, 50, 1.0]])
    for order in ((far, near), (near, far)):
        v = np.concatenate(order)
        ras = render.rasterize(v, np.array([[0, 1, 2], [3, 4, 5]]), 40, 40)
        near_id = 1 if order[1] is near else 0
        assert np.all(ras.face[ras.face >= 0] == near_id)
        np.testing.assert_allclose(ras.depth[ras.face >= 0], 1.0, rtol=1e-6)  # float32


def test_capsule_tessellation_lies_on_the_capsule():
    r, half = 0.01, 0.02
    v, f, n = render.sphere_mesh(r, half)
    axis_pt = np.stack([np.zeros(len(v)), np.zeros(len(v)), np.clip(v[:, 2], -half, half)], -1)
    np.testing.assert_allclose(np.linalg.norm(v - axis_pt, axis=1), r, atol=1e-12)
    np.testing.assert_allclose(n, (v - axis_pt) / r, atol=1e-12)
    cv, cf, cn = render.cylinder_mesh(r, half)
    side = np.abs(np.abs(cn[:, 2]) - 1) > 1e-9
    np.testing.assert_allclose(np.hypot(cv[side, 0], cv[side, 1]), r, atol=1e-12)
    fn = np.cross(cv[cf][:, 1] - cv[cf][:, 0], cv[cf][:, 2] - cv[cf][:, 0])
    assert np.all(np.sum(fn * cv[cf].mean(1), axis=1) > 0)  # outward


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(DEFAULT_HAND_PATH))


def test_hand_geoms_are_placed_by_mujoco_kinematics(model):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[:3] = [0.05, -0.02, 0.1]
    data.qpos[3:7] = rng.normal(size=4) / np.linalg.norm(rng.normal(size=4))
    data.qpos[3:7] /= np.linalg.norm(data.qpos[3:7])
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    data.qpos[7:] = rng.uniform(lo, hi)
    mujoco.mj_kinematics(model, data)
    geoms = render.drawn_geoms(model)
    collide = np.flatnonzero((model.geom_contype != 0) | (model.geom_conaffinity != 0))
    assert set(geoms) == set(collide)
    part = render.hand_part(model, data)
    # vertices of each geom, brought back into the geom frame with MuJoCo's pose, lie on the
    # geom's analytic surface (sphere/capsule radius, box faces)
    start = 0
    gt = mujoco.mjtGeom
    for g in geoms:
        v_local, _, _ = render.geom_mesh(model, g)
        v = part.vertices[start:start + len(v_local)]
        start += len(v_local)
        local = (v - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)
        s = model.geom_size[g]
        # placement: back in the geom frame the drawn vertices are the tessellation's own
        np.testing.assert_allclose(local, v_local, atol=1e-9)
        if model.geom_type[g] == gt.mjGEOM_MESH:
            continue  # the tessellation is the compiled mesh itself
        if model.geom_type[g] == gt.mjGEOM_CYLINDER:
            radial = np.linalg.norm(local[:, :2], axis=1)
            on_side = np.isclose(radial, s[0], atol=1e-9)
            on_cap = np.isclose(np.abs(local[:, 2]), s[1], atol=1e-9) & (radial <= s[0] + 1e-9)
            assert np.all(on_side | on_cap)
            continue
        if model.geom_type[g] == gt.mjGEOM_BOX:
            np.testing.assert_allclose(np.max(np.abs(local) / s, axis=1), 1.0, atol=1e-9)
        else:
            half = s[1] if model.geom_type[g] == gt.mjGEOM_CAPSULE else 0.0
            axis = np.stack([0 * local[:, 0], 0 * local[:, 0], np.clip(local[:, 2], -half, half)],
                            -1)
            np.testing.assert_allclose(np.linalg.norm(local - axis, axis=1), s[0], atol=1e-9)
    assert start == len(part.vertices)


def test_mesh_geoms_use_the_models_mesh_data():
    xml = """<mujoco><asset><mesh name="t" vertex="0 0 0  0.02 0 0  0 0.02 0  0 0 0.02"/>
    </asset><worldbody><body><freejoint/><geom type="mesh" mesh="t"/>
    <geom type="cylinder" size="0.01 0.02" pos="0.1 0 0"/>
    <geom type="sphere" size="0.01" contype="0" conaffinity="0" group="1"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    geoms = render.drawn_geoms(m)
    assert list(geoms) == [0, 1]  # the visual-only sphere is not drawn
    v, f, n = render.geom_mesh(m, 0)
    assert n is None and len(f) == 4
    np.testing.assert_array_equal(v, m.mesh_vert[:m.mesh_vertnum[0]])
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    part = render.hand_part(m, d)
    # the tetrahedron's world vertices are its mesh vertices placed by geom_xpos / geom_xmat
    np.testing.assert_allclose(part.vertices[:4], v @ d.geom_xmat[0].reshape(3, 3).T
                               + d.geom_xpos[0], atol=1e-12)
    lo, hi = part.vertices[:4].min(0), part.vertices[:4].max(0)
    np.testing.assert_allclose(hi - lo, 0.02, atol=1e-9)  # the asset's extent


def test_picture_is_shaded_right_way_up_and_fast(model):
    up = render.Part(*render.sphere_mesh(0.05), color=(200, 0, 0), closed=True)
    v, f, n = render.sphere_mesh(0.05)
    down = render.Part(v - [0, 0, 0.15], f, n, color=(0, 0, 200), closed=True)
    scene = render.Scene((up, down), np.zeros((0, 3)), np.array([0, 0, -0.075]), 0.13)
    img = render.render_software(scene, render.frame_camera(scene, 30.0, 10.0))
    assert img.shape == (240, 320, 3)
    red = (img[..., 0] > 60) & (img[..., 2] < 30)
    blue = (img[..., 2] > 60) & (img[..., 0] < 30)
    assert red.sum() > 500 and blue.sum() > 500
    rows = np.arange(240)[:, None]
    assert (rows * red).sum() / red.sum() < (rows * blue).sum() / blue.sum()  # z up = up
    assert len(np.unique(img[red][:, 0])) > 20  # shaded, not flat

    qpos = np.zeros(model.nq)
    qpos[3] = 1.0
    obj_v, obj_f, _ = render.box_mesh([0.03, 0.03, 0.05])
    obj_v = obj_v + [0.0, -0.06, 0.08]
    t0 = time.perf_counter()
    s = render.grasp_scene(model, qpos, obj_v, obj_f, contacts=obj_v[:3], object_closed=True)
    img = render.render_software(s, render.frame_camera(s, 30.0, 25.0))
    elapsed = time.perf_counter() - t0
    hand = np.all(np.abs(img.astype(int) - render.HAND_COLOR) < 90, axis=-1) & (
        img[..., 0] > img[..., 2] + 40)
    obj = img[..., 2] > img[..., 0] + 25
    dots = (img[..., 1] > img[..., 0] + 60) & (img[..., 1] > img[..., 2] + 60)
    assert hand.sum() > 1000 and obj.sum() > 300 and dots.sum() > 5
    assert elapsed < 5.0  # ~0.1-0.3 s on a free core; generous for a shared machine


@pytest.mark.slow
def test_gl_and_software_draw_the_same_silhouette(model, tmp_path):
    backend = render.gl_backend(allow_software_gl=True)
    if backend is None:
        pytest.skip("no GL backend (EGL, OSMesa) here")
    qpos = np.zeros(model.nq)
    qpos[3] = 1.0
    obj_v, obj_f, _ = render.box_mesh([0.03, 0.03, 0.05])
    scene = render.grasp_scene(model, qpos, obj_v + [0, -0.06, 0.08], obj_f)
    cam = render.frame_camera(scene, 30.0, 25.0, width=160, height=120)
    path = tmp_path / "gl.png"
    render.render_gl(str(DEFAULT_HAND_PATH), obj_v + [0, -0.06, 0.08], obj_f,
                     [render.GLJob(qpos, cam, np.zeros((0, 3)), str(path))], backend)
    gl = render.load_png(path)
    sw = render.render_software(scene, cam)
    fg_gl = np.any(gl != render.BACKGROUND, axis=-1)
    fg_sw = np.any(sw != render.BACKGROUND, axis=-1)
    iou = (fg_gl & fg_sw).sum() / (fg_gl | fg_sw).sum()
    assert iou > 0.9
