"""graspd_jax.hand and the bundled Shadow Hand MJCF, with MuJoCo C as the kinematics oracle."""

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspd_jax import geometry
from graspd_jax import hand as H

FK_TOL = 1e-5  # m and rotation entries, float32 MJX vs float64 MuJoCo C
NUM_POINTS = 512

# Menagerie Shadow Hand E3M5 (right_hand.xml) finger joints, in its body order, and ranges
# (rad) from its default classes knuckle/proximal/middle_distal/metacarpal/th*.
_KNUCKLE, _PROXIMAL, _MIDDLE_DISTAL = (-0.349066, 0.349066), (-0.261799, 1.5708), (0.0, 1.5708)
MENAGERIE_RANGES = {
    **{f"rh_{f}J4": _KNUCKLE for f in ("FF", "MF", "RF")},
    **{f"rh_{f}J3": _PROXIMAL for f in ("FF", "MF", "RF", "LF")},
    **{f"rh_{f}J{i}": _MIDDLE_DISTAL for f in ("FF", "MF", "RF", "LF") for i in (2, 1)},
    "rh_LFJ5": (0.0, 0.785398),
    "rh_LFJ4": _KNUCKLE,
    "rh_THJ5": (-1.0472, 1.0472),
    "rh_THJ4": (0.0, 1.22173),
    "rh_THJ3": (-0.20944, 0.20944),
    "rh_THJ2": (-0.698132, 0.698132),
    "rh_THJ1": (-0.261799, 1.5708),
}
MENAGERIE_ORDER = (
    [f"rh_{f}J{i}" for f in ("FF", "MF", "RF") for i in (4, 3, 2, 1)]
    + [f"rh_LFJ{i}" for i in (5, 4, 3, 2, 1)]
    + [f"rh_THJ{i}" for i in (5, 4, 3, 2, 1)]
)
FINGER_PREFIX = {"ff": 1, "mf": 2, "rf": 3, "lf": 4, "th": 5}


@pytest.fixture(scope="module")
def hand() -> H.Hand:
    return H.load_hand(num_points=NUM_POINTS, seed=0)


@pytest.fixture(scope="module")
def mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(H.DEFAULT_HAND_PATH))


@pytest.fixture(scope="module")
def random_qpos(hand) -> np.ndarray:
    """(10, 7 + J) random wrist poses and joint vectors within limits."""
    rng = np.random.default_rng(0)
    n = 10
    pos = rng.uniform(-0.3, 0.3, size=(n, 3))
    quat = Rotation.random(n, random_state=1).as_quat(scalar_first=True)
    joints = rng.uniform(np.asarray(hand.lower), np.asarray(hand.upper), size=(n, hand.num_joints))
    return np.concatenate([pos, quat, joints], axis=1)


@pytest.fixture(scope="module")
def mj_poses(mj_model, random_qpos, hand):
    """MuJoCo C geom poses of our geoms for each random qpos: (n,G,3), (n,G,3,3)."""
    data = mujoco.MjData(mj_model)
    ids = np.asarray(hand.geom_ids)
    xpos, xmat = [], []
    for q in random_qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(mj_model, data)
        xpos.append(data.geom_xpos[ids].copy())
        xmat.append(data.geom_xmat[ids].reshape(-1, 3, 3).copy())
    return np.stack(xpos), np.stack(xmat)


@pytest.fixture(scope="module")
def mjx_outputs(hand, random_qpos):
    """One compile: geom poses, surface points, hand and link SDFs for all random qpos, plus
    the first qpos with a non-unit quaternion and the open hand at the origin."""
    probe = jnp.asarray(np.random.default_rng(2).uniform(-0.08, 0.08, (64, 3)), jnp.float32)
    scaled = random_qpos[:1].copy()
    scaled[:, 3:7] *= 3.0
    open_q = H.qpos_from(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), H.default_open_joints(hand))
    batch = np.concatenate([random_qpos, scaled, np.asarray(open_q)[None]])
    n = random_qpos.shape[0]

    def one(q):
        xpos, xmat = H.geom_poses(hand, q)
        pts, nrm = H.surface_points(hand, q)
        # probes: a cloud around the wrist, and points 2 mm inside / outside the surface
        every = slice(None, None, 8)
        x = jnp.concatenate([probe + q[:3], (pts - 2e-3 * nrm)[every], (pts + 2e-3 * nrm)[every]])
        hand_d, link_d = H.hand_sdf(hand, xpos, xmat, x), H.link_sdf(hand, xpos, xmat, x)
        return xpos, xmat, pts, nrm, hand_d, link_d, x

    out = jax.jit(jax.vmap(one))(jnp.asarray(batch, jnp.float32))
    names = ("xpos", "xmat", "points", "normals", "hand_sdf", "link_sdf", "probe")
    res = {k: np.asarray(v[:n], np.float64) for k, v in zip(names, out)}
    res["scaled_xpos"], res["scaled_xmat"] = (np.asarray(v[n]) for v in out[:2])
    res["open_xpos"], res["open_xmat"] = out[0][n + 1], out[1][n + 1]
    return res


