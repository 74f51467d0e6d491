"""MJX rollouts against MuJoCo C (the reference) on the test cage of ``test_simulate``: the
cage missing its +y wall around a sphere, one model for three grasps: a firm squeeze holds in
all six directions, no squeeze lets the sphere leave through +y only, a hand in mid-air fails
every pull. Same outcomes, per-direction displacement within DISP_TOL_CM. The short schedule
of ``test_simulate.QUICK`` (10 x 2 + 10 x 5 closing steps, 2 checks of 50 steps): MJX's
compilation on a CPU (~100 s on 2 cores) dominates, hence the slow marker on the rollout test;
the model conversion is checked without compiling a step."""

import dataclasses

import mujoco
import numpy as np
import pytest
import trimesh
from mujoco import mjx
from test_simulate import QUICK, _joints, _run, world  # noqa: F401  (world: the fixture)

from graspd_jax.evaluate import EvalConfig
from graspd_jax.evaluate import simulate as S

MJX = dataclasses.replace(QUICK, simulator="mjx")
DISP_TOL_CM = 0.05
"""Measured: at most 0.02 cm apart (float32 MJX, 64-vertex hull, no noslip)."""
ROT_TOL_DEG = 3.0
"""Measured: at most 1.4 degrees apart (a sphere rolling in the open cage)."""


def test_mjx_variant_keeps_the_layout_and_replaces_unsupported_geometry(tmp_path):
    xml = """
<mujoco><worldbody><body name="root"><freejoint/>
  <geom type="cylinder" size="0.01 0.02" pos="0.05 0 0" quat="1 0 1 0"/>
  <geom type="box" size="0.01 0.01 0.01"/>
  <body name="tipdistal"><joint name="j" type="slide"/><geom type="sphere" size="0.01"/></body>
</body></worldbody><actuator><position joint="j" kp="1"/></actuator></mujoco>"""
    path = tmp_path / "hand.xml"
    path.write_text(xml)
    sphere = np.random.default_rng(0).normal(size=(400, 3))
    sphere = 0.03 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
    hull = trimesh.Trimesh(sphere).convex_hull
    cfg = dataclasses.replace(MJX, mjx_hull_vertices=32, mjx_cylinder_sides=12)
    scene = S.build_scene(str(path), ("j",), [np.asarray(hull.vertices)], hull.vertices,
                          hull.faces, True, cfg)
    c, x = scene.model, scene.mjx_model
    assert x is not None and S.build_scene(str(path), ("j",), [np.asarray(hull.vertices)],
                                           hull.vertices, hull.faces, True,
                                           QUICK).mjx_model is None
    for f in ("nq", "nv", "nu", "nbody", "nmocap", "neq"):
        assert getattr(c, f) == getattr(x, f), f
    assert np.array_equal(c.body_mass, x.body_mass) and np.allclose(c.body_inertia,
                                                                    x.body_inertia)
    assert c.opt.noslip_iterations == 2 and x.opt.noslip_iterations == 0
    cyl = np.flatnonzero(x.geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER)
    assert len(cyl) == 1 and x.geom_contype[cyl[0]] == 0 and x.geom_conaffinity[cyl[0]] == 0
    prism = x.geom(x.geom(int(cyl[0])).name + "_mjx").id
    assert x.geom_type[prism] == mujoco.mjtGeom.mjGEOM_MESH and x.geom_contype[prism] == 1
    # the prism lies where the cylinder is (x = 5 cm, axis along the root's x)
    d = mujoco.MjData(x)
    mujoco.mj_forward(x, d)
    assert np.allclose(d.geom_xpos[prism], d.geom_xpos[cyl[0]], atol=1e-9)
    hull_verts = [x.mesh_graph[x.mesh_graphadr[i]] for i in range(x.nmesh)]
    assert max(hull_verts) <= 32 and 24 in hull_verts  # the 12-sided prism: 24 vertices
    mjx.put_model(x)  # every collision pair is one MJX implements
    with pytest.raises(NotImplementedError):
        mjx.put_model(c)  # the reference model has a cylinder-mesh pair


def test_pull_grasps_per_call_fills_a_gpu_and_caps_at_six_rollouts_a_grasp():
    from graspd_jax.evaluate.simulate_mjx import pull_grasps_per_call as per_call

    assert per_call(104, None, gpu=True) == 104  # 624 rollouts: every pull in one call
    assert per_call(104, None, gpu=False) == 18  # 108 rollouts: ~the grasp count
    assert per_call(104, 50, gpu=True) == 9  # 50 -> 54 rollouts
    assert per_call(104, 10_000, gpu=False) == 104  # never more than six a grasp
    assert per_call(1, None, gpu=False) == 1


