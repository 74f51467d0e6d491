"""The bundled Allegro and LEAP hands (models/<hand>/: MJCF + hand.toml + grasp points), hands
by name / file / folder, and the one-line refusals of things that are not hands. MuJoCo C is
the kinematics oracle. One MJX compile per hand for the kinematics; the end-to-end run
(optimise -> evaluate -> export) is one small sweep per hand."""

from __future__ import annotations

import contextlib
import io
import json
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import mujoco_oracle
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import graspd_jax as gj
from graspd_jax import export, results, sweep
from graspd_jax import hand as H
from graspd_jax.objectives import liu2020

FK_TOL = 1e-5  # m, float32 MJX vs float64 MuJoCo C
NEW_HANDS = ("allegro", "leap")
EXPECTED = {  # Menagerie's joint order (qpos order), root body, fingertip bodies
    "allegro": ([f"{f}j{i}" for f in ("ff", "mf", "rf", "th") for i in range(4)], "palm",
                ["ff_tip", "mf_tip", "rf_tip", "th_tip"]),
    "leap": ([f"{f}_{j}" for f in ("if", "mf", "rf") for j in ("mcp", "rot", "pip", "dip")]
             + [f"th_{j}" for j in ("cmc", "axl", "mcp", "ipl")], "palm",
             ["if_ds", "mf_ds", "rf_ds", "th_ds"]),
}


@pytest.fixture(scope="module", params=NEW_HANDS)
def name(request) -> str:
    return request.param


_HANDS: dict[str, H.Hand] = {}


@pytest.fixture(scope="module")
def hand(name) -> H.Hand:
    if name not in _HANDS:
        _HANDS[name] = H.load_hand(name, num_points=256)
    return _HANDS[name]


@pytest.fixture(scope="module")
def mj_model(hand) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(hand.path)


def test_names_resolve_to_the_bundled_models(tmp_path):
    for n, path in H.BUNDLED_HANDS.items():
        assert H.resolve_hand_path(n) == path and path.is_file()
        assert (path.parent / "hand.toml").is_file() and (path.parent / "README.md").is_file()
        assert H.resolve_hand_path(path.parent) == path  # a folder: hand.toml [model] mjcf
    assert H.resolve_hand_path(None) == H.DEFAULT_HAND_PATH == H.BUNDLED_HANDS["shadow"]
    with pytest.raises(ValueError, match="bundled hands: shadow, allegro, leap") as err:
        H.resolve_hand_path("alegro")
    assert "\n" not in str(err.value)


def test_description(name, hand, mj_model):
    order, root, tips = EXPECTED[name]
    assert list(hand.joint_names) == order == list(hand.export_joint_names)
    assert hand.num_joints == hand.num_dof == 16 and hand.root_body == root
    assert [hand.link_names[i] for i in hand.fingertip_links] == tips
    assert hand.link_names[hand.thumb_link] == tips[-1]
    assert Path(hand.grasp_points_path).parent == Path(hand.path).parent
    assert mj_model.nu == 16 and all(mj_model.jnt_limited[1:])
    j = np.asarray(hand.open_joints)
    assert np.all(j >= np.asarray(hand.lower)) and np.all(j <= np.asarray(hand.upper))


def test_no_hand_contact_straight_or_open(hand, mj_model):
    data = mujoco.MjData(mj_model)
    for joints in (np.clip(0.0, hand.lower, hand.upper), np.asarray(hand.open_joints)):
        data.qpos[:] = np.concatenate([np.zeros(3), [1.0, 0, 0, 0], joints])
        mujoco.mj_forward(mj_model, data)
        assert data.ncon == 0


@pytest.fixture(scope="module")
def fk(hand, mj_model):
    """MJX vs MuJoCo C geom poses at random wrist poses and joints; one compile per hand."""
    rng = np.random.default_rng(0)
    n = 8
    qpos = np.concatenate([
        rng.uniform(-0.3, 0.3, (n, 3)), Rotation.random(n, random_state=1).as_quat(
            scalar_first=True),
        rng.uniform(np.asarray(hand.lower), np.asarray(hand.upper), (n, hand.num_joints))], 1)
    xpos, xmat = jax.jit(jax.vmap(lambda q: H.geom_poses(hand, q)))(jnp.asarray(qpos))
    ref_pos, ref_mat = mujoco_oracle.geom_poses(mj_model, hand.geom_ids, qpos)
    return np.asarray(xpos), np.asarray(xmat), ref_pos, ref_mat


