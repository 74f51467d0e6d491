"""export --format flat: the field's per-grasp files, read back through an independent path.

The round trip rebuilds the object from the exported asset folder alone, the way the field's
MuJoCo evaluator does (pieces as MuJoCo meshes at obj_scale / obj_pose, density rescaled from
info/simplified.json to 0.1 kg, qpos = [hand root, joints, object pose]), and compares
hand-object distances with those of our own simulation scene in the internal frame.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from graspd_jax import export, flat_export, results
from graspd_jax.evaluate import EvalConfig, Metrics, decompose, simulate
from graspd_jax.hand import DEFAULT_HAND_PATH
from graspd_jax.objects import load_mesh
from graspd_jax.optim.optimizer import Grasps

N = 3
OBJECT_MASS_KG = 0.1  # what the field's evaluator sets
DIST_TOL_M = 1e-6
# L-shaped prism in millimetres, far from the file's origin: non-convex (CoACD pieces),
# offset and scale both matter.
L_PROFILE_MM = np.array([[0, 0], [60, 0], [60, 20], [20, 20], [20, 50], [0, 50]], float)
L_HEIGHT_MM = 30.0
L_SHIFT_MM = np.array([100.0, -40.0, 7.0])


def _l_prism() -> trimesh.Trimesh:
    n = len(L_PROFILE_MM)
    v = np.concatenate([np.c_[L_PROFILE_MM, np.zeros(n)],
                        np.c_[L_PROFILE_MM, np.full(n, L_HEIGHT_MM)]])
    caps = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]]
    faces = [[a, c, b] for a, b, c in caps] + [[a + n, b + n, c + n] for a, b, c in caps]
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, j + n], [i, j + n, i + n]]
    m = trimesh.Trimesh(v + L_SHIFT_MM, faces, process=True)
    assert m.is_watertight and m.volume > 0
    return m


@pytest.fixture(scope="module")
def joint_names():
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_HAND_PATH))
    return tuple(model.joint(i).name for i in range(model.njnt)
                 if model.jnt_type[i] != mujoco.mjtJoint.mjJNT_FREE)


@pytest.fixture(scope="module")
def setup(tmp_path_factory, joint_names):
    """A results folder with one non-convex object and N grasps near it."""
    root = tmp_path_factory.mktemp("flat")
    _l_prism().export(root / "ell.obj")
    mesh = load_mesh(root / "ell.obj", 0.001)
    eval_cfg = EvalConfig(cache_dir=str(root / "cache"), coacd_threshold=0.05)
    parts = decompose.collision_parts(mesh, eval_cfg)  # fills the cache the export reads
    assert len(parts) >= 2
    rng = np.random.default_rng(7)
    rot = Rotation.random(N, random_state=3)
    # wrist 12 cm from the object's centre, fingers (+z of the wrist) pointing at it
    approach = rot.apply([0.0, 0.0, 1.0])
    wrist_pos = mesh.offset - 0.12 * approach
    lo, hi = _joint_limits(joint_names)
    q = lo + (hi - lo) * rng.uniform(0.1, 0.6, (N, len(joint_names)))
    grasps = Grasps(wrist_pos=wrist_pos, wrist_quat=rot.as_quat(scalar_first=True), joints=q,
                    pregrasp_joints=lo + 0.5 * (q - lo), squeeze_joints=np.minimum(q + 0.1, hi),
                    loss=np.arange(N, dtype=float), terms={"task": np.ones(N)},
                    valid=np.ones(N, bool), joint_names=joint_names)
    fields = {f: rng.uniform(size=N) for f in results.METRIC_FIELDS}
    fields["sim_success"] = np.array([True, False, True])
    metrics = Metrics(**fields, thresholds={})
    arrays = results.pack_object(
        object_id="ell", mesh=mesh, grasps=grasps, metrics=metrics, seed=3, sweep_seed=0,
        hand_path=str(DEFAULT_HAND_PATH), hand_sha256="f" * 64,
        config={"evaluate": eval_cfg.as_dict(), "future_section": {"x": 1}},
        fingerprint="x", optimize_s=1.0, evaluate_s=2.0,
        versions={"graspd_jax": "test"}, mesh_sha256=mesh.sha256, size=None)
    res = root / "res"
    results.write_npz(results.object_path(res, "ell"), arrays)
    return {"root": root, "res": res, "mesh": mesh, "parts": parts, "grasps": grasps,
            "eval_cfg": eval_cfg, "arrays": arrays}


def _joint_limits(names):
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_HAND_PATH))
    r = np.array([model.jnt_range[model.joint(n).id] for n in names])
    return r[:, 0], r[:, 1]


# ------------------------------------------------------------- the evaluator's path, alone


def _evaluator_model(asset_dir: Path, obj_scale: float):
    """Hand + object built from the asset folder only, as the field's evaluator builds it.

    Returns:
      (model, object piece geom ids, object body id).
    """
    info = _read_json(asset_dir / "info" / "simplified.json")
    coef = info["mass"] / (info["density"] * info["scale"] ** 3)
    density = OBJECT_MASS_KG / (coef * obj_scale**3)
    spec = mujoco.MjSpec.from_file(str(DEFAULT_HAND_PATH))
    body = spec.worldbody.add_body(name="object")
    body.add_freejoint(name="obj_freejoint")
    pieces = sorted((asset_dir / "urdf" / "meshes").iterdir(),
                    key=lambda p: int(p.stem.removeprefix("convex_piece_")))
    for f in pieces:
        spec.add_mesh(name=f.stem, file=str(f.absolute()), scale=[obj_scale] * 3)
        body.add_geom(name=f"object_collision_{f.stem}", type=mujoco.mjtGeom.mjGEOM_MESH,
                      meshname=f.stem, density=density)
    model = spec.compile()
    obj_geoms = [model.geom(f"object_collision_{f.stem}").id for f in pieces]
    return model, obj_geoms, model.body("object").id


def _place_exported(model, grasp: dict, qpos_key: str):
    """The evaluator's state: qpos = [hand root (7), joints (J), object pose (7)]."""
    data = mujoco.MjData(model)
    data.qpos[:] = np.concatenate([grasp[qpos_key], grasp["obj_pose"]])
    mujoco.mj_kinematics(model, data)
    return data


