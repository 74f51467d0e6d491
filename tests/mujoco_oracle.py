"""MuJoCo C as the kinematics oracle of the tests: geom poses at given qpos."""

from __future__ import annotations

import mujoco
import numpy as np


def geom_poses(model: mujoco.MjModel, geom_ids, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, G, 3) positions and (n, G, 3, 3) orientations of the geoms `geom_ids` (G,) after
    `mj_kinematics` at each row of `qpos` (n, nq)."""
    data = mujoco.MjData(model)
    ids = np.asarray(geom_ids)
    xpos, xmat = [], []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        xpos.append(data.geom_xpos[ids].copy())
        xmat.append(data.geom_xmat[ids].reshape(-1, 3, 3).copy())
    return np.stack(xpos), np.stack(xmat)
