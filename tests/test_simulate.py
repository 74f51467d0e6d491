"""MuJoCo rollouts under the field's protocol: the compiled model carries the protocol's
parameters, free drift under the pull matches the closed form at the first 0.2 s check, a cage
of hand geoms holds a sphere (and a cage missing one wall fails in that direction only), the
wrist approaches from the pregrasp pose, the start check, MuJoCo penetration and
self-penetration depths against sphere–sphere closed forms, fingertip contacts, generic
(tendon) actuators, determinism and backend agreement, CoACD parts for non-convex objects; the
closing alone (``closing``) against an ``mj_step`` loop."""

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
import trimesh

from graspd_jax.evaluate import EvalConfig, decompose
from graspd_jax.evaluate import simulate as S
from graspd_jax.objects import load_mesh

R = 0.02  # sphere radius, m
CLEAR = 0.001  # cage clearance, m
WALL = 0.003  # wall half thickness
D = R + CLEAR + WALL  # wall centre distance from the cage centre
HALF = R + CLEAR + 2 * WALL  # wall half extent
JOINTS = ("lx", "lz", "f1", "f2")
LID_UP = 0.06  # lz that lifts the lid (the -x wall) clear of the sphere
PRESS = 0.003  # lx squeeze target: 2 mm of clearance, then pressing 1 mm deeper
QUICK = EvalConfig(grasp_time_s=0.08, squeeze_time_s=0.2, force_time_s=0.4, num_workers=2)
"""Shorter phases (10 waypoints x 2 steps, 10 x 5, 2 checks) for tests of other things."""
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _cage_xml(missing: str | None = None) -> str:
    """A 'hand': five walls on the free root around a sphere of radius R (clearance CLEAR);
    the -x wall is the fingertip body ``liddistal`` on two slides (``lz`` lifts it, ``lx``
    presses the sphere onto the +x wall); a two-hinge finger far from the sphere driven by a
    joint actuator and a coupling tendon actuator (f1 + f2). ``missing``: a wall left out."""
    walls = []
    for axis, name in enumerate("xyz"):
        for sign, s in ((1, "+"), (-1, "-")):
            if (axis == 0 and sign < 0) or missing == f"{s}{name}":
                continue
            pos = [0.0, 0.0, 0.0]
            pos[axis] = sign * D
            size = [HALF, HALF, HALF]
            size[axis] = WALL
            walls.append(f'<geom type="box" pos="{pos[0]} {pos[1]} {pos[2]}" '
                         f'size="{size[0]} {size[1]} {size[2]}"/>')
    return f"""
<mujoco>
  <option impratio="7"/>
  <default><geom contype="2" conaffinity="1" friction="1 0.005 0.0001"/></default>
  <worldbody>
    <body name="root">
      <freejoint name="root_free"/>
      {''.join(walls)}
      <body name="liddistal">
        <joint name="lz" type="slide" axis="0 0 1" range="-0.01 0.1" damping="0.5"/>
        <joint name="lx" type="slide" axis="1 0 0" range="-0.01 0.01" damping="2"/>
        <geom type="box" pos="{-D} 0 0" size="{WALL} {HALF} {HALF}"/>
      </body>
      <body name="finger" pos="0 0 {D + 0.02}">
        <joint name="f1" type="hinge" axis="1 0 0" range="-0.5 0.5" armature="0.001"
               damping="0.05"/>
        <geom type="capsule" size="0.003 0.005" pos="0 0 0.01"/>
        <body name="fingerdistal" pos="0 0 0.02">
          <joint name="f2" type="hinge" axis="1 0 0" range="-0.5 0.5" armature="0.001"
                 damping="0.05"/>
          <geom type="capsule" size="0.003 0.005" pos="0 0 0.01"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="f12"><joint joint="f1" coef="1"/><joint joint="f2" coef="1"/></fixed>
  </tendon>
  <actuator>
    <position name="a_lz" joint="lz" kp="20" forcerange="-5 5"/>
    <position name="a_lx" joint="lx" kp="200" forcerange="-2 2"/>
    <position name="a_f1" joint="f1" kp="3" forcerange="-2 2"/>
    <position name="a_f12" tendon="f12" kp="3" forcerange="-2 2"/>
  </actuator>
</mujoco>"""


