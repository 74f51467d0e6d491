"""Analytic grasp metrics against closed forms: CA (box on a face), IV (sphere-sphere lens),
epsilon (symmetric sphere grasp, brute-force facet enumeration), honesty on bad grasps, and
disk round trips."""

import itertools
import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from graspd_jax.evaluate import EvalConfig, Metrics, evaluate
from graspd_jax.evaluate import metrics as M
from graspd_jax.hand import load_hand
from graspd_jax.objects import load_object

BOX_HALF = (0.02, 0.01, 0.005)  # m, half sizes of the box "hand"
OBJ_BOX = (0.2, 0.2, 0.1)  # m, extents of the box object
SPHERE_R = 0.03  # object sphere radius
HAND_R = 0.02  # sphere "hand" radius
CENTRES = 0.04  # centre distance for the lens


def _toy_hand_xml(geom: str) -> str:
    """A free root body carrying one collision geom, and one finger hinge 0.5 m away whose
    1 mm ball (4 of the samples) never comes near the objects."""
    return f"""
<mujoco>
  <worldbody>
    <body name="root">
      <freejoint name="root_free"/>
      {geom}
      <body name="finger" pos="0 0 0.5">
        <joint name="f1" type="hinge" axis="1 0 0" range="-1 1"/>
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <geom type="sphere" size="0.001" mass="0"/>
      </body>
    </body>
  </worldbody>
  <actuator><position name="a_f1" joint="f1" kp="1"/></actuator>
</mujoco>"""


def _grasps(pos, joint_names, quat=(1.0, 0.0, 0.0, 0.0)):
    pos = np.atleast_2d(np.asarray(pos, np.float64))
    n, j = len(pos), len(joint_names)
    return SimpleNamespace(
        wrist_pos=pos, wrist_quat=np.tile(np.asarray(quat, np.float64), (n, 1)),
        joints=np.zeros((n, j)), pregrasp_joints=np.zeros((n, j)), squeeze_joints=np.zeros((n, j)),
        joint_names=tuple(joint_names))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("metrics")
    box_xml = tmp / "box_hand.xml"
    box_xml.write_text(_toy_hand_xml(
        f'<geom type="box" size="{BOX_HALF[0]} {BOX_HALF[1]} {BOX_HALF[2]}"/>'))
    sphere_xml = tmp / "sphere_hand.xml"
    sphere_xml.write_text(_toy_hand_xml(f'<geom type="sphere" size="{HAND_R}"/>'))
    box_obj = tmp / "box.obj"
    trimesh.creation.box(extents=OBJ_BOX).export(box_obj)
    sphere_obj = tmp / "sphere.obj"
    trimesh.creation.icosphere(subdivisions=4, radius=SPHERE_R).export(sphere_obj)
    return SimpleNamespace(
        box_hand=load_hand(box_xml, num_points=2048),
        sphere_hand=load_hand(sphere_xml, num_points=1024),
        box=load_object(box_obj, cache_dir=tmp),
        sphere=load_object(sphere_obj, cache_dir=tmp),
    )


ANALYTIC = EvalConfig(simulate=False)


def test_interior_in_hand_in_chunks_matches_the_sphere(scene, monkeypatch):
    """Oracle: the sphere hand (radius HAND_R at the root). Counted in chunks of 1000 (4500
    points: the last chunk padded), the inside count and the least SDF are the analytic ones."""
    import jax.numpy as jnp

    from graspd_jax import hand as hand_lib
    from graspd_jax.evaluate import core

    monkeypatch.setattr(core, "_INTERIOR_CHUNK", 1000)
    hand = scene.sphere_hand
    qpos = jnp.concatenate([jnp.array([0.0, 0, 0, 1, 0, 0, 0]), jnp.zeros(len(hand.joint_names))])
    xpos, xmat = hand_lib.geom_poses(hand, qpos)
    x = np.random.default_rng(0).uniform(-0.03, 0.03, size=(4500, 3))
    count, least = core.interior_in_hand(hand, xpos, xmat, jnp.asarray(x, jnp.float32))
    r = np.linalg.norm(x, axis=1)
    assert int(count) == int(np.sum(r < HAND_R)) > 100
    np.testing.assert_allclose(float(least), r.min() - HAND_R, atol=1e-6)