@pytest.fixture(scope="module")
def outcomes(world):  # noqa: F811
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    squ = _joints(3, lx=0.01)  # 0: a firm squeeze (the lid pinches the sphere on the +x wall)
    squ[1] = 0.0  # 1: no squeeze: the sphere floats in the cage, leaves through the open +y
    # 2: the hand 87 cm from the object: nothing holds it
    return {sim: _run(world.scene("open", cfg), pos, config=cfg, squ=squ)
            for sim, cfg in (("mujoco", QUICK),
                             ("mjx", dataclasses.replace(MJX, verify_fraction=0.5)))}


@pytest.mark.slow
def test_mjx_rollouts_agree_with_mujoco_c(outcomes):
    c, x = outcomes["mujoco"], outcomes["mjx"]
    assert c.held.tolist() == [[True] * 6, [True, True, False, True, True, True], [False] * 6]
    assert np.array_equal(x.held, c.held) and np.array_equal(x.success, c.success)
    assert x.success.tolist() == [True, False, False]
    assert np.allclose(x.displacement_cm, c.displacement_cm, atol=DISP_TOL_CM)
    assert np.allclose(x.rotation_deg, c.rotation_deg, atol=ROT_TOL_DEG)
    for f in ("start_fail", "pregrasp_penetration_mm", "penetration_mm",
              "self_penetration_mm", "fingertips_in_contact"):
        assert np.array_equal(getattr(x, f), getattr(c, f)), f
    assert c.fingertips_in_contact.tolist() == [1, 0, 0]
    v = x.verification  # 2 of the 3 grasps re-simulated in MuJoCo C
    assert v["grasps"] == 2 and len(v["indices"]) == 2 and v["success_agreement"] == 1.0
    assert v["disagree"] == [] and v["direction_agreement"] == 1.0
    assert max(d for d in v["displacement_diff_cm_max"]) < DISP_TOL_CM
    assert c.verification is None


def test_simulator_choices():
    assert EvalConfig().simulator == "mujoco" and EvalConfig().simulator_used == "mujoco"
    assert EvalConfig(simulator="mjx").simulator_used == "mjx"
    assert EvalConfig(simulator="auto").simulator_used in ("mujoco", "mjx")
    with pytest.raises(ValueError, match="simulator"):
        EvalConfig(simulator="warp")


def test_agreement_and_run_totals(monkeypatch, tmp_path):
    from types import SimpleNamespace

    from graspd_jax import sweep

    def result(success, disp):
        n = len(success)
        held = np.repeat(np.asarray(success)[:, None], 6, axis=1)
        z = np.zeros(n)
        return S.SimResult(displacement_cm=np.asarray(disp, float), rotation_deg=np.zeros((n, 6)),
                           held=held, success=np.asarray(success), start_fail=z.astype(bool),
                           pregrasp_penetration_mm=z, penetration_mm=z, self_penetration_mm=z,
                           fingertips_in_contact=z.astype(int))

    d = np.full((3, 6), 0.5)
    a = S.agreement(result([True, False, True], d + 0.1), result([True, True, True], d))
    assert (a["grasps"], a["success_agree"], a["both_success"], a["reference_only"],
            a["test_only"], a["both_fail"]) == (3, 2, 2, 1, 0, 0)
    assert a["disagree"] == [1] and a["direction_agreement"] == pytest.approx(2 / 3)
    assert a["displacement_diff_cm_max"] == pytest.approx([0.1] * 6)
    assert a["kappa"] == pytest.approx(0.0)  # 2/3 agree = chance (the reference holds all)
    assert S.cohen_kappa([1, 1, 0, 0], [1, 0, 0, 0]) == pytest.approx(0.5)
    assert S.cohen_kappa([1, 1], [1, 1]) is None
    fake = [SimpleNamespace(object_id="mug", thresholds={"sim_verification": {
                **a, "indices": [0, 4, 7]}}),
            SimpleNamespace(object_id="box", thresholds={})]
    monkeypatch.setattr(sweep.results_lib, "iter_results", lambda *args: iter(fake))
    t = sweep.verification_totals(tmp_path)
    assert t["grasps"] == 3 and t["objects"] == 1 and t["disagree"] == [["mug", 4]]
    assert t["success_agreement"] == pytest.approx(2 / 3)