@pytest.fixture(scope="module")
def sdf_value_and_grad(hand):
    """jit: (xpos, xmat, x (M,3)) -> hand_sdf (M,), its gradient in x (M,3)."""

    def f(xpos, xmat, x):
        sdf = lambda x: H.hand_sdf(hand, xpos, xmat, x)  # noqa: E731
        return sdf(x), jax.grad(lambda x: sdf(x).sum())(x)

    return jax.jit(f)


# ---------------------------------------------------------------- the MJCF


def test_mjcf_joints_are_menageries(mj_model, hand):
    assert mj_model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert mj_model.joint(0).name == "rh_root"
    assert mj_model.body(int(mj_model.jnt_bodyid[0])).name == "rh_wrist"
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    hinges = [j for j in range(mj_model.njnt) if mj_model.jnt_type[j] == hinge]
    assert len(hinges) == 22 == mj_model.njnt - 1 == hand.num_joints
    assert list(hand.joint_names) == MENAGERIE_ORDER
    for j, name in enumerate(hand.joint_names):
        np.testing.assert_allclose(
            [hand.lower[j], hand.upper[j]], MENAGERIE_RANGES[name], atol=1e-6, err_msg=name
        )
    assert mj_model.nq == 7 + 22 and mj_model.ntendon == 0


def test_mjcf_actuators_one_per_joint_in_order(mj_model, hand):
    assert mj_model.nu == hand.num_joints
    for a, name in enumerate(hand.joint_names):
        assert mj_model.actuator(a).name == name.replace("rh_", "rh_A_")
        jnt = int(mj_model.actuator_trnid[a, 0])
        assert mj_model.joint(jnt).name == name
        np.testing.assert_allclose(mj_model.actuator_ctrlrange[a], mj_model.jnt_range[jnt])
        assert mj_model.actuator_gainprm[a, 0] > 0


def test_mjcf_collision_scheme_and_primitives(mj_model):
    for g in range(mj_model.ngeom):
        assert int(mj_model.geom_type[g]) in geometry.SUPPORTED_GEOM_TYPES
        assert mj_model.geom_margin[g] == 0 and mj_model.geom_gap[g] == 0
        ct, ca = int(mj_model.geom_contype[g]), int(mj_model.geom_conaffinity[g])
        assert not (ct & ca), "hand geoms must not collide with each other"
        assert ca & 1, "hand geoms must collide with default (contype=1) objects"


def test_mjcf_puts_in_mjx(mj_model):
    mujoco.mjx.put_model(mj_model)


def test_default_path_inside_repo():
    assert H.DEFAULT_HAND_PATH.is_file()
    root = Path(__file__).resolve().parent.parent
    assert H.DEFAULT_HAND_PATH == root / "graspd_jax" / "models" / "shadow_hand" / "shadow_hand.xml"


# ---------------------------------------------------------------- Hand structure


def test_hand_structure(hand, mj_model):
    G, L = len(hand.geom_type), hand.num_links
    assert hand.points_local.shape == hand.normals_local.shape == (NUM_POINTS, 3)
    assert hand.geom_size.shape == (G, 3) and hand.geom_link.shape == (G,)
    assert hand.point_geom.dtype == jnp.int32 and hand.point_link.dtype == jnp.int32
    assert isinstance(hand.geom_type, np.ndarray)
    np.testing.assert_array_equal(hand.geom_type, mj_model.geom_type[np.asarray(hand.geom_ids)])
    np.testing.assert_array_equal(hand.point_link, np.asarray(hand.geom_link)[hand.point_geom])
    assert len(hand.link_parent) == len(hand.finger_of_link) == L
    assert hand.link_names[0] == "rh_wrist" and hand.link_parent[0] == -1
    for i, name in enumerate(hand.link_names):
        body = mj_model.body(name)
        if i > 0:
            assert hand.link_parent[i] == hand.link_names.index(
                mj_model.body(int(body.parentid[0])).name
            )
        tag = name.removeprefix("rh_")[:2]
        assert hand.finger_of_link[i] == FINGER_PREFIX.get(tag, 0), name
    assert len(hand.sha256) == 64 and Path(hand.path) == H.DEFAULT_HAND_PATH