@pytest.mark.parametrize("names", [("j1",), ("f1", "f2")])
def test_grasps_of_another_hand_are_refused_in_one_line(scene, names):
    with pytest.raises(ValueError) as e:
        evaluate(scene.sphere_hand, scene.sphere, _grasps([0.0, 0.0, 0.1], names),
                 config=ANALYTIC)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(scene.sphere_hand.path))
    assert "grasps are for another hand" in msg and f"name {len(names)} joints" in msg


def test_contact_area_box_pressed_on_face(scene):
    """A 4 x 2 x 1 cm box pressed 1 mm into a large flat face: the bottom face (8 cm^2) plus the
    side strips within the threshold, perimeter x (depth + threshold) = 12 cm x 0.4 cm."""
    depth, thr = 0.001, ANALYTIC.contact_threshold_m
    top = OBJ_BOX[2] / 2
    pos = scene.box.mesh.offset + np.array([0.0, 0.0, top + BOX_HALF[2] - depth])
    m = evaluate(scene.box_hand, scene.box, _grasps(pos, scene.box_hand.joint_names),
                 config=ANALYTIC)
    bottom = 4 * BOX_HALF[0] * BOX_HALF[1]
    strips = 4 * (BOX_HALF[0] + BOX_HALF[1]) * (depth + thr)
    expected = (bottom + strips) * 1e4
    assert m.contact_area_cm2[0] == pytest.approx(expected, rel=0.10)
    assert m.max_penetration_mm[0] == pytest.approx(depth * 1e3, abs=0.1)
    # lifted 1 cm clear of the face: no contact, no penetration
    m = evaluate(scene.box_hand, scene.box, _grasps(pos + [0, 0, 0.011], ("f1",)),
                 config=ANALYTIC)
    assert m.contact_area_cm2[0] == 0.0 and m.max_penetration_mm[0] == 0.0
    assert m.penetration_volume_cm3[0] == 0.0


def _lens_volume(r1, r2, d):
    return math.pi * (r1 + r2 - d) ** 2 * (d * d + 2 * d * r2 - 3 * r2 * r2 + 2 * d * r1
                                            + 6 * r1 * r2 - 3 * r1 * r1) / (12 * d)


def test_penetration_volume_sphere_lens(scene):
    """IV of a sphere 'hand' overlapping a sphere object equals the closed-form lens volume."""
    cfg = EvalConfig(simulate=False, interior_spacing_m=0.001)
    pos = scene.sphere.mesh.offset + np.array([CENTRES, 0.0, 0.0])
    m = evaluate(scene.sphere_hand, scene.sphere, _grasps(pos, ("f1",)), config=cfg)
    expected = _lens_volume(SPHERE_R, HAND_R, CENTRES) * 1e6
    assert m.penetration_volume_cm3[0] == pytest.approx(expected, rel=0.03)
    # both spheres reach R + r - d = 1 cm into each other
    assert m.max_penetration_mm[0] == pytest.approx((SPHERE_R + HAND_R - CENTRES) * 1e3, abs=0.5)
    assert m.thresholds["interior_spacing_used_m"] == 0.001


def _sphere_contacts():
    points = np.concatenate([np.eye(3), -np.eye(3)]) * SPHERE_R
    return points, points / SPHERE_R


def _brute_force_epsilon(w):
    """Smallest facet distance of conv(w) by enumerating every 6-subset (independent of qhull).

    A subset spans a facet iff the hyperplane n.x = 1 through it has every point on its side.
    """
    idx = np.array(list(itertools.combinations(range(len(w)), 6)))
    a = w[idx]
    ok = np.abs(np.linalg.det(a)) > 1e-10
    normal = np.linalg.solve(a[ok], np.ones((int(ok.sum()), 6, 1)))[..., 0]
    facet = np.all(w @ normal.T <= 1 + 1e-9, axis=0)
    return float(np.min(1.0 / np.linalg.norm(normal[facet], axis=1)))


