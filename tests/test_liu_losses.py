"""L_coll, L_self, L_guide (Liu et al. 2020 §IV-C..E) and the labelled Shadow Hand grasp points."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from graspd_jax import hand as hand_lib
from graspd_jax.objectives import liu2020 as liu

IDENTITY = jnp.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def hand():
    return hand_lib.load_hand(num_points=384)


@pytest.fixture(scope="module")
def mj(hand):
    return mujoco.MjModel.from_xml_path(hand.path)


@pytest.fixture(scope="module")
def kin(hand):
    """jit: joints -> (qpos, geom xpos, geom xmat, surface points, grasp points, normals)."""

    @jax.jit
    def run(joints):
        qpos = hand_lib.qpos_from(jnp.zeros(3), IDENTITY, joints)
        xpos, xmat = hand_lib.geom_poses(hand, qpos)
        pts, _ = hand_lib.surface_points(hand, qpos)
        gp, gn = liu.grasp_point_frames(hand, xpos, xmat)
        return qpos, xpos, xmat, pts, gp, gn

    return lambda joints: run(jnp.asarray(joints, jnp.float32))


@pytest.fixture(scope="module")
def self_loss(hand):
    return jax.jit(lambda xpos, xmat, pts, link: liu.l_self(hand, xpos, xmat, pts, link))


@pytest.fixture(scope="module")
def link_sdf(hand):
    return jax.jit(lambda xpos, xmat, x: hand_lib.link_sdf(hand, xpos, xmat, x))


# ------------------------------------------------------------------------------------ L_coll


def test_l_coll_zero_outside_positive_inside_finite_grad():
    assert float(liu.l_coll(jnp.array([0.0, 0.01, 0.2]))) == 0.0
    np.testing.assert_allclose(
        float(liu.l_coll(jnp.array([-0.002, 0.01, -0.001]))), 5e-6, rtol=1e-5
    )
    g = jax.grad(liu.l_coll)(jnp.array([0.0, -0.002, 0.003]))
    np.testing.assert_allclose(np.asarray(g), [0.0, -0.004, 0.0], atol=1e-9)


# ------------------------------------------------------------------------------------ L_guide


def test_l_guide_sum_of_squared_distances():
    n = jnp.tile(jnp.array([0.0, 0.0, 1.0]), (3, 1))
    p = jnp.zeros((3, 3))
    assert float(liu.l_guide(p, jnp.zeros(3), n, -n)) == 0.0
    d = jnp.array([0.01, -0.02, 0.0])
    np.testing.assert_allclose(float(liu.l_guide(p, d, n, -n)), 5e-4, rtol=1e-6)
    g = jax.grad(lambda d: liu.l_guide(p, d, n, -n))(d)
    np.testing.assert_allclose(np.asarray(g), 2 * np.asarray(d), rtol=1e-6)


# ------------------------------------------------------------------------------------ L_self


def test_exclusion_mask_adjacent_and_touching(hand):
    mask = liu.link_exclusion_mask(hand)
    names = hand.link_names
    assert mask.shape == (hand.num_links, hand.num_links) and np.all(mask == mask.T)
    assert np.all(np.diag(mask))
    for child, parent in enumerate(hand.link_parent):
        if parent >= 0:
            assert mask[child, parent]
    i, j = names.index("rh_thproximal"), names.index("rh_thmiddle")
    assert mask[i, j]  # Menagerie <exclude> (joined through the small hub link)
    i, j = names.index("rh_ffdistal"), names.index("rh_thdistal")
    assert not mask[i, j]


def test_l_self_zero_in_open_hand_positive_when_fingers_collide(hand, kin, self_loss):
    def value(joints):
        _, xpos, xmat, pts, _, _ = kin(joints)
        return float(self_loss(xpos, xmat, pts, hand.point_link))

    assert value(np.zeros(hand.num_joints)) == 0.0
    assert value(hand_lib.default_open_joints(hand)) == 0.0
    # Fingers curled at 80% of their upper limits run into each other and the thumb.
    assert value(0.8 * np.asarray(hand.upper)) > 0.01


def test_l_self_point_inside_other_link_and_finite_grad(hand, kin, self_loss, link_sdf):
    # Points of link A placed inside a non-adjacent link B: their penetration depth counts.
    names = hand.link_names
    a, b = names.index("rh_ffdistal"), names.index("rh_thdistal")
    _, xpos, xmat, _, _, _ = kin(np.zeros(hand.num_joints))
    geom_b = int(np.flatnonzero(np.asarray(hand.geom_link) == b)[0])
    centre = xpos[geom_b] + jnp.array([0.002, 0.0, 0.0])
    pts = jnp.stack([centre, centre + jnp.array([0.0, 0.0, 0.5])])  # inside B; far away
    link = jnp.array([a, a])
    val = self_loss(xpos, xmat, pts, link)
    depth = -link_sdf(xpos, xmat, pts[:1])[0, b]
    np.testing.assert_allclose(float(val), float(depth), rtol=1e-5)
    assert float(val) > 0.005
    assert float(self_loss(xpos, xmat, pts, jnp.array([b, b]))) == 0.0  # own link: nothing
    grad = jax.jit(jax.grad(lambda x, l: liu.l_self(hand, xpos, xmat, x, l)))
    g = grad(pts, link)
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.abs(g).sum()) > 0
    # Exactly on B's surface (d = 0) the gradient stays finite.
    sdf_b = jax.value_and_grad(lambda x: link_sdf(xpos, xmat, x[None])[0, b])
    d, n = sdf_b(pts[0])
    on = pts[0] - d * n  # one projection onto an exact distance field lands on the surface
    assert abs(float(sdf_b(on)[0])) < 1e-6
    assert np.all(np.isfinite(np.asarray(grad(on[None], link[:1]))))


# ------------------------------------------------------------------------------ grasp points


def test_grasp_points_load_and_lie_on_their_link(hand, mj, kin, link_sdf):
    body, pos, nrm, labels = liu.load_grasp_points(hand)
    assert 40 <= len(labels) <= 50 and len(set(labels)) == len(labels)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
    link_of_body = {mj.body(n).id: i for i, n in enumerate(hand.link_names)}
    own = np.array([link_of_body[int(b)] for b in body])
    fingers = {hand.finger_of_link[i] for i in own}
    assert fingers == {0, 1, 2, 3, 4, 5}  # palm and all five fingers
    own_sdf = jax.jit(
        jax.vmap(
            jax.value_and_grad(lambda y, k, xp, xm: link_sdf(xp, xm, y[None])[0, k]),
            in_axes=(0, 0, None, None),
        )
    )
    for joints in (np.zeros(hand.num_joints), 0.7 * np.asarray(hand.upper)):
        _, xpos, xmat, _, gp, gn = kin(joints)
        d, grad = own_sdf(gp, jnp.asarray(own), xpos, xmat)
        assert float(jnp.abs(d).max()) < 1e-3  # on the surface of its own link
        # Outward: the own link's SDF gradient agrees with the stored normal.
        assert float(jnp.min(jnp.sum(grad * gn, axis=-1))) > 0.99


def test_grasp_points_match_mujoco_body_frames(hand, mj, kin):
    body, pos, nrm, labels = liu.load_grasp_points(hand)
    rng = np.random.default_rng(0)
    joints = rng.uniform(np.asarray(hand.lower), np.asarray(hand.upper))
    qpos, _, _, _, gp, gn = kin(joints)
    data = mujoco.MjData(mj)
    data.qpos[:] = np.asarray(qpos)
    mujoco.mj_kinematics(mj, data)
    rot = data.xmat[body].reshape(-1, 3, 3)
    np.testing.assert_allclose(
        np.asarray(gp), data.xpos[body] + np.einsum("nab,nb->na", rot, pos), atol=1e-5
    )
    np.testing.assert_allclose(np.asarray(gn), np.einsum("nab,nb->na", rot, nrm), atol=1e-5)


def test_finger_pads_face_the_flexion_direction(hand, mj):
    # Flexing a phalanx's own joint moves its pad points along their outward normal.
    body, pos, nrm, labels = liu.load_grasp_points(hand)
    flex_joint = {"distal": "J1", "middle": "J2", "proximal": "J3"}
    data = mujoco.MjData(mj)
    checked = 0
    for b, p, n, label in zip(body, pos, nrm, labels):
        finger, part = label.split("_")[:2]
        if finger not in ("ff", "mf", "rf", "lf", "th") or part not in flex_joint:
            continue
        if finger == "th" and part == "proximal":  # its joint THJ4 abducts, not flexes
            continue
        joint = (
            "rh_"
            + finger.upper()
            + ({"middle": "J2", "distal": "J1"}[part] if finger == "th" else flex_joint[part])
        )
        adr = mj.jnt_qposadr[mj.joint(joint).id]
        world = []
        for angle in (0.3, 0.31):
            data.qpos[:] = 0
            data.qpos[3] = 1
            data.qpos[adr] = angle
            mujoco.mj_kinematics(mj, data)
            world.append(
                (data.xpos[b] + data.xmat[b].reshape(3, 3) @ p, data.xmat[b].reshape(3, 3) @ n)
            )
        velocity = world[1][0] - world[0][0]
        assert velocity @ world[0][1] > 0.0, label
        checked += 1
    assert checked >= 30


def test_terms_jit_vmap_grad(hand, kin):
    def total(xpos, xmat, pts, d_hand, d_gp):
        gp, gn = liu.grasp_point_frames(hand, xpos, xmat)
        return (
            liu.l_coll(d_hand)
            + liu.l_self(hand, xpos, xmat, pts, hand.point_link)
            + 0.1 * liu.l_guide(gp, d_gp, -gn, gn)
        )

    rng = np.random.default_rng(1)
    frames = [kin(f * np.asarray(hand.upper)) for f in (0.8, 0.9)]
    xpos, xmat, pts = (jnp.stack([f[k] for f in frames]) for k in (1, 2, 3))
    d_hand = jnp.asarray(rng.normal(scale=0.003, size=(2, pts.shape[1])), jnp.float32)
    d_gp = jnp.zeros((2, frames[0][4].shape[0]))  # every grasp point exactly on the surface
    vg = jax.jit(jax.vmap(jax.value_and_grad(total, argnums=(0, 2, 3, 4))))
    values, grads = vg(xpos, xmat, pts, d_hand, d_gp)
    assert values.shape == (2,) and np.all(np.asarray(values) > 0)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)
    assert float(jnp.abs(grads[1]).sum()) > 0  # self-collision pushes the points
    single = total(xpos[0], xmat[0], pts[0], d_hand[0], d_gp[0])
    np.testing.assert_allclose(float(values[0]), float(single), rtol=1e-5)


def test_grasp_points_on_collision_geometry_float64(mj):
    """Every grasp point is on its body's collision geometry (float64, body frame): the
    smallest signed distance to the body's geoms is 0 within 1e-7 m (hull planes float32)."""
    from graspd_jax import geometry

    hand = hand_lib.load_hand(num_points=256, hull_tolerance=0.0)  # every hull face plane
    body, pos, nrm, labels = liu.load_grasp_points(hand)
    planes = np.asarray(hand.hull_planes, np.float64)
    for b, p, label in zip(body, pos, labels):
        d = []
        for g in np.flatnonzero(mj.geom_bodyid[np.asarray(hand.geom_ids)] == b):
            gid = int(hand.geom_ids[g])
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, mj.geom_quat[gid])
            local = rot.reshape(3, 3).T @ (p - mj.geom_pos[gid])
            if hand.geom_hull[g] >= 0:
                pl = planes[hand.geom_hull[g]]
                d.append(np.max(pl[:, :3] @ local - pl[:, 3]))
            else:
                with jax.enable_x64(True):
                    d.append(float(geometry.primitive_sdf(
                        int(hand.geom_type[g]), jnp.asarray(mj.geom_size[gid]),
                        jnp.asarray(local))))
        assert abs(min(d)) < 1e-7, (label, min(d))