def _self_xml() -> str:
    """Two sibling spheres of radius 1 cm on slides along x (centres at -2 cm + sa and
    2 cm + sb): hand-hand pairs collide (default collision bits)."""
    return """
<mujoco>
  <worldbody>
    <body name="root">
      <freejoint/>
      <geom type="box" size="0.005 0.005 0.005" contype="0" conaffinity="0"/>
      <body name="adistal" pos="-0.02 0 0">
        <joint name="sa" type="slide" axis="1 0 0" damping="1"/>
        <geom type="sphere" size="0.01"/>
      </body>
      <body name="bdistal" pos="0.02 0 0">
        <joint name="sb" type="slide" axis="1 0 0" damping="1"/>
        <geom type="sphere" size="0.01"/>
      </body>
    </body>
  </worldbody>
  <actuator><position joint="sa" kp="1"/><position joint="sb" kp="1"/></actuator>
</mujoco>"""


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=R)
    parts = [np.asarray(sphere.vertices)]
    paths = {}
    for name, xml in (("cage", _cage_xml()), ("open", _cage_xml(missing="+y")),
                      ("self", _self_xml())):
        paths[name] = tmp / f"{name}.xml"
        paths[name].write_text(xml)

    def scene(name, config, joints=JOINTS):
        return S.build_scene(str(paths[name]), joints, parts, sphere.vertices, sphere.faces,
                             True, config)

    return SimpleNamespace(scene=scene, paths=paths, sphere=sphere,
                           cage=scene("cage", QUICK), open=scene("open", QUICK))


def _joints(n, **values):
    q = np.zeros((n, len(JOINTS)))
    for k, v in values.items():
        q[:, JOINTS.index(k)] = v
    return q


def _run(scene, pos, config=QUICK, pre=None, gra=None, squ=None, **kw):
    pos = np.atleast_2d(np.asarray(pos, float))
    n = len(pos)
    pre = _joints(n) if pre is None else pre
    gra = _joints(n) if gra is None else gra
    squ = _joints(n, lx=PRESS) if squ is None else squ
    return S.simulate(scene, pos, np.tile(IDENTITY, (n, 1)), pre, gra, squ, config=config, **kw)


def _free_drift_cm(config, steps):
    """Object displacement after ``steps`` steps of constant force from rest, as MuJoCo
    integrates it (v += a dt, then x += v dt): x_N = a dt^2 N (N + 1) / 2."""
    a, dt = config.force / config.object_mass_kg, config.timestep_s
    return 0.5 * a * dt * dt * steps * (steps + 1) * 100.0


def test_compiled_model_has_the_protocol_parameters(world):
    cfg = EvalConfig()
    assert cfg.protocol == "dexgraspbench" and cfg.force == 1.0
    m = world.scene("cage", cfg).model
    assert m.opt.timestep == 0.004
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.noslip_iterations == 2
    assert m.opt.impratio == 7.0  # the hand MJCF's
    assert np.all(m.opt.gravity == 0.0)
    assert np.array_equal(m.geom_friction, np.tile([0.6, 0.02, 0.0001], (m.ngeom, 1)))
    assert np.all(m.geom_condim == 4)
    obj = m.body(S.OBJECT_BODY).id
    assert m.body_mass[obj] == pytest.approx(0.1)
    hand = m.geom_bodyid != obj
    assert np.all(m.geom_contype[hand] == 2) and np.all(m.geom_conaffinity[hand] == 1)
    assert np.allclose(m.geom_solref[hand], [0.005, 1.0])
    assert np.allclose(m.geom_solimp[hand, :3], [0.5, 0.99, 0.0001])
    assert np.allclose(m.geom_solref[~hand], [0.02, 1.0])  # MuJoCo's defaults
    assert m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_WELD and m.nmocap == 1
    sch = S.schedule(cfg)
    assert (sch.grasp_waypoints, sch.grasp_substeps, sch.squeeze_waypoints,
            sch.squeeze_substeps, sch.checks, sch.check_steps) == (10, 10, 10, 10, 10, 50)
    legacy = EvalConfig.legacy()
    lm = world.scene("cage", legacy).model
    assert legacy.protocol == "legacy" and lm.opt.timestep == 0.002
    assert lm.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER  # the MJCF's default
    assert np.all(lm.geom_friction[:, 0] == 0.7) and np.all(lm.geom_condim == 3)
    assert lm.neq == 0 and lm.nmocap == 1  # the root itself is the mocap body
    assert S.schedule(legacy).checks == 1 and S.schedule(legacy).grasp_substeps == 1


