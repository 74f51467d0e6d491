"""Learning mode (Liu et al. 2020): grasp network, output map, compound loss; jit + vmap + grad."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from graspd_jax import hand as hand_lib
from graspd_jax import learning, rotations
from graspd_jax import losses as losses_lib
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.objectives import liu2020
from graspd_jax.objects import load_object
from graspd_jax.optim import adam

NET = learning.NetConfig(num_heads=2, point_sizes=(16, 32), head_sizes=(32,))
LOSS = learning.LiuLoss(num_directions=16, length_unit=0.01)


@pytest.fixture(scope="module")
def hand():
    return hand_lib.load_hand(num_points=192)


@pytest.fixture(scope="module")
def sdfs(tmp_path_factory):
    """Two tiny objects (a box and a sphere) at the same grid size, stacked."""
    folder = tmp_path_factory.mktemp("learning")
    meshes = [trimesh.creation.box(extents=(0.05, 0.06, 0.08)),
              trimesh.creation.icosphere(subdivisions=2, radius=0.035)]
    out = []
    for i, m in enumerate(meshes):
        path = folder / f"o{i}.obj"
        m.export(path)
        out.append(load_object(path, resolution=16, num_surface=64, cache_dir=folder).sdf)
    return jax.tree.map(lambda *x: jnp.stack(x), *out)


@pytest.fixture(scope="module")
def net(hand):
    return learning.init_grasp_net(jax.random.key(0), hand.num_dof, NET)


@pytest.fixture(scope="module")
def batch_grad(hand):
    """jit(value_and_grad of the mean loss over a batch of objects x heads)."""

    def batch_loss(net, sdfs):
        loss, _ = jax.vmap(lambda s: learning.object_loss(net, hand, s, NET, LOSS))(sdfs)
        return jnp.mean(loss)

    return jax.jit(jax.value_and_grad(batch_loss))


def test_mlp_shapes_and_init_scale():
    params = learning.init_mlp(jax.random.key(1), (3, 8, 5), last_scale=0.0)
    assert [p["w"].shape for p in params] == [(3, 8), (8, 5)]
    y = learning.mlp(params, jnp.ones((7, 3)))
    assert y.shape == (7, 5)
    np.testing.assert_array_equal(np.asarray(y), 0.0)  # zero last layer, zero biases


def test_head_frames_orthonormal():
    dirs, refs = learning.head_frames(8)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(refs, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(dirs * refs, axis=1), 0.0, atol=1e-12)
    assert np.linalg.norm(dirs.mean(axis=0)) < 0.2  # spread over the sphere


def test_decode_zero_output_places_palm_at_standoff(hand, sdfs):
    """Raw output 0: the palm centre is `standoff` off the surface along the base direction
    (on a sphere: also the normal distance), its outward normal facing the object, joints at
    the open hand."""
    sdf = jax.tree.map(lambda x: x[1], sdfs)
    dirs, refs = learning.head_frames(2)
    open_q = hand_lib.default_open_joints(hand)
    open_logits = params_lib.joint_logits_from(hand, open_q)
    raw = jnp.zeros(NET.raw_size(hand.num_dof))
    p = jax.jit(lambda r, d, e: learning.decode_grasp(hand, sdf, r, d, e, open_logits, NET))(
        raw, jnp.asarray(dirs[0], jnp.float32), jnp.asarray(refs[0], jnp.float32))
    rot = np.asarray(rotations.rot6d_to_mat(p.wrist_rot6d))
    palm = rot @ np.asarray(hand.palm_center_local) + np.asarray(p.wrist_pos)
    d = float(sdf_lib.sdf_value(sdf, jnp.asarray(palm, jnp.float32)))
    np.testing.assert_allclose(d, NET.standoff, atol=2e-3)  # 16^3 grid: trilinear error
    normal = rot @ np.asarray(hand.palm_normal_local)
    np.testing.assert_allclose(normal, -dirs[0], atol=1e-5)
    np.testing.assert_allclose(np.asarray(params_lib.joints(hand, p)), np.asarray(open_q),
                               atol=1e-4)


def test_liu_loss_matches_its_terms(hand, sdfs):
    sdf = jax.tree.map(lambda x: x[0], sdfs)
    net = learning.init_grasp_net(jax.random.key(3), hand.num_dof, NET)

    @jax.jit
    def run(net, sdf):
        p = jax.tree.map(lambda x: x[0], learning.predict(net, hand, sdf, NET))
        hs = losses_lib.hand_state(hand, p)
        gp, _ = liu2020.grasp_point_frames(hand, hs.geom_pos, hs.geom_mat)
        return (learning.liu_terms(hand, sdf, p, LOSS), learning.liu_loss(hand, sdf, p, LOSS),
                sdf_lib.sdf_values(sdf, gp))

    terms, total, d = run(net, sdf)
    expect = (terms["exp_q1"] + LOSS.c_coll * terms["coll"] + LOSS.c_self * terms["self"]
              + LOSS.c_guide * terms["guide"])
    np.testing.assert_allclose(float(total), float(expect), rtol=1e-6)
    np.testing.assert_allclose(float(terms["exp_q1"]), np.exp(-float(terms["q1"])), rtol=1e-6)
    # L_guide in cm^2 equals the grasp points' squared SDF values
    d = np.asarray(d)
    np.testing.assert_allclose(float(terms["guide"]), np.sum((d / 0.01) ** 2), rtol=1e-4)


def test_jit_vmap_grad_finite(net, sdfs, batch_grad):
    loss, grads = batch_grad(net, sdfs)
    assert np.isfinite(float(loss))
    leaves = jax.tree.leaves(grads)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in leaves)
    assert sum(float(jnp.sum(jnp.abs(g))) for g in leaves) > 0.0


def test_one_adam_step_lowers_loss(net, sdfs, batch_grad):
    loss0, grads = batch_grad(net, sdfs)
    state = adam.init(net)
    updates, _ = adam.update(grads, state, lr=1e-3)
    loss1, _ = batch_grad(adam.apply_updates(net, updates), sdfs)
    assert float(loss1) < float(loss0)