@pytest.mark.parametrize("mu", [0.5, 1.0])
def test_epsilon_symmetric_sphere_grasp(mu):
    """Six contacts on the +-axes of a sphere, normals inward, torque scale = radius, 4-edge
    cones: each contact gives torques +-mu along the two axes perpendicular to it, so the
    pure-torque direction (1,1,1)/sqrt(3) has support mu/sqrt(3), and the facet enumeration
    confirms it is the minimum: epsilon = mu / sqrt(3)."""
    points, normals = _sphere_contacts()
    eps, vol = M.q1_metrics(points, normals, mu=mu, num_edges=4, torque_length=SPHERE_R,
                            max_contacts=16)
    assert eps == pytest.approx(mu / math.sqrt(3), rel=1e-6)
    w = M.contact_wrenches(points, normals, mu=mu, num_edges=4, torque_length=SPHERE_R)
    assert eps == pytest.approx(_brute_force_epsilon(w), rel=1e-6)
    assert vol > 0
    # 8 edges only add wrenches: the hull grows
    eps8, vol8 = M.q1_metrics(points, normals, mu=mu, num_edges=8, torque_length=SPHERE_R,
                              max_contacts=16)
    assert eps8 >= eps - 1e-9 and vol8 > vol


def test_a_contact_without_a_normal_is_left_out():
    """A zero-length normal (two contacts on the two sides of a thin wall, clustered) adds
    no cone: the grasp keeps the epsilon of its other contacts, with no 0/0 on the way."""
    points, normals = _sphere_contacts()
    want = M.q1_metrics(points, normals, mu=0.5, num_edges=4, torque_length=SPHERE_R,
                        max_contacts=16)
    more_p = np.concatenate([points, [[0.3 * SPHERE_R, 0.0, 0.0]]])
    more_n = np.concatenate([normals, np.zeros((1, 3))])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = M.q1_metrics(more_p, more_n, mu=0.5, num_edges=4, torque_length=SPHERE_R,
                           max_contacts=16)
        w = M.contact_wrenches(more_p, more_n, mu=0.5, num_edges=4, torque_length=SPHERE_R)
    assert want[0] > 0 and got == pytest.approx(want, rel=1e-9)
    assert w.shape == (len(points) * 4, 6) and np.all(np.isfinite(w))


def test_epsilon_zero_for_one_sided_and_degenerate_contacts():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(20, 3))
    # contacts at elevation > 63 deg with mu = 0.5: every cone edge pushes down (f_z < 0), so
    # nothing can push the object up and the origin lies outside the wrench hull
    d[:, 2] = np.abs(d[:, 2]) + 2 * np.linalg.norm(d[:, :2], axis=1)
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    eps, vol = M.q1_metrics(n * SPHERE_R, n, mu=0.5, num_edges=8, torque_length=SPHERE_R,
                            max_contacts=16)
    assert eps == 0.0 and vol > 0
    empty = np.zeros((0, 3))
    assert M.q1_metrics(empty, empty, mu=0.5, num_edges=8, torque_length=1.0,
                        max_contacts=16) == (0.0, 0.0)
    one = np.array([[0.0, 0.0, SPHERE_R]])
    assert M.q1_metrics(one, one / SPHERE_R, mu=0.5, num_edges=8, torque_length=SPHERE_R,
                        max_contacts=16) == (0.0, 0.0)  # 8 coplanar wrenches: rank < 6
    assert M.wrench_space_metrics(np.full((20, 6), np.nan)) == (0.0, 0.0)
    assert M.q1_metrics(np.full((4, 3), np.nan), np.ones((4, 3)), mu=0.5, num_edges=8,
                        torque_length=1.0, max_contacts=16) == (0.0, 0.0)


def test_cluster_contacts_caps_count_and_keeps_unit_normals():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(200, 3))
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    cp, cn = M.cluster_contacts(p, n, 16)
    assert cp.shape == (16, 3) and np.allclose(np.linalg.norm(cn, axis=1), 1.0)
    cp2, _ = M.cluster_contacts(p, n, 16)
    assert np.array_equal(cp, cp2)