def test_controls_are_actuator_lengths_for_joint_and_tendon_actuators(world):
    q = np.array([[0.001, 0.05, 0.2, -0.1]])
    u = S.controls(world.cage, mujoco.MjData(world.cage.model), q)
    assert np.allclose(u, [[0.05, 0.001, 0.2, 0.2 - 0.1]])  # a_lz, a_lx, a_f1, a_f12 = f1+f2


def test_free_object_fails_at_the_first_check_with_the_closed_form_displacement(world):
    r = _run(world.cage, [[0.5, 0.5, 0.5]], config=EvalConfig(num_workers=2))
    # 1 N on 0.1 kg for the first 50 steps (0.2 s): 20.4 cm (continuous F t^2 / 2m = 20 cm)
    expected = _free_drift_cm(EvalConfig(), 50)
    assert expected == pytest.approx(100 * 1.0 * 0.2**2 / (2 * 0.1), rel=0.03)
    assert np.allclose(r.displacement_cm, expected, rtol=1e-9)  # recorded at the failing check
    assert np.all(r.rotation_deg < 1e-6)
    assert not r.held.any() and not r.success[0] and not r.start_fail[0]
    assert r.fingertips_in_contact[0] == 0 and r.penetration_mm[0] == 0.0


def test_cage_holds_the_sphere_and_the_pressing_fingertip_touches_it(world):
    r = _run(world.cage, [[0.0, 0.0, 0.0]])
    assert r.success[0] and r.held.all()
    assert np.all(r.displacement_cm < 1.0) and np.all(r.rotation_deg < 15.0)
    assert r.fingertips_in_contact[0] == 1  # liddistal presses; fingerdistal is far away
    assert r.penetration_mm[0] == 0.0 and r.self_penetration_mm[0] == 0.0


def test_open_cage_fails_in_the_open_direction_only(world):
    r = _run(world.open, [[0.0, 0.0, 0.0]], squ=_joints(1))  # no squeeze: sphere floats free
    assert r.held[0].tolist() == [True, True, False, True, True, True]
    assert not r.success[0]
    # +y: nothing touches the sphere on its way out, the first check (0.2 s) ends the test
    assert r.displacement_cm[0, 2] == pytest.approx(_free_drift_cm(QUICK, 50), rel=1e-9)
    assert np.all(np.delete(r.displacement_cm[0], 2) < 1.0)


def test_wrist_moves_from_a_far_pregrasp_to_the_cage_pose(world):
    """The cage starts 30 cm along +x with its lid lifted, slides over the sphere (which
    enters through the open -x face) and the lid closes during the squeeze."""
    cfg = EvalConfig(num_workers=2)
    scene = world.scene("cage", cfg)
    up = _joints(1, lz=LID_UP)
    kw = dict(pre=up, gra=up, squ=_joints(1), config=cfg)
    r = _run(scene, [[0.0, 0.0, 0.0]], pregrasp_wrist_pos=[[0.3, 0.0, 0.0]],
             pregrasp_wrist_quat=[IDENTITY], **kw)
    assert r.pregrasp_penetration_mm[0] == 0.0 and not r.start_fail[0]
    assert r.success[0] and np.all(r.displacement_cm < 1.0)
    # the wrist travels the straight line: from 30 cm along -x the +x wall sweeps through
    # the sphere and throws it out (a wrist that jumped to the grasp pose would hold it)
    swept = _run(scene, [[0.0, 0.0, 0.0]], pregrasp_wrist_pos=[[-0.3, 0.0, 0.0]],
                 pregrasp_wrist_quat=[IDENTITY], **kw)
    assert not swept.held.any() and np.all(swept.displacement_cm > 5.0)
    # a wrist that stays at the pregrasp (grasp pose = pregrasp pose) never arrives
    far = _run(scene, [[0.3, 0.0, 0.0]], **kw)
    assert not far.held.any()


