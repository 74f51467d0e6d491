"""The block-assembled elliptic-cone Newton Hessian against MJX's own (float64): the same
M⁻¹ grad for arbitrary cone blocks and active sets, and the same step on a scene with
contacts of condim 3, 4 and 6 sliding under a push."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx
from mujoco.mjx._src import solver

from graspd_jax.evaluate import mjx_solver

XML = """
<mujoco><option cone="elliptic" solver="Newton" timestep="0.004"/>
<worldbody><geom type="plane" size="1 1 0.1"/>
  <body name="box" pos="0 0 0.0295"><freejoint/>
    <geom type="box" size="0.05 0.04 0.03" condim="4" friction="0.6 0.02 0.0001"/></body>
  <body name="ball" pos="0.3 0 0.0395"><freejoint/>
    <geom type="sphere" size="0.04" condim="6" friction="0.6 0.02 0.001"/></body>
  <body name="pill" pos="-0.3 0 0.0195" euler="0 90 0"><freejoint/>
    <geom type="capsule" size="0.02 0.05" condim="3"/></body>
</worldbody></mujoco>"""


@pytest.fixture(scope="module")
def scene():
    with jax.enable_x64(True):
        m = mujoco.MjModel.from_xml_string(XML)
        mx = mjx.put_model(m)
        d = mjx.make_data(mx)
        push = np.zeros((m.nbody, 6))
        push[1:, 0] = 1.5 * 0.6 * 9.81 * m.body_mass[1:]  # past friction: the box slides
        d = d.replace(xfrc_applied=jnp.asarray(push))
        step = jax.jit(mjx.step)
        for _ in range(10):
            d = step(mx, d)
        yield m, mx, d, step


def test_cone_blocks_cover_every_cone_row_once(scene):
    _, _, d, _ = scene
    c = d._impl.contact
    blocks = mjx_solver.cone_blocks(c.dim, c.efc_address)
    assert sorted(rows.shape[1] for _, rows in blocks) == [3, 4, 6]
    rows = np.concatenate([r.ravel() for _, r in blocks])
    assert len(np.unique(rows)) == len(rows) == int(np.sum(c.dim[c.dim > 1]))


def test_block_hessian_equals_mjx_for_random_cone_blocks(scene):
    _, mx, d, _ = scene
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):  # compiled: MJX op by op in float64 took ~9 min on 2 cores
        d = jax.jit(mjx.forward)(mx, d)
        ctx = jax.jit(lambda d: solver.Context.create(mx, d, grad=False))(d)
        a = rng.normal(size=ctx.h.shape)
        ctx = ctx.replace(h=jnp.asarray(a @ np.swapaxes(a, 1, 2)),  # symmetric PSD blocks
                          active=jnp.asarray(rng.random(ctx.active.shape) < 0.5, float),
                          Ma=jnp.asarray(rng.normal(size=ctx.Ma.shape)))  # grad away from 0
        ours = jax.jit(lambda d, c: mjx_solver.update_gradient(mx, d, c))(d, ctx)
        ref = jax.jit(lambda d, c: mjx_solver._ORIGINAL(mx, d, c))(d, ctx)
    assert np.abs(np.asarray(ref.Mgrad)).max() > 1e-3
    np.testing.assert_allclose(ours.grad, ref.grad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours.Mgrad, ref.Mgrad, rtol=1e-9, atol=1e-12)


def test_patched_step_equals_mjx_step(scene):
    _, mx, d, step = scene
    with jax.enable_x64(True):  # both compiled (the patch acts when the step is traced)
        ref = step(mx, d)
        with mjx_solver.patched():
            assert solver._update_gradient is mjx_solver.update_gradient
            ours = jax.jit(lambda mx, d: mjx.step(mx, d))(mx, d)
    assert solver._update_gradient is mjx_solver._ORIGINAL
    assert np.abs(np.asarray(ref._impl.efc_force)).max() > 1.0  # contacts carry load
    np.testing.assert_allclose(ours.qacc, ref.qacc, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(ours._impl.efc_force, ref._impl.efc_force, rtol=1e-8,
                               atol=1e-8)
