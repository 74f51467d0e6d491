"""MuJoCo rollouts: free drift without a hand (closed form), an enclosing cage holds a sphere,
determinism, backends agree, CoACD decomposition for non-convex objects, and (slow) a Shadow
Hand power grasp of a sphere through ``evaluate``."""

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from graspd_jax.evaluate import EvalConfig, decompose
from graspd_jax.evaluate import simulate as S
from graspd_jax.objects import load_mesh

R = 0.02  # sphere radius, m
CLEAR = 0.001  # cage clearance, m
WALL = 0.003  # wall half thickness
SHORT = EvalConfig(grasp_time_s=0.05, squeeze_time_s=0.05, force_time_s=0.5)


def _cage_xml() -> str:
    """A 'hand': six walls on the free root enclosing a sphere of radius R with clearance
    CLEAR, and one finger hinge with a position actuator driving a small pad."""
    d = R + CLEAR + WALL
    half = R + CLEAR + 2 * WALL
    walls = []
    for axis in range(3):
        for sign in (1, -1):
            pos = [0.0, 0.0, 0.0]
            pos[axis] = sign * d
            size = [half, half, half]
            size[axis] = WALL
            walls.append(f'<geom type="box" pos="{pos[0]} {pos[1]} {pos[2]}" '
                         f'size="{size[0]} {size[1]} {size[2]}"/>')
    return f"""
<mujoco>
  <default><geom contype="2" conaffinity="1" friction="1 0.005 0.0001"/></default>
  <worldbody>
    <body name="root">
      <freejoint name="root_free"/>
      {''.join(walls)}
      <body name="finger" pos="0 0 {d + 0.02}">
        <joint name="f1" type="hinge" axis="1 0 0" range="-0.5 0.5"/>
        <geom type="capsule" size="0.003 0.005" pos="0 0 0.01"/>
      </body>
    </body>
  </worldbody>
  <actuator><position name="a_f1" joint="f1" kp="3" forcerange="-2 2"/></actuator>
</mujoco>"""


@pytest.fixture(scope="module")
def cage(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    path = tmp / "cage.xml"
    path.write_text(_cage_xml())
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=R)
    parts = [np.asarray(sphere.vertices)]
    scene = S.build_scene(str(path), ("f1",), parts, sphere.vertices, sphere.faces, True, SHORT)
    return SimpleNamespace(path=str(path), scene=scene)


def _run(cage, pos, config=SHORT):
    pos = np.atleast_2d(np.asarray(pos, float))
    n = len(pos)
    quat = np.tile([1.0, 0, 0, 0], (n, 1))
    j = np.zeros((n, 1))
    return S.simulate(cage.scene, pos, quat, j, j + 0.1, j + 0.2, config=config)


def test_object_drifts_freely_when_the_hand_is_far(cage):
    r = _run(cage, [[0.5, 0.5, 0.5]])
    # semi-implicit Euler under constant acceleration a: x_N = a dt^2 N (N + 1) / 2
    dt, steps = SHORT.timestep_s, round(SHORT.force_time_s / SHORT.timestep_s)
    free = 0.5 * (SHORT.force / SHORT.object_mass_kg) * dt * dt * steps * (steps + 1) * 100
    assert np.allclose(r.displacement_cm, free, rtol=1e-9)
    assert np.all(r.rotation_deg < 1e-6)
    assert not r.success[0]


def test_enclosing_cage_holds_the_sphere(cage):
    r = _run(cage, [[0.0, 0.0, 0.0]])
    assert r.success[0]
    assert np.all(r.displacement_cm < (CLEAR + 0.001) * 100)  # within clearance + ~1 mm
    assert np.all(r.rotation_deg < 15.0)


def test_rollouts_are_deterministic_and_backends_agree(cage):
    pos = [[0.0, 0.0, 0.0], [0.004, 0.0, 0.0], [0.0, 0.0, 0.3]]
    a = _run(cage, pos)
    b = _run(cage, pos)
    assert np.array_equal(a.displacement_cm, b.displacement_cm)
    assert np.array_equal(a.rotation_deg, b.rotation_deg)
    c = _run(cage, pos, EvalConfig(**{**SHORT.as_dict(), "backend": "process",
                                      "num_workers": 2}))
    assert np.array_equal(a.displacement_cm, c.displacement_cm)
    assert a.success.tolist() == c.success.tolist() == [True, True, False]


def test_initial_penetration_fails_outright(cage):
    pos = np.zeros((2, 3))
    quat = np.tile([1.0, 0, 0, 0], (2, 1))
    j = np.zeros((2, 1))
    r = S.simulate(cage.scene, pos, quat, j, j, j, config=SHORT,
                   penetration_mm=np.array([0.5, 12.0]))
    assert r.success.tolist() == [True, False]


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
