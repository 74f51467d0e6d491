"""Pregrasp, squeeze and the final stage: oracles are MuJoCo C (actuator forces, Jacobians)
and dense resampling of the approach path."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import trimesh

import graspd_jax as gj
from graspd_jax import execution
from graspd_jax import losses as losses_lib
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.optim import adam
from graspd_jax.optim import optimizer as opt

STEPS = 120


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tm = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    path = tmp_path_factory.mktemp("obj") / "sphere.obj"
    tm.export(path)
    hand = gj.load_hand(num_points=384)
    obj = gj.load_object(path, scale=1.0, resolution=32)
    cfg = gj.Config().replace(optim={"steps": STEPS, "chunk": 30},
                              hand={"num_points": 384})
    params = opt.initial_params(hand, obj, key=jax.random.key(1), num_grasps=4, config=cfg)
    state = jax.vmap(adam.init)(params)
    valid = jnp.ones((4,), bool)
    params, _, _ = opt.run_steps(params, state, valid, hand, obj.sdf, cfg)
    grasps = opt.grasps_from_params(hand, obj, params, config=cfg)
    return hand, obj, cfg, params, grasps


def _one(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def test_pregrasp_path_is_clear_when_densely_resampled(setup):
    hand, obj, cfg, params, grasps = setup
    e = cfg.execution
    open_q = execution.open_joints(hand)
    s = jnp.linspace(0.0, 1.0 - e.path_contact_frac, 41)

    @jax.jit
    def check(p):
        """The pregrasp and the deepest hand sample at 41 points of its path (compiled once:
        eager op-by-op dispatch of the same code takes minutes)."""
        pre = execution.pregrasp(hand, obj.sdf, p, cfg, open_q)
        rot, q = params_lib.wrist_matrix(p), params_lib.joints(hand, p)

        def at(si):
            hs = losses_lib.hand_state_at(hand, pre.wrist_pos + si * (p.wrist_pos - pre.wrist_pos),
                                          rot, pre.joints + si * (q - pre.joints))
            return jnp.min(jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x))(hs.points))

        return pre, jnp.min(jax.vmap(at)(s))

    for i in range(len(grasps)):
        pre, worst = check(_one(params, i))
        worst = float(worst)
        if bool(pre.clear):
            # between the 8 checked samples the path may dip a little: well under 1 mm
            assert worst > -1e-3, (i, worst)
            assert float(pre.clearance) >= e.path_clearance
        # the pregrasp itself is never deep inside (the start check of the protocol: 1 cm)
        assert worst > -0.01
        # the grasp outputs carry the same pregrasp (input frame = internal + offset)
        np.testing.assert_allclose(grasps.pregrasp_wrist_pos[i] - obj.mesh.offset,
                                   np.asarray(pre.wrist_pos), atol=1e-5)


def test_squeeze_exerts_planned_forces_in_mujoco(setup):
    """MuJoCo C oracle: at the grasp pose with the squeeze targets as controls, the servos'
    generalized force (qfrc_actuator) equals J^T f of the planned forces, J from mj_jac."""
    hand, obj, cfg, params, grasps = setup
    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    act = execution.actuator_model(hand)
    cpl = execution.coupling(hand)

    @jax.jit
    def forces(p):
        pose = execution.grasp_pose(hand, obj.sdf, p)
        closing = execution.squeeze_deltas(hand, obj.sdf, p, cfg, pose).closing
        closed = losses_lib.hand_state_at(hand, p.wrist_pos, pose.rot,
                                          execution.dof_joints(hand, pose.dofs + closing))
        d_closed = jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x))(closed.points)
        movable = jnp.sum(jnp.abs(pose.normal_jac), axis=-1) > 1e-6  # a finger dof moves it
        return (losses_lib.hand_state(hand, p), execution.planned_forces(p, cfg, pose),
                closing, pose.dist, d_closed, movable)

    qadr = [m.jnt_qposadr[m.joint(n).id] for n in hand.joint_names]
    vadr = [m.jnt_dofadr[m.joint(n).id] for n in hand.joint_names]
    checked = 0
    for i in range(len(grasps)):
        p = _one(params, i)
        hs, f, closing, d_grasp, d_closed, movable = forces(p)
        f, closing = np.asarray(f, np.float64), np.asarray(closing, np.float64)
        if not np.any(f):
            continue
        # the closing motion brings the samples that carry force (the final stage leaves them
        # `final.clearance` off the surface) `press_depth` past it; those on the palm, which no
        # finger dof moves, stay where they are
        loaded = np.any(f != 0, axis=1) & np.asarray(movable)
        assert loaded.any()
        depth = cfg.execution.press_depth
        gap_before = np.mean(np.abs(np.asarray(d_grasp)[loaded] + depth))
        gap_after = np.mean(np.abs(np.asarray(d_closed)[loaded] + depth))
        assert gap_after < 0.5 * gap_before, (gap_before, gap_after)
        # MuJoCo qpos in the internal (object) frame
        d.qpos[:3] = np.asarray(p.wrist_pos)
        d.qpos[3:7] = np.asarray(params_lib.wrist_quat(p))
        d.qpos[qadr] = grasps.joints[i]
        mujoco.mj_forward(m, d)
        # J^T f at the hand samples: each sample's body, point Jacobian
        pts = np.asarray(hs.points, np.float64)
        body = [m.body(hand.link_names[k]).id for k in np.asarray(hand.point_link)]
        tau = np.zeros(m.nv)
        jacp = np.zeros((3, m.nv))
        for k in np.flatnonzero(np.any(f != 0, axis=1)):
            mujoco.mj_jac(m, d, jacp, None, pts[k], body[k])
            tau += jacp.T @ f[k]
        tau_dof = cpl.T @ tau[vadr]
        # servos at the squeeze targets, evaluated where the fingers touch: the grasp + closing
        q_dof = np.linalg.pinv(cpl) @ grasps.joints[i]
        d.qpos[qadr] = np.clip(cpl @ (q_dof + closing), hand.lower, hand.upper)
        mujoco.mj_forward(m, d)
        d.ctrl[:] = 0
        sq = grasps.squeeze_joints[i]
        d2 = mujoco.MjData(m)
        d2.qpos[:] = d.qpos
        d2.qpos[qadr] = sq
        mujoco.mj_forward(m, d2)
        d.ctrl[:] = d2.actuator_length
        mujoco.mj_forward(m, d)
        qfrc_dof = cpl.T @ d.qfrc_actuator[vadr]
        lim = act.force_limit * act.moment
        expect = np.clip(tau_dof, -lim, lim)
        # joints pushed against their limits cannot follow: compare the others
        sq_dof = np.linalg.pinv(cpl) @ sq
        free = (act.kp > 0) & np.isclose(sq_dof - q_dof - closing,
                                         expect / np.maximum(act.kp, 1e-9) / act.moment**2,
                                         atol=1e-4)
        assert free.sum() >= 0.5 * (act.kp > 0).sum()
        np.testing.assert_allclose(qfrc_dof[free], expect[free], atol=2e-3, rtol=2e-2)
        checked += 1
    assert checked >= 1


def test_final_stage_config():
    cfg = gj.Config()
    f = cfg.final_stage()
    assert f.weights.force_match == 0.0
    assert f.weights.penetration == pytest.approx(cfg.weights.penetration
                                                  * cfg.final.penetration_gain)
    assert f.weights.sphere_penetration == pytest.approx(cfg.weights.sphere_penetration
                                                         * cfg.final.sphere_gain)
    assert f.weights.object_edges == pytest.approx(cfg.weights.object_edges
                                                   * cfg.final.edge_gain)
    main_off = cfg.replace(weights={"object_edges": 0.0}).final_stage()
    assert main_off.weights.object_edges == pytest.approx(f.weights.object_edges)  # floored
    off = cfg.replace(weights={"object_edges": 0.0}, final={"edge_gain": 0.0}).final_stage()
    assert off.weights.object_edges == 0.0
    assert f.contact.dilation_start == 0 and f.contact.leak_end == 0 and f.contact.leak_start == 0
    assert f.hand.self_collision_stride == 1
    assert cfg.main_steps + cfg.final_steps == cfg.optim.steps
    liu = gj.Config.liu2020().final_stage()
    assert liu.weights.penetration > 0 and liu.weights.self_collision > 0
    off = cfg.replace(final={"fraction": 0.0})
    assert off.final_steps == 0 and off.main_steps == cfg.optim.steps


def test_final_stage_clears_penetration(setup):
    hand, obj, cfg, params, grasps = setup
    pen = grasps.features["max_penetration_mm"]
    assert np.all(pen < 1.0), pen
    assert np.all(np.isfinite(grasps.score)) and np.all((grasps.score >= 0) & (grasps.score <= 1))


def test_score_orders_by_requirements():
    # surrounding contacts, clean; one-sided contacts (margin 0.3); surrounding but 3 mm deep;
    # surrounding, clean, but the approach runs 3 mm through the object
    feats = dict(escape_margin=np.array([-0.2, 0.3, -0.2, -0.2]),
                 max_penetration_mm=np.array([0.1, 0.1, 3.0, 0.1]),
                 self_penetration_mm=np.zeros(4), pregrasp_clearance_mm=np.array([1, 1, 1, -3.0]),
                 fingertips_in_contact=np.full(4, 4.0), thumb_in_contact=np.ones(4),
                 task=np.full(4, 1e-3))
    s = opt.grasp_score(feats)
    assert s[0] > 0.9 and s[1] < 1e-3 and s[2] < 1e-3 and s[3] < 0.05, s


def test_score_prefers_balanced_contacts_and_a_met_task():
    # the same clean, surrounding grasp; its contacts can balance (residual ~0) or not (0.3,
    # the box grasps with every contact on one face), its task term met (1e-3) or not (0.3)
    feats = dict(escape_margin=np.full(4, -0.2), max_penetration_mm=np.full(4, 0.1),
                 self_penetration_mm=np.zeros(4), pregrasp_clearance_mm=np.ones(4),
                 fingertips_in_contact=np.full(4, 4.0), thumb_in_contact=np.ones(4),
                 balance_residual=np.array([1e-8, 0.3, 1e-8, 0.3]),
                 task=np.array([1e-3, 1e-3, 0.3, 0.3]))
    s = opt.grasp_score(feats)
    without = opt.grasp_score({k: v for k, v in feats.items()
                               if k not in ("balance_residual", "task")})
    assert s[0] > s[1] > s[3] and s[0] > s[2] > s[3], s
    assert s[0] > 0.8 and s[1] < 0.5 * s[0], s
    assert np.all(s <= without) and np.all(s > 0), (s, without)


def test_grasps_take_keeps_new_fields(setup):
    *_, grasps = setup
    sub = grasps.take(np.array([2, 0]))
    np.testing.assert_array_equal(sub.pregrasp_wrist_pos, grasps.pregrasp_wrist_pos[[2, 0]])
    np.testing.assert_array_equal(sub.score, grasps.score[[2, 0]])
    assert set(sub.features) == set(grasps.features)
    assert dataclasses.replace(sub).score is sub.score


def test_best_keeps_the_highest_scores_best_first(setup):
    *_, grasps = setup
    score = np.array([0.2, 0.9, 0.0, 0.9, 0.5])[: len(grasps)]
    g = dataclasses.replace(grasps, score=score)
    best = g.best(3)
    expected = np.argsort(-score, kind="stable")[:3]  # ties keep seed order
    np.testing.assert_array_equal(best.score, score[expected])
    np.testing.assert_array_equal(best.wrist_pos, g.wrist_pos[expected])
    np.testing.assert_array_equal(best.joints, g.joints[expected])
    assert len(g.best(100)) == len(g)


def test_per_grasp_keys_must_match_the_candidates():
    keys = jax.random.split(jax.random.key(0), 4)
    assert opt.grasp_keys(keys, 4) is keys
    assert opt.grasp_keys(jax.random.key(0), 4).shape == (4,)
    with pytest.raises(ValueError, match="got 4 per-grasp keys for 8 grasps"):
        opt.grasp_keys(keys, 8)


def test_normals_pregrasp_backs_every_contact_off_together(setup):
    """`pregrasp_mode = "normals"`: the near-contact samples of the fingers are all backed off
    their surface by about `open_distance` (so on the way back they touch together), where
    the open-pose pregrasp moves them by very different amounts."""
    hand, obj, cfg, params, grasps = setup
    open_q = execution.open_joints(hand)
    finger = np.asarray(hand.finger_of_link)[np.asarray(hand.point_link)] > 0  # 0: palm

    def gaps(mode):
        c = cfg.replace(execution={"pregrasp_mode": mode, "backoff": (0.0,), "open": (1.0,),
                                   "open_distance": 0.01})

        @jax.jit
        def one(p):
            pre = execution.pregrasp(hand, obj.sdf, p, c, open_q)
            rot = params_lib.wrist_matrix(p)
            at = [losses_lib.hand_state_at(hand, p.wrist_pos, rot, q).points
                  for q in (params_lib.joints(hand, p), pre.joints)]
            return [jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x))(x) for x in at]
        return [one(_one(params, i)) for i in range(len(grasps))]

    spread = {}
    for mode in ("normals", "open_pose"):
        moved = []
        for d0, d1 in gaps(mode):
            near = (np.asarray(d0) < execution.CLOSING_BAND_M) & finger
            moved.append(np.asarray(d1 - d0)[near])
        moved = np.concatenate(moved)
        assert moved.size > 10
        spread[mode] = np.percentile(moved, 90) - np.percentile(moved, 10)
        if mode == "normals":
            assert 0.007 < np.median(moved) < 0.013, np.median(moved)
    assert spread["normals"] < 0.5 * spread["open_pose"], spread


def test_opposed_tip_samples_pick_the_thumb_and_the_closest_tips():
    """`execution.close_tips`: the closest sample of the thumb's tip and of the k fingertips
    nearest the object, whatever their distance (numpy oracle on random distances)."""
    hand = gj.load_hand(num_points=256)
    dist = np.random.default_rng(3).uniform(0.0, 0.05, hand.points_local.shape[0])
    mask = np.asarray(execution.opposed_tip_samples(hand, jnp.asarray(dist), 2))
    tips, thumb = execution.fingertip_links(hand)
    link = np.asarray(hand.point_link)
    best = [np.flatnonzero(link == t)[np.argmin(dist[link == t])] for t in tips]
    others = sorted((dist[b], b) for i, b in enumerate(best) if i != thumb)[:2]
    assert set(np.flatnonzero(mask)) == {best[thumb]} | {b for _, b in others}


def _on_sphere(directions, radius=0.05):
    d = np.asarray(directions, np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    return jnp.asarray(radius * d, jnp.float32), jnp.asarray(d, jnp.float32)


@pytest.mark.parametrize("directions, residual", [
    ([[1, 0, 0], [-1, 0, 0]], 0.0),                          # antipodal: an internal grip
    ([[1, 0, 0], [-0.5, 0.866, 0], [-0.5, -0.866, 0]], 0.0),  # three at 120 degrees
    # 90 degrees apart, mu 0.6: each pushes along its cone edge tilted to the other, the net
    # force per unit normal force is |0.5 (mu - 1, mu - 1)| = 0.5 sqrt(2) (1 - mu)
    ([[1, 0, 0], [0, 1, 0]], 0.5 * np.sqrt(2) * 0.4),
])
def test_balanced_forces_known_grips(directions, residual):
    """Analytic cases on a 5 cm sphere, mu 0.6: the residual, the forces' total normal force
    (10 N), every force inside its friction cone."""
    p, n = _on_sphere(directions)
    f, r = execution.balanced_forces(p, n, jnp.ones(len(p), bool), 0.6, 10.0)
    f, n = np.asarray(f, np.float64), np.asarray(n, np.float64)
    fn = -np.sum(f * n, axis=1)
    ft = np.linalg.norm(f + fn[:, None] * n, axis=1)
    assert float(r) == pytest.approx(residual, abs=2e-3)
    assert fn.sum() == pytest.approx(10.0, rel=1e-4)
    assert np.all(fn >= -1e-5) and np.all(ft <= 0.6 * fn + 1e-4)


def test_balanced_forces_match_a_general_solver():
    """40 random contacts on one side of a sphere (plus masked-out ones elsewhere), against
    scipy's SLSQP on the same min-norm problem over the simplex of cone-edge wrenches."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(0)
    d = rng.normal(size=(60, 3))
    d[:40, 0] = np.abs(d[:40, 0]) + 1.5  # the contacts: within ~40 deg of +x, not balanced
    p, n = _on_sphere(d)
    contact = np.arange(60) < 40
    f, r = execution.balanced_forces(p, n, jnp.asarray(contact), 0.6, 1.0)
    assert np.all(np.asarray(f)[~contact] == 0)
    # the same problem in numpy
    p64, n64 = np.asarray(p, np.float64)[contact], np.asarray(n, np.float64)[contact]
    t1, t2 = (np.asarray(t, np.float64) for t in
              jax.vmap(lambda v: jnp.stack(execution.numerics.tangent_basis(v)))(
                  jnp.asarray(n64)).transpose(1, 0, 2))
    ang = 2 * np.pi * np.arange(4) / 4
    edges = -n64[:, None] + 0.6 * (np.cos(ang)[None, :, None] * t1[:, None]
                                   + np.sin(ang)[None, :, None] * t2[:, None])
    radius = np.sqrt(np.mean(np.sum(p64**2, axis=1)))
    w = np.concatenate([edges, np.cross(p64[:, None], edges) / radius], -1).reshape(-1, 6)
    k = len(w)
    res = minimize(lambda x: np.sum((w.T @ x) ** 2), np.full(k, 1 / k), method="SLSQP",
                   jac=lambda x: 2 * w @ (w.T @ x), bounds=[(0, None)] * k,
                   constraints=[{"type": "eq", "fun": lambda x: x.sum() - 1}],
                   options={"maxiter": 500, "ftol": 1e-12})
    exact = np.sqrt(res.fun)
    assert 0.05 < exact < 1.0
    assert float(r) == pytest.approx(exact, abs=0.01)