def test_hand_is_a_pytree_and_jits_without_retracing(hand):
    leaves, treedef = jax.tree_util.tree_flatten(hand)
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert isinstance(back.geom_type, np.ndarray) and back.joint_names == hand.joint_names
    traces = []

    @jax.jit
    def f(h, xpos, xmat, x):
        traces.append(1)
        return H.hand_sdf(h, xpos, xmat, x)

    G = len(hand.geom_type)
    xpos, xmat, x = jnp.zeros((G, 3)), jnp.tile(jnp.eye(3), (G, 1, 1)), jnp.ones((2, 3))
    f(hand, xpos, xmat, x)
    f(back, xpos, xmat, x + 0.01)
    assert len(traces) == 1


def test_surface_points_allocated_by_area(hand):
    """Points per geom follow area (at least MIN_POINTS_PER_GEOM); areas add up exactly."""
    big = H.load_hand(num_points=2048, seed=3)
    for h in (hand, big):
        sizes = np.asarray(h.geom_size, np.float64)
        areas = np.array([geometry.primitive_area(int(t), s) for t, s in zip(h.geom_type, sizes)])
        counts = np.bincount(np.asarray(h.point_geom), minlength=len(areas))
        assert counts.sum() == h.points_local.shape[0] and counts.min() >= H.MIN_POINTS_PER_GEOM
        quota = counts.sum() * areas / areas.sum()
        free = quota > H.MIN_POINTS_PER_GEOM + 1  # geoms not held up by the floor
        # a few geoms at the floor take points from the rest: the excess is spread thinly
        assert np.all(np.abs(counts[free] - quota[free]) <= 2), (counts, quota)
        area_sum = np.bincount(np.asarray(h.point_geom), np.asarray(h.point_area, np.float64))
        np.testing.assert_allclose(area_sum, areas, rtol=1e-6)
        assert np.array_equal(
            np.asarray(h.geom_point_start), np.concatenate([[0], np.cumsum(counts)])
        )


def test_surface_sampling_is_deterministic():
    a = H.load_hand(num_points=256, seed=7)
    b = H.load_hand(num_points=256, seed=7)
    c = H.load_hand(num_points=256, seed=8)
    np.testing.assert_array_equal(a.points_local, b.points_local)
    assert not np.array_equal(a.points_local, c.points_local)


def test_samples_on_their_geom_and_normals_are_sdf_gradients(hand):
    """With every geom at the origin, each sample's own geom has sdf 0 and gradient = normal."""
    G = len(hand.geom_type)
    eye = jnp.tile(jnp.eye(3), (G, 1, 1))

    def own(x):
        d = H.geom_sdf(hand, jnp.zeros((G, 3)), eye, x)  # (P, G), each column in its geom frame
        return jnp.take_along_axis(d, hand.point_geom[:, None], axis=1)[:, 0]

    d, grad = jax.jit(lambda x: (own(x), jax.grad(lambda x: own(x).sum())(x)))(hand.points_local)
    np.testing.assert_allclose(np.linalg.norm(hand.normals_local, axis=1), 1.0, atol=1e-6)
    assert np.abs(np.asarray(d)).max() < 1e-6
    np.testing.assert_allclose(grad, hand.normals_local, atol=1e-5)


# ---------------------------------------------------------------- kinematics vs MuJoCo C


def test_geom_poses_match_mujoco(mjx_outputs, mj_poses):
    xpos, xmat = mj_poses
    np.testing.assert_allclose(mjx_outputs["xpos"], xpos, atol=FK_TOL)
    np.testing.assert_allclose(mjx_outputs["xmat"], xmat, atol=FK_TOL)