def _closing_by_mj_step(scene, config, pos, pos_pre, pre, gra, squ):
    """The protocol's closing stepped by hand with ``mujoco.mj_step`` (the oracle of
    ``S.closing``): start at the pregrasp, targets and wrist straight to the grasp in
    waypoints held for their substeps, then to the squeeze; identity wrist rotation.
    Returns the object's qpos after the squeeze."""
    m, d = scene.model, mujoco.MjData(scene.model)
    sch = S.schedule(config)
    u = {k: S.controls(scene, d, q[None])[0] for k, q in (("pre", pre), ("gra", gra),
                                                            ("squ", squ))}
    S.place(scene, d, pos_pre, IDENTITY, pre)
    phases = ((u["pre"], u["gra"], pos_pre, pos, sch.grasp_waypoints, sch.grasp_substeps),
              (u["gra"], u["squ"], pos, pos, sch.squeeze_waypoints, sch.squeeze_substeps))
    for u0, u1, p0, p1, waypoints, substeps in phases:
        for k in range(1, waypoints + 1):
            d.ctrl[:] = u0 + k / waypoints * (u1 - u0)
            d.mocap_pos[scene.mocap_id] = p0 + k / waypoints * (p1 - p0)
            d.mocap_quat[scene.mocap_id] = IDENTITY
            for _ in range(substeps):
                mujoco.mj_step(m, d)
    a = scene.object_qposadr
    return np.array(d.qpos[a:a + 7])


def test_closing_is_the_protocols_closing_stepped_by_mj_step(world):
    """``S.closing`` (one rollout a grasp, no pull) leaves the object where MuJoCo's own
    ``mj_step`` loop over the same targets leaves it, to rounding; its fingertip count is the
    full protocol's after the squeeze. Cases: the cage pressing the sphere, a wrist that
    sweeps the sphere out from 30 cm on the wrong side, a hand 50 cm away."""
    scene = world.scene("cage", QUICK)
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    pos_pre = np.array([[0.0, 0.0, 0.0], [-0.3, 0.0, 0.0], [0.5, 0.5, 0.5]])
    up = _joints(1, lz=LID_UP)[0]
    pre = np.stack([_joints(1)[0], up, _joints(1)[0]])
    gra = pre.copy()
    squ = np.stack([_joints(1, lx=PRESS)[0], _joints(1)[0], _joints(1, lx=PRESS)[0]])
    quat = np.tile(IDENTITY, (3, 1))
    r = S.closing(scene, pos, quat, pre, gra, squ, config=QUICK, pregrasp_wrist_pos=pos_pre,
                  pregrasp_wrist_quat=quat)
    for i in range(3):
        q = _closing_by_mj_step(scene, QUICK, pos[i], pos_pre[i], pre[i], gra[i], squ[i])
        drift = np.linalg.norm(q[:3] - scene.object_com) * 100.0
        angle = np.degrees(2.0 * np.arccos(min(1.0, abs(q[3]) / np.linalg.norm(q[3:]))))
        assert r.drift_cm[i] == pytest.approx(drift, rel=1e-9, abs=1e-12), i
        assert r.rotation_deg[i] == pytest.approx(angle, rel=1e-9, abs=1e-9), i
    # the lid presses the sphere across the 1 mm clearance onto the +x wall
    assert 0.1 <= r.drift_cm[0] < 0.15 and r.fingertips_in_contact[0] == 1
    assert r.drift_cm[1] > 5.0 and r.fingertips_in_contact[1] == 0  # swept out
    assert r.drift_cm[2] == 0.0 and r.fingertips_in_contact[2] == 0  # untouched
    assert not r.start_fail.any() and r.finite.all()
    full = S.simulate(scene, pos, quat, pre, gra, squ, config=QUICK,
                      pregrasp_wrist_pos=pos_pre, pregrasp_wrist_quat=quat)
    assert np.array_equal(full.fingertips_in_contact, r.fingertips_in_contact)
    np.testing.assert_array_equal(r.self_penetration_mm, full.self_penetration_mm)
    assert full.success.tolist() == [True, False, False]
    # non-finite grasps are simulated far from the object and flagged
    bad = S.closing(scene, np.array([[np.nan, 0.0, 0.0]]), quat[:1], pre[:1], gra[:1],
                    squ[:1], config=QUICK)
    assert not bad.finite[0] and bad.drift_cm[0] == 0.0


def test_slerp_is_the_shortest_arc():
    half = np.array([[np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]])  # 90 deg about z
    for q1 in (half, -half):  # either sign of the same rotation
        q = S.slerp(IDENTITY[None], q1, np.array([0.0, 0.5, 1.0]))[0]
        assert np.allclose(q[0], IDENTITY)
        assert np.allclose(q[1], [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)])  # 45 deg
        assert np.allclose(q[2], half[0])


