"""export --format npz: benchmark npz files from a results folder (synthetic results, no
optimiser). The flat format is tested in test_export_flat.py."""

from __future__ import annotations

import contextlib
import io

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspd_jax import export, results
from graspd_jax.evaluate import Metrics
from graspd_jax.hand import DEFAULT_HAND_PATH
from graspd_jax.objects import Mesh
from graspd_jax.optim.optimizer import Grasps

N, J = 4, 22


@pytest.fixture(scope="module")
def joint_names():
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_HAND_PATH))
    hinge = [model.joint(i).name for i in range(model.njnt)
             if model.jnt_type[i] != mujoco.mjtJoint.mjJNT_FREE]
    assert model.nq == 7 + J and len(hinge) == J
    return tuple(hinge)


def _result_dir(tmp_path, joint_names, object_id="thing", n=N):
    rng = np.random.default_rng(1)
    mesh = Mesh(vertices=np.zeros((4, 3)), faces=np.zeros((1, 3), np.int64),
                offset=np.array([0.1, 0.2, 0.3]), scale=0.001, name=object_id,
                path=f"/data/{object_id}.stl", sha256="0" * 64, watertight=True)
    q = rng.uniform(-0.2, 0.5, (n, J))
    grasps = Grasps(wrist_pos=rng.normal(size=(n, 3)), wrist_quat=Rotation.random(
        n, random_state=2).as_quat(scalar_first=True), joints=q, pregrasp_joints=q - 0.1,
        squeeze_joints=q + 0.1, loss=np.arange(n, dtype=float), terms={"task": np.ones(n)},
        valid=np.arange(n) != 1, joint_names=joint_names)
    fields = {f: rng.uniform(size=n) for f in results.METRIC_FIELDS}
    fields["sim_success"] = np.arange(n) % 2 == 0
    metrics = Metrics(**fields, thresholds={"contact_threshold_m": 0.003})
    arrays = results.pack_object(
        object_id=object_id, mesh=mesh, grasps=grasps, metrics=metrics, seed=3, sweep_seed=0,
        hand_path=str(DEFAULT_HAND_PATH), hand_sha256="f" * 64, config={"a": 1},
        fingerprint="x", optimize_s=1.0, evaluate_s=2.0,
        versions={"graspd_jax": "test"}, mesh_sha256=mesh.sha256, size=None)
    results.write_npz(results.object_path(tmp_path / "res", object_id), arrays)
    return tmp_path / "res", grasps


def test_per_object_fields_and_shapes(tmp_path, joint_names):
    res, grasps = _result_dir(tmp_path, joint_names)
    written = export.export_results(res, tmp_path / "ex", format="npz")
    assert [p.name for p in written] == ["thing.npz"]
    with np.load(written[0], allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    assert str(d["obj_path"]) == "/data/thing.stl" and float(d["obj_scale"]) == 0.001
    assert d["obj_pose"].shape == (N, 7)
    np.testing.assert_array_equal(d["obj_pose"], np.tile([0, 0, 0, 1, 0, 0, 0], (N, 1)))
    for key, joints in (("grasp_qpos", grasps.joints), ("pregrasp_qpos", grasps.pregrasp_joints),
                        ("squeeze_qpos", grasps.squeeze_joints)):
        assert d[key].shape == (N, 7 + J)
        np.testing.assert_array_equal(d[key][:, :3], grasps.wrist_pos)
        np.testing.assert_array_equal(d[key][:, 3:7], grasps.wrist_quat)
        np.testing.assert_array_equal(d[key][:, 7:], joints)
    assert tuple(d["joint_names"]) == joint_names  # the MJCF's qpos order
    assert d["grasp_index"].tolist() == list(range(N))
    for key in ("loss", "valid", "sim_success", "max_penetration_mm"):
        assert d[key].shape == (N,)


def test_qpos_drives_the_mjcf(tmp_path, joint_names):
    """An exported grasp_qpos is a valid qpos of the hand MJCF (root pose, then joints)."""
    res, grasps = _result_dir(tmp_path, joint_names)
    with np.load(export.export_results(res, tmp_path / "ex", format="npz")[0]) as z:
        qpos = z["grasp_qpos"][0]
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_HAND_PATH))
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    root = model.jnt_bodyid[0]
    np.testing.assert_allclose(data.xpos[root], grasps.wrist_pos[0], atol=1e-12)
    np.testing.assert_allclose(data.xquat[root], grasps.wrist_quat[0], atol=1e-12)
    for i, name in enumerate(joint_names):
        assert data.qpos[model.jnt_qposadr[model.joint(name).id]] == qpos[7 + i]


def test_per_grasp_files_and_filters(tmp_path, joint_names):
    res, grasps = _result_dir(tmp_path, joint_names)
    written = export.export_results(res, tmp_path / "ex", format="npz", per_grasp=True,
                                     only_valid=True)
    assert sorted(p.relative_to(tmp_path / "ex").as_posix() for p in written) == [
        "thing/00000.npz", "thing/00002.npz", "thing/00003.npz"]
    with np.load(written[1]) as z:
        assert z["grasp_qpos"].shape == (7 + J,) and z["obj_pose"].shape == (7,)
        assert int(z["grasp_index"]) == 2 and z["joint_names"].shape == (J,)
        np.testing.assert_array_equal(z["grasp_qpos"][7:], grasps.joints[2])
    ok = export.export_results(res, tmp_path / "ok", format="npz", only_success=True)
    with np.load(ok[0]) as z:
        assert z["grasp_index"].tolist() == [0, 2] and z["grasp_qpos"].shape == (2, 7 + J)


def test_cli(tmp_path, joint_names):
    res, _ = _result_dir(tmp_path, joint_names)
    with contextlib.redirect_stdout(io.StringIO()) as out:
        assert export.main([str(res), "--out", str(tmp_path / "ex"), "--format", "npz"]) == 0
    assert "1 files written" in out.getvalue()
    with contextlib.redirect_stderr(io.StringIO()) as err:
        assert export.main([str(tmp_path / "nowhere"), "--out", str(tmp_path / "ex"),
                            "--format", "npz"]) == 2
    assert err.getvalue().count("\n") == 1 and "not a sweep results folder" in err.getvalue()
    # the default (flat) needs the mesh the sweep read: this synthetic one does not exist
    with contextlib.redirect_stderr(io.StringIO()) as err:
        assert export.main([str(res), "--out", str(tmp_path / "flat")]) == 2
    assert err.getvalue().startswith("error: ") and "/data/thing.stl" in err.getvalue()
    with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(io.StringIO()):
        export.main([str(res), "--out", str(tmp_path / "ex"), "--per-grasp"])
    assert e.value.code == 2