def test_fk_matches_mujoco(fk):
    xpos, xmat, ref_pos, ref_mat = fk
    np.testing.assert_allclose(xpos, ref_pos, atol=FK_TOL)
    np.testing.assert_allclose(xmat, ref_mat, atol=FK_TOL)


def test_palm_and_grasp_points_on_the_collision_geometry(hand, mj_model):
    """The palm centre of hand.toml lies on the palm's face with its outward normal; every
    grasp point lies on its body's geoms (exact primitive SDF, open pose, MuJoCo C)."""
    data = mujoco.MjData(mj_model)
    data.qpos[:] = np.concatenate([np.zeros(3), [1.0, 0, 0, 0], np.asarray(hand.open_joints)])
    mujoco.mj_kinematics(mj_model, data)
    ids = np.asarray(hand.geom_ids)
    xpos = jnp.asarray(data.geom_xpos[ids], jnp.float32)
    xmat = jnp.asarray(data.geom_xmat[ids].reshape(-1, 3, 3), jnp.float32)
    c, n = np.asarray(hand.palm_center_local), np.asarray(hand.palm_normal_local)
    palm = hand.finger_of_link.index(0)
    d = np.asarray(H.link_sdf(hand, xpos, xmat, jnp.asarray(np.stack([c, c + 0.005 * n]))))
    np.testing.assert_allclose(d[:, palm], [0.0, 0.005], atol=1e-5)
    pts, nrm = liu2020.grasp_point_frames(hand, xpos, xmat)
    body_of = liu2020.load_grasp_points(hand)[0]
    link = [hand.link_names.index(mj_model.body(b).name) for b in body_of]
    ld = np.asarray(H.link_sdf(hand, xpos, xmat, pts))[np.arange(len(link)), link]
    np.testing.assert_allclose(ld, 0.0, atol=1e-5)
    out = np.asarray(H.link_sdf(hand, xpos, xmat, pts + 1e-3 * nrm))[np.arange(len(link)), link]
    # normals point out of the link (a point near an edge of a tilted tip box: 0.97 mm)
    assert np.all(out > 0.95e-3) and np.all(out < 1.0001e-3)
    assert len(link) >= 20


# ---------------------------------------------------------------- not a hand: refused at load

_ROOT_ONLY = """<mujoco><worldbody><body name="b"><freejoint/><geom type="box" size=".02 .02 .02"/>
    </body></worldbody></mujoco>"""
_NO_PALM = """<mujoco><worldbody><body name="b"><freejoint/>
    <inertial pos="0 0 0" mass=".05" diaginertia="1e-5 1e-5 1e-5"/>
    <body name="f" pos="0 0 .03"><joint name="j" axis="1 0 0" range="0 1"/>
    <geom type="capsule" size=".005 .01"/></body></body></worldbody></mujoco>"""
_FINGER_NO_GEOM = """<mujoco><worldbody><body name="b"><freejoint/>
    <geom type="box" size=".02 .01 .03"/><body name="f" pos="0 0 .03">
    <joint name="j" axis="1 0 0" range="0 1"/><inertial pos="0 0 0" mass=".01"
    diaginertia="1e-6 1e-6 1e-6"/></body></body></worldbody></mujoco>"""
_TWO_FINGER = """<mujoco><worldbody><body name="base"><freejoint/>
    <geom type="box" size="0.02 0.01 0.03"/>
    <body name="f1" pos="0.01 0 0.03"><joint name="j1" axis="1 0 0" range="0 1.5"/>
      <geom type="capsule" size="0.005 0.01" pos="0 0 0.01"/></body>
    <body name="f2" pos="-0.01 0 0.03"><joint name="j2" axis="1 0 0" range="-0.5 1"/>
      <geom type="capsule" size="0.005 0.01" pos="0 0 0.01"/></body>
    </body></worldbody></mujoco>"""