def _read_json(path):
    import json

    return json.loads(Path(path).read_text())


@pytest.fixture(scope="module")
def our_scene(setup):
    """Our evaluator's scene of the object (internal frame)."""
    g, mesh = setup["grasps"], setup["mesh"]
    return simulate.build_scene(str(DEFAULT_HAND_PATH), g.joint_names, setup["parts"],
                                mesh.vertices, mesh.faces, mesh.watertight, setup["eval_cfg"])


def _place_ours(setup, scene, i: int, joints_field: str):
    """Our scene's state with the hand at grasp i (wrist moved into the internal frame)."""
    g, mesh = setup["grasps"], setup["mesh"]
    data = mujoco.MjData(scene.model)
    pos, quat = g.wrist_pos[i] - mesh.offset, g.wrist_quat[i]
    data.mocap_pos[scene.mocap_id], data.mocap_quat[scene.mocap_id] = pos, quat
    if scene.root_qposadr >= 0:  # the free root welded to the mocap body starts on it
        data.qpos[scene.root_qposadr:scene.root_qposadr + 7] = np.concatenate([pos, quat])
    data.qpos[scene.hand_qposadr] = getattr(g, joints_field)[i]
    mujoco.mj_kinematics(scene.model, data)
    return data


def _hand_geoms(model):
    return [model.geom(k).name for k in range(model.ngeom)
            if model.geom(k).name.startswith("rh_") and (model.geom_contype[k]
                                                         or model.geom_conaffinity[k])]


def _distances(model, data, hand_names, obj_geoms):
    model.opt.ccd_tolerance = 1e-12
    model.opt.ccd_iterations = 500
    out = np.empty((len(hand_names), len(obj_geoms)))
    fromto = np.zeros(6)
    for a, name in enumerate(hand_names):
        for b, og in enumerate(obj_geoms):
            out[a, b] = mujoco.mj_geomDistance(model, data, model.geom(name).id, og, 1.0, fromto)
    return out


# -------------------------------------------------------------------------------- tests