def test_surface_points_are_mujoco_geom_pose_applied(mjx_outputs, mj_poses, hand):
    xpos, xmat = mj_poses
    pg = np.asarray(hand.point_geom)
    pts_local = np.asarray(hand.points_local, np.float64)
    nrm_local = np.asarray(hand.normals_local, np.float64)
    want_p = np.einsum("npij,pj->npi", xmat[:, pg], pts_local) + xpos[:, pg]
    want_n = np.einsum("npij,pj->npi", xmat[:, pg], nrm_local)
    np.testing.assert_allclose(mjx_outputs["points"], want_p, atol=FK_TOL)
    np.testing.assert_allclose(mjx_outputs["normals"], want_n, atol=FK_TOL)


def test_unnormalised_wrist_quaternion_is_normalised(mjx_outputs, mj_poses):
    np.testing.assert_allclose(mjx_outputs["scaled_xpos"], mj_poses[0][0], atol=FK_TOL)
    np.testing.assert_allclose(mjx_outputs["scaled_xmat"], mj_poses[1][0], atol=FK_TOL)


# ---------------------------------------------------------------- SDFs


def _brute_geom_sdf(hand, xpos, xmat, x):
    """(M, G) by projection onto each primitive, numpy float64 (independent of geometry.py)."""
    out = np.empty((x.shape[0], len(hand.geom_type)))
    for g, t in enumerate(hand.geom_type):
        size = np.asarray(hand.geom_size[g], np.float64)
        loc = (x - xpos[g]) @ xmat[g]
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            out[:, g] = np.linalg.norm(loc, axis=1) - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis_pt = np.zeros_like(loc)
            axis_pt[:, 2] = np.clip(loc[:, 2], -size[1], size[1])
            out[:, g] = np.linalg.norm(loc - axis_pt, axis=1) - size[0]
        else:
            inside = np.all(np.abs(loc) <= size, axis=1)
            d_out = np.linalg.norm(loc - np.clip(loc, -size, size), axis=1)
            out[:, g] = np.where(inside, -np.min(size - np.abs(loc), axis=1), d_out)
    return out


def test_hand_and_link_sdf_match_brute_force(hand, mjx_outputs, mj_poses):
    xpos, xmat = mj_poses
    geom_link = np.asarray(hand.geom_link)
    for i in range(xpos.shape[0]):
        d = _brute_geom_sdf(hand, xpos[i], xmat[i], mjx_outputs["probe"][i])
        assert np.any(d.min(axis=1) < 0)  # some probes are inside the hand
        np.testing.assert_allclose(mjx_outputs["hand_sdf"][i], d.min(axis=1), atol=2e-6)
        want_link = np.stack(
            [d[:, geom_link == k].min(axis=1) for k in range(hand.num_links)], axis=1
        )
        np.testing.assert_allclose(mjx_outputs["link_sdf"][i], want_link, atol=2e-6)


def test_hand_sdf_sign_inside_outside(mjx_outputs, sdf_value_and_grad):
    """Surface samples are on the hand, pushed 1 mm inwards inside it; far points outside."""
    pts, nrm = mjx_outputs["points"][0], mjx_outputs["normals"][0]
    xpos, xmat = (jnp.asarray(mjx_outputs[k][0], jnp.float32) for k in ("xpos", "xmat"))
    far = np.broadcast_to(pts.max(axis=0) + 0.01, pts.shape)
    x = jnp.asarray(np.concatenate([pts, pts - 1e-3 * nrm, far]), jnp.float32)
    d = np.asarray(sdf_value_and_grad(xpos, xmat, x)[0]).reshape(3, -1)
    assert np.all(d[0] < 1e-6)  # on its own geom; other geoms may overlap it
    assert np.all(d[1] < 0)
    assert np.all(d[2] > 0.01)


def test_sdf_gradients_finite_at_geom_centres(hand, mjx_outputs):
    """At each geom's centre (sphere centre, capsule axis, box centre) gradients are finite."""
    xpos, xmat = (jnp.asarray(mjx_outputs[k][0], jnp.float32) for k in ("xpos", "xmat"))

    def grads(xpos, xmat):
        g_hand = jax.grad(lambda x: H.hand_sdf(hand, xpos, xmat, x).sum())(xpos)
        g_link = jax.grad(lambda x: H.link_sdf(hand, xpos, xmat, x).sum())(xpos)
        g_pose = jax.grad(lambda p, m: H.hand_sdf(hand, p, m, xpos).sum(), (0, 1))(xpos, xmat)
        return g_hand, g_link, g_pose

    for g in jax.tree_util.tree_leaves(jax.jit(grads)(xpos, xmat)):
        assert np.all(np.isfinite(np.asarray(g)))


