"""`kinematics.geom_poses` against MuJoCo C's `mj_kinematics` (the oracle): the bundled hands
at random joint angles and wrist poses (non-unit quaternions too), and a small tree that has
what the hands lack (slide joints, two joints in one body, a body with none, rotated joint
frames); the gradient against central differences in float64; a ball joint falls back to
MJX."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from graspd_jax import hand as hand_lib
from graspd_jax import kinematics, load_hand

TREE = """
<mujoco>
  <worldbody>
    <body name="root" pos="0.1 0 0.2">
      <freejoint/>
      <geom type="box" size="0.02 0.03 0.01" pos="0.01 0 0" quat="0.9 0.1 0.3 0"/>
      <body name="a" pos="0 0.05 0" quat="0.7 0 0.7 0">
        <joint name="h1" type="hinge" axis="0 1 0" pos="0.01 0 0.02"/>
        <joint name="s1" type="slide" axis="1 1 0"/>
        <geom type="capsule" size="0.01 0.02" pos="0 0 0.03"/>
        <body name="b" pos="0.02 0 0.04">
          <geom type="sphere" size="0.01" pos="0.01 0.01 0"/>
          <body name="c" pos="0 0 0.03" euler="0.3 0.2 0.1">
            <joint name="s2" type="slide" axis="0 0 1" ref="0.01"/>
            <joint name="h2" type="hinge" axis="1 0 1" pos="0 0.01 0" ref="0.2"/>
            <geom type="box" size="0.01 0.01 0.02" pos="0 0 0.01" euler="0.5 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _random_qpos(m: mujoco.MjModel, rng, lower=None, upper=None) -> np.ndarray:
    q = rng.normal(size=m.nq) * 0.5
    q[:3] = rng.normal(size=3) * 0.1
    q[3:7] = rng.normal(size=4) * rng.uniform(0.5, 2.0)  # need not be unit
    if lower is not None:
        q[7:] = rng.uniform(lower, upper)
    return q


def _assert_matches_mujoco(m, q, poses, geom_ids, atol):
    """poses = our (xpos, xmat) of geom_ids at qpos q; MuJoCo C's mj_kinematics the oracle."""
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(poses[0], d.geom_xpos[geom_ids], atol=atol)
    np.testing.assert_allclose(poses[1], d.geom_xmat[geom_ids].reshape(-1, 3, 3), atol=atol)


@pytest.mark.parametrize("name", ["shadow", "allegro", "leap"])
def test_hands_match_mujoco(name):
    hand = load_hand(name, num_points=256)
    m = mujoco.MjModel.from_xml_path(hand.path)
    assert kinematics.supports(hand.model)
    rng = np.random.default_rng(1)
    poses = jax.jit(lambda q: hand_lib.geom_poses(hand, q))
    for _ in range(10):
        q = _random_qpos(m, rng, np.asarray(hand.lower), np.asarray(hand.upper))
        _assert_matches_mujoco(m, q, poses(jnp.asarray(q, jnp.float32)), hand.geom_ids, 2e-6)


def test_slide_and_multi_joint_tree_matches_mujoco():
    m = mujoco.MjModel.from_xml_string(TREE)
    ids = np.arange(m.ngeom)
    rng = np.random.default_rng(2)
    with jax.enable_x64(True):
        model = mjx.put_model(m)
        assert kinematics.supports(model)
        assert [len(lv.joints) for lv in kinematics.levels(model)] == [1, 2, 0, 2]
        for _ in range(10):
            q = _random_qpos(m, rng)
            _assert_matches_mujoco(m, q, kinematics.geom_poses(model, jnp.asarray(q), ids), ids,
                                   1e-12)


def test_gradient_matches_central_differences():
    m = mujoco.MjModel.from_xml_string(TREE)
    ids = np.arange(m.ngeom)
    rng = np.random.default_rng(3)
    w = rng.normal(size=(m.ngeom, 12))
    with jax.enable_x64(True):
        model = mjx.put_model(m)
        def f(q):
            xpos, xmat = kinematics.geom_poses(model, q, ids)
            return jnp.sum(w * jnp.concatenate([xpos, xmat.reshape(-1, 9)], axis=1))

        f = jax.jit(f)
        q = jnp.asarray(_random_qpos(m, rng))
        g = np.asarray(jax.grad(f)(q))
        eps = 1e-6
        fd = np.array([(f(q.at[i].add(eps)) - f(q.at[i].add(-eps))) / (2 * eps)
                       for i in range(m.nq)])
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)
        assert np.all(np.isfinite(g)) and np.abs(g[7:]).min() > 0


def test_ball_joint_is_not_supported():
    xml = TREE.replace('<joint name="s1" type="slide" axis="1 1 0"/>',
                       '<joint name="b1" type="ball"/>')
    model = mjx.put_model(mujoco.MjModel.from_xml_string(xml))
    assert not kinematics.supports(model)


def test_point_jacobian_matches_autodiff_in_float64():
    m = mujoco.MjModel.from_xml_string(TREE)
    rng = np.random.default_rng(4)
    with jax.enable_x64(True):
        model = mjx.put_model(m)
        local = jnp.asarray(rng.normal(size=(m.ngeom, 3)) * 0.01)
        body = np.asarray(m.geom_bodyid)
        ids = np.arange(m.ngeom)
        cols = np.array([7, 8, 9, 10])  # h1, s1, s2, h2

        def points(q):
            xpos, xmat = kinematics.geom_poses(model, q, ids)
            return xpos + jnp.einsum("gij,gj->gi", xmat, local)

        q = jnp.asarray(_random_qpos(m, rng))
        jac = jax.jit(lambda q: kinematics.point_jacobian(
            model, *kinematics.forward(model, q)[2:], points(q), body, cols))(q)
        fd = jax.jit(jax.jacfwd(points))(q)[:, :, cols]
        np.testing.assert_allclose(jac, fd, atol=1e-12)
        assert np.abs(np.asarray(jac)[0]).max() == 0  # the root's geom: no finger joint
        with pytest.raises(ValueError, match="hinge or slide"):
            kinematics.point_jacobian(model, *kinematics.forward(model, q)[2:], points(q),
                                      body, np.array([0]))


@pytest.mark.parametrize("name", ["shadow", "leap"])
def test_samples_and_jacobian_match_autodiff(name):
    hand = load_hand(name, num_points=256)
    rng = np.random.default_rng(5)
    q = jnp.asarray(rng.uniform(np.asarray(hand.lower), np.asarray(hand.upper)), jnp.float32)
    wrist = jnp.asarray([0.03, -0.02, 0.1], jnp.float32)
    rot = jnp.asarray(mujoco_rotation(rng), jnp.float32)

    def points(q):
        return hand_lib.surface_points(
            hand, hand_lib.qpos_from(wrist, jnp.asarray(_quat_of(rot)), q))[0]

    pts, jac = jax.jit(lambda q: hand_lib.samples_and_jacobian(hand, wrist, rot, q))(q)
    np.testing.assert_allclose(pts, jax.jit(points)(q), atol=2e-6)
    np.testing.assert_allclose(jac, jax.jit(jax.jacfwd(points))(q), atol=2e-5)


def mujoco_rotation(rng) -> np.ndarray:
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _quat_of(rot) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(rot, np.float64).ravel())
    return quat.astype(np.float32)
