"""Planner mode (Liu et al. 2020 preset) through the batched optimiser: exp(-Q1) falls, the
loss falls, and each term is switchable by weight (mixing with the Grasp'D terms)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from graspd_jax import Config, load_hand, load_object
from graspd_jax import losses as losses_lib
from graspd_jax.optim import optimizer as opt

CONFIG = Config.liu2020().replace(
    hand={"num_points": 256},
    object={"resolution": 32, "num_surface": 128},
    optim={"steps": 80, "chunk": 40},
)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    path = tmp_path_factory.mktemp("planner") / "sphere.obj"
    trimesh.creation.icosphere(subdivisions=3, radius=0.035).export(path)
    hand = load_hand(num_points=256)
    obj = load_object(path, resolution=32, cache_dir=tmp_path_factory.mktemp("cache"))
    return hand, obj


def _terms(hand, obj, params, config):
    sched = losses_lib.schedule(jnp.asarray(config.optim.steps - 1), config)
    f = jax.jit(jax.vmap(lambda p: losses_lib.grasp_terms(p, hand, obj.sdf, sched, config)))
    return f(params)


@pytest.mark.slow  # ~100 s on 2 cores: run with -m slow
def test_liu_preset_improves_q1(setup):
    hand, obj = setup
    key = jax.random.key(0)
    p0 = opt.initial_params(hand, obj, key=key, num_grasps=3, config=CONFIG)
    t0 = _terms(hand, obj, p0, CONFIG)
    assert set(t0) == {"q1", "coll", "self_liu", "guide", "object_in_hand", "object_edges"}
    g = opt.optimize(hand, obj, key=key, num_grasps=3, config=CONFIG)
    assert np.all(g.valid)
    # exp(-Q1) falls (Q1 rises) and the total loss falls for every grasp.
    assert np.all(g.terms["q1"] < np.asarray(t0["q1"]) - 1e-3), (g.terms["q1"], t0["q1"])
    loss0 = np.asarray(losses_lib.total_loss(t0, CONFIG))
    assert np.all(g.loss < loss0), (g.loss, loss0)


def test_terms_switch_by_weight(setup):
    hand, obj = setup
    mixed = Config().replace(weights={"q1": 1.0, "guide": 0.0, "self_collision": 0.0})
    p0 = opt.initial_params(hand, obj, key=jax.random.key(1), num_grasps=2, config=mixed)
    terms = _terms(hand, obj, p0, mixed)
    assert "q1" in terms and "task" in terms and "force_match" in terms
    assert "guide" not in terms and "self_collision" not in terms
    assert all(np.all(np.isfinite(np.asarray(v))) for v in terms.values())