@pytest.mark.parametrize("obj_pose", [None, "rotated"])
def test_round_trip_in_the_evaluators_model(setup, our_scene, tmp_path, obj_pose):
    pose = None
    if obj_pose == "rotated":
        pose = np.concatenate([[0.3, -0.2, 0.5],
                               Rotation.from_rotvec([0.4, -1.1, 2.0]).as_quat(scalar_first=True)])
    written = export.export_results(setup["res"], tmp_path / "ex", obj_pose=pose)
    assert len(written) == N
    flat = export.load_flat(tmp_path / "ex")
    assert [f.index for f in flat] == list(range(N))
    g = setup["grasps"]
    model, obj_geoms, obj_body = _evaluator_model(flat[0].asset_dir, flat[0].data["obj_scale"])
    assert model.nq == 29 + 7 and len(obj_geoms) == len(setup["parts"])
    # MuJoCo stores mesh vertices as float32: its volume agrees to ~1e-8
    np.testing.assert_allclose(model.body_subtreemass[obj_body], OBJECT_MASS_KG, rtol=1e-6)
    ours = our_scene.model
    our_obj = [k for k in range(ours.ngeom) if ours.geom_bodyid[k] == our_scene.object_body]
    names = _hand_geoms(ours)
    assert len(names) == 36
    for f in flat:
        np.testing.assert_allclose(f.data["obj_pose"], np.array(
            [0, 0, 0, 1, 0, 0, 0]) if pose is None else pose, atol=1e-15)
        for key, field in (("grasp_qpos", "joints"), ("squeeze_qpos", "squeeze_joints"),
                           ("pregrasp_qpos", "pregrasp_joints")):
            data = _place_exported(model, f.data, key)
            d_export = _distances(model, data, names, obj_geoms)
            d_ours = _distances(ours, _place_ours(setup, our_scene, f.index, field), names,
                                our_obj)
            assert np.ptp(d_ours) > 0.01  # a real spread of distances, not all at distmax
            np.testing.assert_allclose(d_export, d_ours, rtol=0, atol=DIST_TOL_M)
            # the hand's joints land on the same names
            for name, value in zip(_order(), f.data[key][7:], strict=True):
                assert data.qpos[model.jnt_qposadr[model.joint(name).id]] == value
            np.testing.assert_array_equal(f.data[key][7:], getattr(g, field)[f.index][
                [g.joint_names.index(n) for n in _order()]])


def _order():
    return export.export_joint_order(DEFAULT_HAND_PATH)


def test_identity_pose_root_is_our_wrist_minus_the_offset(setup, tmp_path):
    export.export_results(setup["res"], tmp_path / "ex")
    mesh, g = setup["mesh"], setup["grasps"]
    for f in export.load_flat(tmp_path / "ex"):
        np.testing.assert_allclose(f.data["grasp_qpos"][:3], g.wrist_pos[f.index] - mesh.offset,
                                   rtol=0, atol=1e-15)
        q = f.data["grasp_qpos"][3:7]
        assert abs(abs(np.dot(q, g.wrist_quat[f.index])) - 1) < 1e-12
        np.testing.assert_array_equal(f.data["pregrasp_qpos"][:7], f.data["grasp_qpos"][:7])
        assert len(f.data["grasp_qpos"]) == 29


def test_layout_keys_and_asset_volume(setup, tmp_path):
    out = tmp_path / "ex"
    export.export_results(setup["res"], out)
    mesh = setup["mesh"]
    half_diag = 0.5 * np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    folder = f"scale{round(half_diag * 100):03d}_pose000"
    assert sorted(p.relative_to(out).as_posix() for p in (out / "graspdata").rglob("*.npy")) \
        == [f"graspdata/ell/{folder}/{k}.npy" for k in range(N)]
    d = np.load(out / "graspdata" / "ell" / folder / "0.npy", allow_pickle=True).item()
    assert set(d) >= {"obj_path", "obj_scale", "obj_pose", "pregrasp_qpos", "grasp_qpos",
                      "squeeze_qpos"}
    asset = Path(d["obj_path"])
    assert asset.is_absolute() and asset == (out / "assets" / "ell").absolute()
    assert d["obj_scale"] == pytest.approx(half_diag, rel=1e-15)
    pieces = sorted((asset / "urdf" / "meshes").glob("*.obj"))
    assert len(pieces) == len(setup["parts"])
    info = export.read_info(asset)
    vol_files = 0.0
    for p in pieces:
        tm = trimesh.load(p, force="mesh", process=False)
        assert tm.is_watertight and tm.is_convex
        vol_files += tm.volume
    vol_parts = sum(trimesh.convex.convex_hull(p).volume for p in setup["parts"])
    coef = info["mass"] / (info["density"] * info["scale"] ** 3)
    np.testing.assert_allclose(coef, vol_files, rtol=1e-12)
    np.testing.assert_allclose(coef * d["obj_scale"] ** 3, vol_parts, rtol=1e-9)
    # the L's true volume (CoACD pieces approximate it; they may overlap a little)
    x, y = L_PROFILE_MM.T
    area_mm2 = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
    assert vol_parts == pytest.approx(area_mm2 * L_HEIGHT_MM * 1e-9, rel=0.05)
    # the whole mesh, normalised: bbox centred, half diagonal 1
    whole = trimesh.load(asset / "mesh" / "simplified.obj", force="mesh", process=False)
    np.testing.assert_allclose(whole.bounds.mean(axis=0), 0, atol=1e-12)
    assert 0.5 * np.linalg.norm(np.ptp(whole.bounds, axis=0)) == pytest.approx(1, rel=1e-12)