def test_bad_grasps_are_nan_free_and_fail(scene):
    pos = scene.sphere.mesh.offset + np.array([[CENTRES, 0, 0], [np.nan, 0, 0], [0.1, 0, 0]])
    g = _grasps(pos, ("f1",))
    g.wrist_quat[2] = 0.0  # zero quaternion
    g.joints[0, 0] = np.inf
    m = evaluate(scene.sphere_hand, scene.sphere, g, config=EvalConfig(
        grasp_time_s=0.02, squeeze_time_s=0.02, force_time_s=0.1))
    for name, v in m.arrays().items():
        assert np.all(np.isfinite(v)), name
    assert not np.any(m.sim_success)
    assert np.all(m.contact_area_cm2 == 0) and np.all(m.epsilon == 0)
    assert np.all(m.sim_displacement_cm_max > 1.0)  # the object drifts off, nothing holds it


def test_metrics_equal_after_npz_round_trip(scene, tmp_path):
    rng = np.random.default_rng(2)
    pos = scene.sphere.mesh.offset + np.array([CENTRES, 0, 0]) + rng.normal(0, 0.003, (3, 3))
    quat = rng.normal(size=(3, 4))
    g = _grasps(pos, ("f1",))
    g.wrist_quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    np.savez(tmp_path / "g.npz", wrist_pos=g.wrist_pos, wrist_quat=g.wrist_quat,
             joints=g.joints, pregrasp_joints=g.pregrasp_joints,
             squeeze_joints=g.squeeze_joints, joint_names=np.array(g.joint_names))
    with np.load(tmp_path / "g.npz") as f:
        loaded = SimpleNamespace(**{k: f[k] for k in f.files})
    m1 = evaluate(scene.sphere_hand, scene.sphere, g, config=ANALYTIC)
    m2 = evaluate(scene.sphere_hand, scene.sphere, loaded, config=ANALYTIC)
    assert isinstance(m1, Metrics) and m1 == m2
    rows = m1.to_rows()
    assert len(rows) == 3 and set(rows[0]) >= {"grasp", "contact_area_cm2", "sim_success"}
    assert m1.penetration_volume_cm3.min() > 0


def test_evaluate_starts_the_approach_at_the_grasps_pregrasp_wrist(scene):
    """Grasps with ``pregrasp_wrist_pos``: the start check reads MuJoCo's contacts there (the
    sphere 'hand' 15 mm / 0 mm deep in the sphere object), the grasp pose is clear."""
    off = scene.sphere.mesh.offset
    g = _grasps(off + np.array([[0.1, 0, 0], [0.1, 0, 0]]), ("f1",))
    g.pregrasp_wrist_pos = off + np.array([[SPHERE_R + HAND_R - 0.015, 0, 0], [0.2, 0, 0]])
    g.pregrasp_wrist_quat = g.wrist_quat.copy()
    m = evaluate(scene.sphere_hand, scene.sphere, g, config=EvalConfig(
        grasp_time_s=0.02, squeeze_time_s=0.02, force_time_s=0.2))
    assert m.sim_start_fail.tolist() == [True, False]
    assert m.pregrasp_penetration_mm[0] == pytest.approx(15.0, abs=0.5)  # mesh facets
    assert m.pregrasp_penetration_mm[1] == 0.0
    assert np.all(m.sim_penetration_mm == 0.0) and np.all(m.self_penetration_mm == 0.0)
    assert not m.sim_success.any()
    assert m.sim_directions_held[1] <= 1  # only the pull towards the hand 5 cm away may stop
    assert m.thresholds["protocol"] == "dexgraspbench" and m.thresholds["force_used_n"] == 1.0


def test_fingertip_links_name_hand_bodies():
    from graspd_jax.evaluate.core import fingertip_names

    hand = SimpleNamespace(link_names=("palm", "a_tip", "b_tip"), fingertip_links=(2, 1))
    assert fingertip_names(hand) == ("b_tip", "a_tip")
    hand.fingertip_links = ("a_tip",)
    assert fingertip_names(hand) == ("a_tip",)
    assert fingertip_names(SimpleNamespace(link_names=("palm",))) is None