def test_cull_hand_pairs_drops_only_pairs_that_never_touch():
    """The Shadow Hand closing in mid-air: every hand–hand body pair the cull excludes is
    farther apart than the margin at every sampled configuration (``mj_geomDistance``, an
    independent distance), the culled model's MuJoCo C rollouts equal the full model's state
    for state (the excluded pairs never touch), and MJX gets far fewer contact slots."""
    import graspd_jax as gj
    from graspd_jax.config import Config

    hand = gj.load_hand(**gj.hand.hand_kwargs(Config().hand))
    ball = trimesh.creation.icosphere(2, radius=0.03)
    scene = S.build_scene(hand.path, hand.joint_names, [np.asarray(ball.vertices)],
                          ball.vertices, ball.faces, True, MJX)
    m = scene.mjx_model
    lo, hi = np.array([m.jnt_range[m.joint(n).id] for n in hand.joint_names]).T
    rng = np.random.default_rng(0)
    pre = np.clip(np.zeros((3, len(lo))), lo, hi)
    gra = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(3, len(lo)))
    squ = np.clip(gra + 0.15, lo, hi)
    sets = S.path_joint_sets(pre, gra, squ)
    margin = 0.01
    culled = S.cull_hand_pairs(scene, sets, margin)
    near = S.near_hand_pairs(scene, m, sets, margin)
    hand_bodies = [b for b in range(m.nbody) if scene.hand_body[b]]
    geoms = {b: [g for g in range(m.ngeom) if m.geom_bodyid[g] == b
                 and (m.geom_contype[g] or m.geom_conaffinity[g])] for b in hand_bodies}
    d = mujoco.MjData(m)
    w, parent = m.body_weldid, m.body_parentid
    own = {tuple(sorted((int(e >> 16), int(e & 0xFFFF)))) for e in m.exclude_signature}

    def collides(a, b):  # MuJoCo's own filters: same weld, parent-child, <exclude>
        return not (w[a] == w[b] or w[a] == w[w[parent[b]]] or w[b] == w[w[parent[a]]]
                    or (a, b) in own)

    excluded = [(a, b) for i, a in enumerate(hand_bodies) for b in hand_bodies[i + 1:]
                if (a, b) not in near and collides(a, b)]
    assert 0 < len(near) < len(excluded)
    for q in np.concatenate(sets)[::3]:
        mujoco.mj_resetData(m, d)
        d.qpos[scene.hand_qposadr] = q
        mujoco.mj_kinematics(m, d)
        for a, b in excluded:
            for g1 in geoms[a]:
                for g2 in geoms[b]:
                    if (m.geom_contype[g1] & m.geom_conaffinity[g2]) or (
                            m.geom_contype[g2] & m.geom_conaffinity[g1]):
                        assert mujoco.mj_geomDistance(m, d, g1, g2, margin, None) >= margin

    # closing from pre through gra to squ (targets ramped), full model and culled: same states
    data = mujoco.MjData(m)
    u = [S.controls(dataclasses.replace(scene, model=m), data, q) for q in (pre, gra, squ)]
    ramp = np.linspace(0.0, 1.0, 150)[None, :, None]
    ctrl = np.concatenate([u[0][:, None] + ramp * (u[1] - u[0])[:, None],
                           u[1][:, None] + ramp * (u[2] - u[1])[:, None]], axis=1)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init = np.empty((3, mujoco.mj_stateSize(m, spec)))
    for i in range(3):
        mujoco.mj_resetData(m, data)
        data.qpos[scene.hand_qposadr] = pre[i]
        mujoco.mj_forward(m, data)
        mujoco.mj_getState(m, data, init[i], spec)
    from mujoco import rollout

    full, _ = rollout.rollout(m, mujoco.MjData(m), init, ctrl)
    cut, _ = rollout.rollout(culled, mujoco.MjData(culled), init, ctrl)
    joints = 1 + scene.hand_qposadr  # the state: time, then qpos
    moved = np.abs(full[:, -1, joints] - full[:, 0, joints]).max(axis=1)
    assert np.all(moved > 0.3), moved  # the fingers did close
    np.testing.assert_allclose(cut, full, atol=1e-9)
    no_self = S.cull_hand_pairs(scene, [], 0.0)  # mjx_hand_hand=False: no hand-hand pair
    assert S.near_hand_pairs(scene, no_self, sets, margin) == set()
    slots = [mjx.make_data(mjx.put_model(x))._impl.contact.dist.shape[0]
             for x in (m, culled, no_self)]
    assert slots[2] < slots[1] < slots[0] / 2, slots