def test_touching_grasp_closes_the_final_stage_gap(setup):
    """`touching_joints` brings the samples the squeeze closes onto the surface (gap ~0, none
    pressed in; the grasp `execution.touch_grasp` executes)."""
    hand, obj, cfg, params, grasps = setup

    @jax.jit
    def gaps(p):
        pose = execution.grasp_pose(hand, obj.sdf, p)
        f = execution.planned_forces(p, cfg, pose)
        q = execution.touching_joints(hand, obj.sdf, p, cfg, pose)
        hs = losses_lib.hand_state_at(hand, p.wrist_pos, pose.rot, q)
        after = jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x))(hs.points)
        movable = jnp.sum(jnp.abs(pose.normal_jac), axis=-1) > 1e-6
        closed = ((jnp.sum(jnp.abs(f), -1) > 0) | (pose.dist < execution.CLOSING_BAND_M))
        return q, pose.dist, after, closed & movable

    checked = 0
    for i in range(len(grasps)):
        q, before, after, closed = (np.asarray(x, np.float64) for x in gaps(_one(params, i)))
        closed = closed.astype(bool)
        if closed.sum() < 2:
            continue
        assert np.mean(np.abs(after[closed])) < 0.5 * np.mean(np.abs(before[closed]))
        assert np.min(after[closed]) > -2e-3
        checked += 1
    assert checked >= 1
