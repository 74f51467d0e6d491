"""Initial poses: the "narrow" roll and the "compact" approach against a box's analytic widths."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import graspd_jax as gj
from graspd_jax import execution
from graspd_jax import params as params_lib
from graspd_jax.optim import init_poses

EXTENTS = np.array([0.16, 0.12, 0.05])


def _width(v: np.ndarray) -> np.ndarray:
    """(n,) the box's width along unit directions v (n, 3): its support function."""
    return np.abs(v) @ EXTENTS


@pytest.fixture(scope="module")
def starts(tmp_path_factory):
    path = tmp_path_factory.mktemp("obj") / "box.obj"
    trimesh.creation.box(extents=EXTENTS).export(path)
    hand = gj.load_hand(num_points=256)
    obj = gj.load_object(path, scale=1.0, resolution=32)
    open_q = execution.open_joints(hand)
    axis_local = init_poses.opposition_axis(hand, open_q)
    palm_local = jnp.asarray(hand.palm_normal_local)
    keys = jax.random.split(jax.random.key(0), 48)
    out = {}
    for roll in ("random", "narrow"):
        cfg = gj.Config().replace(init={"roll": roll})
        sample = jax.jit(jax.vmap(
            lambda k, c=cfg: init_poses.sample_initial(hand, obj.sdf, k, c, 1, open_q)))
        rot = np.asarray(jax.vmap(params_lib.wrist_matrix)(sample(keys)), np.float64)
        out[roll] = (rot @ np.asarray(axis_local, np.float64),
                     rot @ np.asarray(palm_local, np.float64))
    return out, gj.Config().init


def test_opposition_axis_is_a_unit_vector_in_the_palm_plane():
    hand = gj.load_hand(num_points=256)
    # jitted, as inside the initial poses (op by op it takes ~5x as long on 2 cores)
    axis = np.asarray(jax.jit(init_poses.opposition_axis)(hand, execution.open_joints(hand)))
    assert np.linalg.norm(axis) == pytest.approx(1.0, abs=1e-5)
    assert abs(axis @ np.asarray(hand.palm_normal_local)) < 1e-5


def test_narrow_roll_spans_the_narrowest_width_across_the_approach(starts):
    """Oracle: the box's width along v is |v| . extents. With the "narrow" roll the thumb-
    fingers axis lies in the palm plane (perpendicular to the approach) and spans a width
    within roll_width_jitter (+ 1.5 cm for the 24 candidate rolls' spacing) of the narrowest
    width across the approach (180 directions); with a random roll it is far wider."""
    out, init = starts
    axis, palm = out["narrow"]
    assert np.all(np.abs(np.sum(axis * palm, axis=1)) < 1e-4)
    ang = np.linspace(0.0, np.pi, 180, endpoint=False)
    excess = []
    for a, n in zip(axis, palm):
        e1 = np.cross(n, [0.3, 0.5, 0.8])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        across = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
        excess.append(_width(a[None])[0] - _width(across).min())
    assert max(excess) < init.roll_width_jitter + 0.015, max(excess)
    rand_axis, _ = out["random"]
    assert np.mean(_width(axis)) < np.mean(_width(rand_axis)) - 0.02


def _cross_widths(u: np.ndarray) -> float:
    """The box's narrowest plus widest width across unit u (3,), analytic (180 directions)."""
    e1 = np.cross(u, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    ang = np.linspace(0.0, np.pi, 180, endpoint=False)
    w = _width(np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    return float(w.min() + w.max())


def test_compact_approach_faces_the_ends_of_a_box(tmp_path):
    """Oracle: the analytic widths of a 16 x 12 x 5 cm box. Across x (the 12 x 5 end) they
    sum to 0.05 + 0.13 m, across z (the broad 16 x 12 face) to 0.12 + 0.20 m. "compact" draws
    directions whose widths are smaller on average than uniform ones, mostly near x; the
    default stays uniform."""
    path = tmp_path / "box.obj"
    trimesh.creation.box(extents=EXTENTS).export(path)
    obj = gj.load_object(path, scale=1.0, resolution=32)
    keys = jax.random.split(jax.random.key(1), 200)
    draws = {}
    for mode in ("uniform", "compact"):
        cfg = gj.Config().replace(init={"approach": mode})
        u = jax.jit(jax.vmap(lambda k, c=cfg: init_poses.approach_direction(obj.sdf, k, c)))
        draws[mode] = np.asarray(u(keys), np.float64)
    assert gj.Config().init.approach == "uniform"
    np.testing.assert_allclose(np.linalg.norm(draws["compact"], axis=1), 1.0, atol=1e-5)
    w = {m: np.mean([_cross_widths(u) for u in d]) for m, d in draws.items()}
    assert w["compact"] < w["uniform"] - 0.03, w
    along_x = np.mean(np.argmax(np.abs(draws["compact"]), axis=1) == 0)
    assert along_x > 0.6, along_x
    assert np.mean(np.argmax(np.abs(draws["uniform"]), axis=1) == 0) < 0.5