def test_prefix_filters_stale_files_and_pregrasp_wrist(setup, tmp_path):
    out = tmp_path / "ex"
    stale = out / "assets" / "ell" / "urdf" / "meshes" / "convex_piece_99.obj"
    stale.parent.mkdir(parents=True)
    stale.write_text("v 0 0 0\n")
    arrays = dict(setup["arrays"])
    shift = np.array([0.0, 0.0, -0.02])
    arrays["pregrasp_wrist_pos"] = arrays["wrist_pos"] + shift
    arrays["pregrasp_wrist_quat"] = arrays["wrist_quat"]
    res = tmp_path / "res"
    results.write_npz(results.object_path(res, "ell"), arrays)
    written = export.export_results(res, out, only_success=True, obj_path_prefix="assets/gd")
    assert sorted(int(p.stem) for p in written) == [0, 2]
    assert not stale.exists()
    flat = export.load_flat(out)
    assert [f.index for f in flat] == [0, 2]
    for f in flat:
        assert f.data["obj_path"] == "assets/gd/ell"
        assert f.asset_dir == out / "assets" / "ell"
        np.testing.assert_allclose(f.data["pregrasp_qpos"][:3] - f.data["grasp_qpos"][:3], shift,
                                   atol=1e-15)
    # a second export with fewer grasps leaves no stale grasp file behind
    export.export_results(res, out, only_success=True, only_valid=True)
    with np.load(export.export_results(res, tmp_path / "npz", format="npz")[0]) as z:
        np.testing.assert_allclose(z["pregrasp_qpos"][:, :3] - z["grasp_qpos"][:, :3],
                                   np.tile(shift, (N, 1)), atol=1e-15)


def test_missing_joint_is_one_line_naming_it(setup, tmp_path, joint_names):
    arrays = dict(setup["arrays"])
    arrays["joint_names"] = np.asarray(["rh_FFJ4_renamed"] + list(joint_names[1:]))
    res = tmp_path / "res"
    results.write_npz(results.object_path(res, "ell"), arrays)
    with pytest.raises(ValueError) as e:
        export.export_results(res, tmp_path / "ex")
    msg = str(e.value)
    assert "\n" not in msg and "'rh_FFJ4'" in msg and "ell.npz" in msg
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert export.main([str(res), "--out", str(tmp_path / "ex")]) == 2
    assert err.getvalue().count("\n") == 1 and "'rh_FFJ4'" in err.getvalue()


def test_joint_permutation_both_directions():
    assert flat_export.joint_permutation(["b", "a"], ["a", "b"], "w").tolist() == [1, 0]
    with pytest.raises(ValueError, match=r"^w: joint 'c' of the export order"):
        flat_export.joint_permutation(["a", "b"], ["a", "c"], "w")
    with pytest.raises(ValueError, match=r"^w: results' joint 'b' is not in the export order"):
        flat_export.joint_permutation(["a", "b"], ["a"], "w")


def test_bad_results_folders_are_one_line_errors(setup, tmp_path):
    cases = {}
    cases["nowhere"] = tmp_path / "nowhere"
    (tmp_path / "empty" / "objects").mkdir(parents=True)
    cases["no objects"] = tmp_path / "empty"
    junk = tmp_path / "junk"
    (junk / "objects").mkdir(parents=True)
    (junk / "objects" / "x.npz").write_bytes(b"not a zip")
    cases["unreadable"] = junk
    moved = tmp_path / "moved"
    arrays = dict(setup["arrays"])
    arrays["object_path"] = np.asarray(str(tmp_path / "gone.obj"))
    results.write_npz(results.object_path(moved, "ell"), arrays)
    cases["mesh gone"] = moved
    expect = {"nowhere": "not a sweep results folder", "no objects": "no object results",
              "unreadable": "x.npz: unreadable results file", "mesh gone": "file not found"}
    for name, folder in cases.items():
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            assert export.main([str(folder), "--out", str(tmp_path / "ex")]) == 2, name
        assert err.getvalue().count("\n") == 1 and expect[name] in err.getvalue(), name


def test_load_flat_rejects_bad_files(tmp_path):
    with pytest.raises(ValueError, match="not a flat export"):
        export.load_flat(tmp_path)
    d = tmp_path / "graspdata" / "o" / "scale001_pose000"
    d.mkdir(parents=True)
    np.save(d / "0.npy", {"obj_path": "x", "obj_scale": 0.1, "obj_pose": np.zeros(7),
                          "grasp_qpos": np.zeros(29), "pregrasp_qpos": np.zeros(29)})
    with pytest.raises(ValueError, match=r"0\.npy: missing keys \['squeeze_qpos'\]"):
        export.load_flat(tmp_path)
    os.remove(d / "0.npy")
    (d / "1.npy").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"1\.npy: unreadable grasp file"):
        export.load_flat(tmp_path)