def test_start_check_fails_a_hand_15_mm_inside_the_object(world):
    # pregrasp wrist shifted 16 mm along +x: the lid's inner face is 15 mm inside the sphere
    pre_pos = [[0.016, 0.0, 0.0], [0.005, 0.0, 0.0]]
    r = _run(world.cage, [[0.0, 0.0, 0.0]] * 2, pregrasp_wrist_pos=pre_pos,
             pregrasp_wrist_quat=[IDENTITY] * 2)
    assert r.start_fail.tolist() == [True, False]
    assert not r.success[0]
    assert r.pregrasp_penetration_mm[0] == pytest.approx(15.0, abs=0.5)  # icosphere facets
    assert r.pregrasp_penetration_mm[1] == pytest.approx(4.0, abs=0.5)
    assert r.penetration_mm.tolist() == [0.0, 0.0]  # at the grasp pose nothing penetrates


def test_penetrations_against_sphere_closed_forms(world):
    cfg = EvalConfig(grasp_time_s=0.008, squeeze_time_s=0.008, force_time_s=0.008,
                     check_interval_s=0.004, close_waypoints=1)
    scene = world.scene("self", cfg, joints=("sa", "sb"))
    pre = np.zeros((2, 2))
    gra = np.array([[0.013, -0.012], [0.0, 0.0]])  # centres 1.5 cm apart: 5 mm overlap
    # grasp 1: sphere 'a' (centre -2 cm from the wrist) 3 mm inside the object sphere
    pos = np.array([[0.5, 0.0, 0.0], [R + 0.01 + 0.02 - 0.003, 0.0, 0.0]])
    r = S.simulate(scene, pos, np.tile(IDENTITY, (2, 1)), pre, gra, gra, config=cfg)
    assert r.self_penetration_mm[0] == pytest.approx(5.0, abs=1e-6)
    assert r.self_penetration_mm[1] == 0.0 and r.penetration_mm[0] == 0.0
    assert r.penetration_mm[1] == pytest.approx(3.0, abs=0.3)  # sphere vs icosphere mesh


def test_rollouts_are_deterministic_and_backends_agree(world):
    pos = [[0.0, 0.0, 0.0], [0.004, 0.0, 0.0], [0.0, 0.0, 0.3]]
    a = _run(world.cage, pos)
    b = _run(world.cage, pos)
    c = _run(world.cage, pos, EvalConfig(**{**QUICK.as_dict(), "backend": "process"}))
    for f in vars(a):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
        assert np.array_equal(getattr(a, f), getattr(c, f)), f
    assert a.success.tolist() == [True, True, False]


def test_legacy_analytic_start_check(world):
    cfg = EvalConfig.legacy(grasp_time_s=0.02, squeeze_time_s=0.02, force_time_s=0.1)
    scene = world.scene("cage", cfg)
    r = _run(scene, np.zeros((2, 3)), config=cfg, squ=_joints(2),
             penetration_mm=np.array([0.5, 12.0]))
    assert r.start_fail.tolist() == [False, True] and r.success.tolist() == [True, False]


def test_nonconvex_objects_collide_through_cached_coacd_parts(tmp_path):
    torus = trimesh.creation.torus(major_radius=0.03, minor_radius=0.01, major_sections=24,
                                   minor_sections=12)
    torus.export(tmp_path / "torus.obj")
    mesh = load_mesh(tmp_path / "torus.obj")
    cfg = EvalConfig(cache_dir=str(tmp_path / "cache"), coacd_threshold=0.1)
    assert not decompose.is_convex(mesh, cfg.convex_tolerance)
    parts = decompose.collision_parts(mesh, cfg)
    assert len(parts) > 1  # never one hull of a non-convex object
    cached = list((tmp_path / "cache" / "coacd").glob("*.npz"))
    assert len(cached) == 1
    again = decompose.collision_parts(mesh, cfg)
    assert all(np.array_equal(p, q) for p, q in zip(parts, again))
    # the hole stays open: no part contains the torus centre
    for p in parts:
        hull = trimesh.Trimesh(p).convex_hull
        assert not hull.contains([[0.0, 0.0, 0.0]])[0]
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.03))
    box.export(tmp_path / "box.obj")
    assert len(decompose.collision_parts(load_mesh(tmp_path / "box.obj"), cfg)) == 1
