"""viz: hand primitives vs MuJoCo C, and a recording that reads back with its entities.

No optimiser here: the grasps and the optimisation history are built by hand.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from graspd_jax import hand as hand_lib
from graspd_jax import params as params_lib
from graspd_jax import viz
from graspd_jax.objects import load_object
from graspd_jax.optim.optimizer import Grasps


@pytest.fixture(scope="module")
def hand():
    return hand_lib.load_hand(num_points=256)


@pytest.fixture(scope="module")
def obj(tmp_path_factory):
    path = tmp_path_factory.mktemp("viz") / "box.obj"
    box = trimesh.creation.box(extents=[0.04, 0.05, 0.06])
    box.apply_translation([0.1, -0.2, 0.3])  # input frame != internal frame
    box.export(path)
    return load_object(path, resolution=16, num_surface=64)


def _qpos(hand, pos, quat):
    return np.concatenate([pos, quat, np.asarray(hand_lib.default_open_joints(hand))])


def test_primitives_match_mujoco_geoms(hand):
    model = mujoco.MjModel.from_xml_path(hand.path)
    data = mujoco.MjData(model)
    quat = Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_quat(scalar_first=True)
    data.qpos[:] = _qpos(hand, np.array([0.01, 0.02, -0.03]), quat)
    mujoco.mj_kinematics(model, data)
    ids = np.asarray(hand.geom_ids)
    xpos = data.geom_xpos[ids]
    xmat = data.geom_xmat[ids].reshape(-1, 3, 3)
    prims = viz.geom_primitives(hand, xpos, xmat)
    types = np.asarray(hand.geom_type)
    size = np.asarray(hand.geom_size)
    cap = types == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert cap.sum() == len(prims["capsules"]["lengths"]) > 0
    c = prims["capsules"]
    rot = Rotation.from_quat(c["quaternions"]).as_matrix()
    start = c["translations"]
    end = start + rot[:, :, 2] * c["lengths"][:, None]
    axis = xmat[cap][:, :, 2]
    np.testing.assert_allclose(start, xpos[cap] - axis * size[cap, 1:2], atol=1e-12)
    np.testing.assert_allclose(end, xpos[cap] + axis * size[cap, 1:2], atol=1e-9)
    np.testing.assert_allclose(c["radii"], size[cap, 0])
    box = types == mujoco.mjtGeom.mjGEOM_BOX
    if box.any():
        b = prims["boxes"]
        np.testing.assert_allclose(b["centers"], xpos[box])
        np.testing.assert_allclose(b["half_sizes"], size[box])
        np.testing.assert_allclose(Rotation.from_quat(b["quaternions"]).as_matrix(), xmat[box],
                                   atol=1e-9)
    counted = sum(len(next(iter(p.values()))) for p in prims.values())
    assert counted == len(ids)


def _grasps(hand, obj, n):
    offset = np.asarray(obj.mesh.offset)
    pos = offset + np.array([[0.0, 0.09, 0.0]]) + 0.01 * np.arange(n)[:, None]
    pos[0] = offset  # the first grasp sits inside the object: contacts and forces
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    q = np.tile(np.asarray(hand_lib.default_open_joints(hand)), (n, 1))
    return Grasps(wrist_pos=pos, wrist_quat=quat, joints=q, pregrasp_joints=q,
                  squeeze_joints=q, loss=np.arange(n, dtype=float), terms={},
                  valid=np.ones(n, bool), joint_names=hand.joint_names)


def _history(hand, grasps, obj, steps):
    """A history of `steps` chunks moving the wrist towards the final grasps."""
    h = viz.History(tracked=2)
    n = len(grasps)
    rot6d = np.tile([1.0, 0, 0, 0, 1, 0], (n, 1))
    logits = np.asarray(params_lib.joint_logits_from(hand, grasps.joints[0]))
    for t in range(steps):
        pos = grasps.wrist_pos - obj.mesh.offset + 0.02 * (steps - 1 - t)
        p = params_lib.GraspParams(pos, rot6d, np.tile(logits, (n, 1)), None, None)
        h.on_chunk(10 * (t + 1), p, np.linspace(1.0, 2.0, n) / (t + 1))
    return h


def test_recording_reads_back(hand, obj, tmp_path):
    from rerun.chunk import RrdReader

    grasps = _grasps(hand, obj, 3)
    history = _history(hand, grasps, obj, steps=3)
    assert history.steps == [10, 20, 30] and history.wrist_pos[0].shape == (2, 3)
    path = tmp_path / "sub" / "rec.rrd"
    rec = viz.Recorder(path, max_final=2)
    rec.log_object("my box", hand, obj, grasps, history)
    rec.log_object("second", hand, obj, grasps)  # no history: final grasps only
    rec.close()
    paths = viz.entity_paths(path)
    base = "/objects/my\\ box"  # rerun escapes the space
    for sub in ("mesh", "grasps/000/hand/capsules", "grasps/000/contacts", "grasps/000/forces",
                "grasps/001/hand/capsules", "loss/grasps", "loss/best",
                "optimisation/000/hand/capsules", "optimisation/001/hand/boxes"):
        assert f"{base}/{sub}" in paths, sub
    assert f"{base}/grasps/002/hand/capsules" not in paths  # max_final
    assert "/objects/second/mesh" in paths and "/objects/second/loss/grasps" not in paths
    rows = {}
    for chunk in RrdReader(str(path)).store().stream():
        rows.setdefault(chunk.entity_path, []).append(chunk)
    track = rows[f"{base}/optimisation/000/hand/capsules"]
    assert sum(c.num_rows for c in track) == 3 and "step" in track[0].timeline_names
    assert sum(c.num_rows for c in rows[f"{base}/loss/grasps"]) == 3
    assert all(c.is_static for c in rows[f"{base}/mesh"])