@pytest.mark.parametrize("xml, reason", [
    (_ROOT_ONLY, "not a hand: no finger joints"),
    (_NO_PALM, "not a hand: no palm"),
    (_FINGER_NO_GEOM, "not a hand: no finger body owns a collision geom"),
])
def test_not_a_hand_is_refused_in_one_line(tmp_path, xml, reason):
    path = tmp_path / "thing.xml"
    path.write_text(xml)
    with pytest.raises(ValueError, match=reason) as err:
        H.load_hand(path, num_points=64)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_grasp_points_naming_missing_bodies_refused_at_load(tmp_path):
    (tmp_path / "h.xml").write_text(_TWO_FINGER)
    (tmp_path / "hand.toml").write_text('[grasp_points]\nfile = "gp.json"\n')
    (tmp_path / "gp.json").write_text(json.dumps({"points": [
        {"label": "ff_distal_tip", "body": "rh_ffdistal", "pos": [0, 0, 0],
         "normal": [0, 0, 1]}]}))
    with pytest.raises(ValueError, match="grasp point 'ff_distal_tip': body 'rh_ffdistal' "
                                         "is not a link") as err:
        H.load_hand(tmp_path, num_points=64)  # a folder: its only *.xml
    assert "\n" not in str(err.value)


def test_hand_without_grasp_points_skips_guide_refuses_q1(tmp_path):
    """No fallback to the Shadow Hand's points: guide is skipped with a note, q1 refused."""
    from graspd_jax.config import Config

    path = tmp_path / "two.xml"
    path.write_text(_TWO_FINGER)
    h = H.load_hand(path, num_points=64)
    assert not liu2020.has_grasp_points(h)
    with pytest.raises(ValueError, match="no grasp points"):
        liu2020.load_grasp_points(h)
    assert "guide term (weight 0.1) is skipped" in sweep.check_hand(h, Config())
    with pytest.raises(sweep.SettingsError, match="q1 = .* needs grasp points") as err:
        sweep.check_hand(h, Config.liu2020())
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------- end to end, per hand


@pytest.fixture(scope="module")
def run_dir(name, tmp_path_factory):
    """A tiny sweep (2 grasps, 40 steps, a 6 cm sphere) and its flat export."""
    import trimesh

    tmp = tmp_path_factory.mktemp(f"e2e_{name}")
    trimesh.creation.icosphere(subdivisions=2, radius=0.03).export(tmp / "ball.obj")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = sweep.main([str(tmp / "ball.obj"), "--out", str(tmp / "res"), "--hand", name,
                           "--grasps", "2", "--candidates", "1", "--steps", "40",
                           "--resolution", "24", "--no-report", "--quiet"])
        assert code == 0, err.getvalue()
        assert export.main([str(tmp / "res"), "--out", str(tmp / "ex")]) == 0
    return tmp


@pytest.mark.slow  # ~3 min a hand on 2 cores: run with -m slow
def test_optimise_evaluate_export(name, hand, run_dir):
    (r,) = list(results.iter_results(run_dir / "res"))
    assert list(r.arrays["joint_names"]) == list(hand.joint_names)
    assert Path(str(r.arrays["hand_path"])) == H.BUNDLED_HANDS[name]
    for k in ("wrist_pos", "wrist_quat", "joints", "squeeze_joints", "loss",
              "max_penetration_mm", "sim_displacement_cm_mean"):
        assert np.all(np.isfinite(np.asarray(r.arrays[k], np.float64))), k
    flat = export.load_flat(run_dir / "ex")
    assert len(flat) == 2
    for g in flat:
        for k in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos"):
            assert g.data[k].shape == (7 + 16,) and np.all(np.isfinite(g.data[k]))


@pytest.mark.slow
def test_evaluate_refuses_grasps_of_another_hand(name, hand, run_dir):
    """Grasps made for this hand, evaluated with another (the Shadow Hand): one line."""
    from graspd_jax.objects import load_object

    (r,) = list(results.iter_results(run_dir / "res"))
    shadow = H.load_hand("shadow", num_points=256)
    obj = load_object(run_dir / "ball.obj", resolution=24)
    a = r.arrays
    grasps = types.SimpleNamespace(
        joint_names=tuple(str(n) for n in a["joint_names"]),
        **{k: np.asarray(a[k]) for k in ("wrist_pos", "wrist_quat", "joints", "pregrasp_joints",
                                         "squeeze_joints")})
    with pytest.raises(ValueError, match="the grasps are for another hand") as err:
        gj.evaluate(shadow, obj, grasps)
    assert "\n" not in str(err.value) and hand.joint_names[0] in str(err.value)