def test_palm_constants_lie_on_palm_surface(mjx_outputs, sdf_value_and_grad):
    """PALM_CENTER_LOCAL is on the palm's inner face, PALM_NORMAL_LOCAL its outward normal."""
    normal = np.asarray(H.PALM_NORMAL_LOCAL)
    x = np.stack([H.PALM_CENTER_LOCAL, H.PALM_CENTER_LOCAL + 0.01 * normal])
    pose = mjx_outputs["open_xpos"], mjx_outputs["open_xmat"]
    d, grad = sdf_value_and_grad(*pose, jnp.asarray(x, jnp.float32))
    np.testing.assert_allclose(d, [0.0, 0.01], atol=1e-6)
    np.testing.assert_allclose(grad, np.stack([normal, normal]), atol=1e-6)


def test_default_open_joints_inside_limits(hand):
    j = np.asarray(H.default_open_joints(hand))
    assert j.shape == (hand.num_joints,)
    assert np.all(j >= np.asarray(hand.lower)) and np.all(j <= np.asarray(hand.upper))
    flex = [j[hand.joint_names.index(f"rh_{f}J3")] for f in ("FF", "MF", "RF", "LF")]
    assert np.all(np.array(flex) > 0)


# ---------------------------------------------------------------- load errors

_BAD_MJCF = {
    "must be a free joint": """<mujoco><worldbody><body name="b"><joint type="hinge" range="0 1"/>
        <geom type="sphere" size="0.01"/></body></worldbody></mujoco>""",
    "not a hinge": """<mujoco><worldbody><body name="b"><freejoint/><geom size="0.01"/>
        <body name="c"><joint type="slide" range="0 1"/><geom size="0.01"/></body>
        </body></worldbody></mujoco>""",
    "has no range": """<mujoco><compiler autolimits="false"/><worldbody><body name="b">
        <freejoint/><geom size="0.01"/><body name="c"><joint type="hinge"/>
        <geom size="0.01"/></body></body></worldbody></mujoco>""",
    "only sphere, capsule, box": """<mujoco><worldbody><body name="b"><freejoint/>
        <geom type="cylinder" size="0.01 0.02"/></body></worldbody></mujoco>""",
}


@pytest.mark.parametrize("reason", sorted(_BAD_MJCF))
def test_load_errors_name_file_and_reason(tmp_path, reason):
    path = tmp_path / "bad.xml"
    path.write_text(_BAD_MJCF[reason])
    with pytest.raises(ValueError, match=reason) as err:
        H.load_hand(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_load_missing_file(tmp_path):
    with pytest.raises(ValueError, match="no such MJCF file"):
        H.load_hand(tmp_path / "missing.xml")


def test_load_minimal_other_hand(tmp_path):
    """Any MJCF with a free root and hinge fingers loads; jointless chains are finger 0."""
    path = tmp_path / "two_finger.xml"
    path.write_text(
        """<mujoco><compiler angle="radian"/><worldbody><body name="base"><freejoint/>
        <geom type="box" size="0.02 0.01 0.03"/>
        <body name="f1" pos="0.01 0 0.03"><joint type="hinge" range="0 1.5"/>
          <geom type="capsule" size="0.005 0.01" pos="0 0 0.01"/></body>
        <body name="f2" pos="-0.01 0 0.03"><joint type="hinge" range="-0.5 1"/>
          <geom type="capsule" size="0.005 0.01" pos="0 0 0.01"/>
          <geom type="sphere" size="0.003" contype="0" conaffinity="0"/></body>
        </body></worldbody></mujoco>"""
    )
    h = H.load_hand(path, num_points=64)
    assert h.link_names == ("base", "f1", "f2") and h.finger_of_link == (0, 1, 2)
    assert h.link_parent == (-1, 0, 0) and len(h.geom_type) == 3  # visual sphere skipped
    j = np.asarray(H.default_open_joints(h))
    np.testing.assert_allclose(j, [0.15 * 1.5, 0.15], atol=1e-6)
