"""The `object_edges` term: an object's sharp edge pressed into a flat hand geom between the
hand's surface samples, against the analytic depth the edge was placed at."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import graspd_jax as gj
from graspd_jax import execution, losses, rotations
from graspd_jax import hand as hand_lib
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import LossWeights
from graspd_jax.optim import init_poses

DEPTH = 0.003  # the ridge's depth inside the palm's front box, m
HALF_ANGLE = np.deg2rad(30.0)  # the wedge's half opening at the ridge
RIDGE_HALF = 0.02  # half length of the ridge, m


def _wedge(ridge_x: float, half_y: float) -> np.ndarray:
    """(6, 3) vertices, box-local: a triangular prism whose ridge runs along z at
    (ridge_x, -half_y + DEPTH), opening towards -y (out of the palm's front face)."""
    h = 0.03
    y0, y1 = -half_y + DEPTH, -half_y + DEPTH - h
    w = h * np.tan(HALF_ANGLE)
    tri = [(ridge_x, y0), (ridge_x - w, y1), (ridge_x + w, y1)]
    return np.array([(x, y, z) for z in (-RIDGE_HALF, RIDGE_HALF) for x, y in tri])


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    hand = gj.load_hand()
    open_q = execution.open_joints(hand)
    q = hand_lib.qpos_from(jnp.zeros(3), jnp.array([1.0, 0.0, 0.0, 0.0]), open_q)
    xpos, xmat = (np.asarray(a, np.float64) for a in hand_lib.geom_poses(hand, q))
    palm = hand.link_names.index("rh_palm")
    boxes = [g for g in range(len(hand.geom_link)) if int(hand.geom_link[g]) == palm
             and np.allclose(np.asarray(hand.geom_size[g]), [0.018, 0.0085, 0.049], atol=1e-6)]
    assert len(boxes) == 1  # rh_palm_front
    g = boxes[0]
    size, c, r = np.asarray(hand.geom_size[g], np.float64), xpos[g], xmat[g].reshape(3, 3)
    # the ridge where the palm's samples on the front face are farthest from it
    pts = np.asarray(hand_lib.surface_points(hand, q)[0], np.float64)
    local = (pts - c) @ r
    face = (np.abs(local[:, 1] + size[1]) < 1e-4) & (np.abs(local[:, 2]) < RIDGE_HALF)
    xs = np.linspace(-size[0] + 0.004, size[0] - 0.004, 200)
    ridge_x = xs[np.argmax([np.min(np.abs(local[face, 0] - x)) for x in xs])]
    world = _wedge(ridge_x, size[1]) @ r.T + c
    path = tmp_path_factory.mktemp("edges") / "wedge.obj"
    trimesh.Trimesh(world, process=True).convex_hull.export(path)
    obj = gj.load_object(path, scale=1.0, resolution=32)
    wrist = -np.asarray(obj.mesh.offset)  # the hand's frame in the object's internal frame
    params = params_lib.GraspParams(
        wrist_pos=jnp.asarray(wrist, jnp.float32),
        wrist_rot6d=rotations.mat_to_rot6d(jnp.eye(3)),
        joint_logits=params_lib.joint_logits_from(hand, open_q),
        force_normal=jnp.full((1, hand.points_local.shape[0]), init_poses.INITIAL_FORCE_LOGIT),
        force_tangent=jnp.zeros((1, hand.points_local.shape[0], 2)))
    return hand, obj, params


def test_an_edge_between_the_samples_is_seen_at_its_depth(scene):
    """The ridge lies DEPTH inside the palm's front box: the object's edge samples reach
    -DEPTH in the hand (within 0.05 mm), while no hand sample is deeper than half of it
    in the object; the term equals its brute-force sum over every edge sample."""
    hand, obj, params = scene
    q = params_lib.qpos(hand, params)

    @jax.jit  # one program: op by op these take several times as long on 2 cores
    def readings(q):
        xpos, xmat = hand_lib.geom_poses(hand, q)
        pts = hand_lib.surface_points(hand, q)[0]
        return (hand_lib.hand_sdf(hand, xpos, xmat, obj.sdf.edges),
                jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x))(pts))

    d_edges, d_hand = map(np.asarray, readings(q))
    assert abs(d_edges.min() + DEPTH) < 5e-5, d_edges.min()
    assert d_hand.min() > -DEPTH / 2, d_hand.min()

    zero = {f.name: 0.0 for f in dataclasses.fields(LossWeights)}
    cfg = gj.Config().replace(weights={**zero, "object_edges": 0.3})  # this term alone
    sched = losses.schedule(jnp.asarray(cfg.optim.steps - 1), cfg)

    @jax.jit
    def term(p):
        return losses.grasp_terms(p, hand, obj.sdf, sched, cfg)["object_edges"]

    brute = np.sum(np.maximum(0.0, -d_edges / 1e-3) ** 2)
    assert brute > 9.0 * 0.9  # at least one sample at the full 3 mm
    assert float(term(params)) == pytest.approx(brute, rel=1e-4)
    g = np.asarray(jax.jit(jax.grad(term))(params).wrist_pos)
    assert np.all(np.isfinite(g)) and np.linalg.norm(g) > 0


def test_the_term_is_off_at_weight_zero_and_on_in_both_presets(scene):
    hand, obj, params = scene
    from graspd_jax.objectives import registry

    for cfg in (gj.Config(), gj.Config.liu2020()):
        assert "object_edges" in [t.name for t in registry.active(cfg, hand)]
    liu_off = gj.Config.liu2020().replace(weights={"object_edges": 0.0})
    for cfg in (gj.Config().replace(weights={"object_edges": 0.0}), liu_off):
        assert "object_edges" not in [t.name for t in registry.active(cfg, hand)]
    assert liu_off.final_stage().weights.object_edges > 0  # the final stage's
