"""rerun-sdk recordings of a sweep: object, final grasps, contacts, loss curves, optimisation.

    rec = Recorder("sweep.rrd")                 # writes to the file, no viewer is spawned
    history = rec.history()                      # pass history.on_chunk to optimize(on_chunk=)
    rec.log_object("mug", hand, obj, grasps, history, config=config)
    rec.close()                                  # then: `rerun sweep.rrd`

Entity paths (all in the input mesh frame, metres), per object ``objects/<id>``:
  ``mesh``                                 the object (Mesh3D), static
  ``grasps/<g>/hand/{capsules,boxes,spheres}``  hand collision geoms at final grasp g, static
  ``grasps/<g>/contacts``                  hand samples within ``contact_threshold_m`` (Points3D)
  ``grasps/<g>/forces``                    contact-model normal forces on the object (Arrows3D,
                                           ``FORCE_SCALE`` m per N), static
  ``loss/grasps``, ``loss/best``           total loss of every grasp / the lowest, timeline
                                           ``step``
  ``optimisation/<g>/hand/...``            the hand of the first ``tracked`` grasps after every
                                           chunk of steps, timeline ``step``
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from graspd_jax import constants
from graspd_jax import contact as contact_lib
from graspd_jax import hand as hand_lib
from graspd_jax import params as params_lib

FORCE_SCALE = 0.01
"""Arrow length per newton of contact force, m/N."""
TRACKED = 4
"""Grasps per object whose optimisation is recorded over time."""
MAX_FINAL = 16
"""Most final grasps per object drawn."""
_COLORS = {"mesh": (180, 180, 190), "hand": (230, 170, 120), "track": (120, 170, 230),
           "contacts": (40, 200, 80), "forces": (220, 40, 40)}


@dataclass
class History:
    """The optimisation of the first ``tracked`` grasps, one entry per chunk of steps.

    Attributes:
      steps: (T,) steps done after each chunk.
      losses: T arrays (n,) of the batch's losses.
      wrist_pos: T arrays (k,3), internal (centred) frame. wrist_rot6d: T arrays (k,6).
      joint_logits: T arrays (k,J).
    """

    tracked: int = TRACKED
    steps: list = field(default_factory=list)
    losses: list = field(default_factory=list)
    wrist_pos: list = field(default_factory=list)
    wrist_rot6d: list = field(default_factory=list)
    joint_logits: list = field(default_factory=list)

    def on_chunk(self, steps_done: int, params: params_lib.GraspParams, losses) -> None:
        """The ``on_chunk`` callback of :func:`graspd_jax.optim.optimizer.optimize`."""
        k = self.tracked
        self.steps.append(int(steps_done))
        self.losses.append(np.asarray(losses, np.float64))
        self.wrist_pos.append(np.asarray(params.wrist_pos[:k], np.float64))
        self.wrist_rot6d.append(np.asarray(params.wrist_rot6d[:k], np.float64))
        self.joint_logits.append(np.asarray(params.joint_logits[:k], np.float64))


def _poses_from_params(hand, wrist_pos, rot6d, logits):
    p = params_lib.GraspParams(wrist_pos, rot6d, logits, None, None)
    return hand_lib.geom_poses(hand, params_lib.qpos(hand, p))


@jax.jit
def _poses_from_params_batch(hand, wrist_pos, rot6d, logits):
    return jax.vmap(partial(_poses_from_params, hand))(wrist_pos, rot6d, logits)


def _contacts_one(hand, sdf, qpos, stiffness):
    pts, normals = hand_lib.surface_points(hand, qpos)
    c = contact_lib.contacts(sdf, pts, normals, dilation=jnp.zeros(()), leak=jnp.zeros(()),
                             stiffness=stiffness)
    xpos, xmat = hand_lib.geom_poses(hand, qpos)
    return xpos, xmat, c.points, c.dist, c.normals, c.force


@jax.jit
def _final_batch(hand, sdf, qpos, stiffness):
    return jax.vmap(lambda q: _contacts_one(hand, sdf, q, stiffness))(qpos)


def geom_primitives(hand: hand_lib.Hand, xpos: np.ndarray, xmat: np.ndarray) -> dict:
    """The hand's collision geoms at one pose as rerun primitives (numpy).

    Args:
      hand: the hand (``geom_type``, ``geom_size`` in MuJoCo's convention).
      xpos: (G,3) geom centres. xmat: (G,3,3) geom orientations.

    Returns:
      {"capsules": {translations (C,3), lengths (C,), radii (C,), quaternions (C,4) xyzw},
       "boxes": {centers (B,3), half_sizes (B,3), quaternions (B,4)},
       "spheres": {centers (S,3), half_sizes (S,3), quaternions (S,4)}}, present types only.
      MuJoCo capsules are centred with half-length ``size[1]`` along local z; rerun's run
      from their local origin to ``length`` along z, so the origin is the ``-z`` end.
      Ellipsoids use ``size`` as half-axes; any other type is drawn as a sphere of radius
      ``size[0]``.
    """
    gt = mujoco.mjtGeom
    types = np.asarray(hand.geom_type)
    size = np.asarray(hand.geom_size, np.float64)
    xpos = np.asarray(xpos, np.float64)
    xmat = np.asarray(xmat, np.float64)
    quat = Rotation.from_matrix(xmat).as_quat()  # xyzw
    out = {}
    cap = types == gt.mjGEOM_CAPSULE
    if cap.any():
        half = size[cap, 1]
        axis = xmat[cap][:, :, 2]
        out["capsules"] = dict(translations=xpos[cap] - axis * half[:, None], lengths=2 * half,
                               radii=size[cap, 0], quaternions=quat[cap])
    box = types == gt.mjGEOM_BOX
    if box.any():
        out["boxes"] = dict(centers=xpos[box], half_sizes=size[box], quaternions=quat[box])
    rest = ~(cap | box)
    if rest.any():
        ell = types[rest] == gt.mjGEOM_ELLIPSOID
        half_sizes = np.where(ell[:, None], size[rest], size[rest][:, :1])
        out["spheres"] = dict(centers=xpos[rest], half_sizes=half_sizes, quaternions=quat[rest])
    return out


def geom_archetypes(hand: hand_lib.Hand, xpos: np.ndarray, xmat: np.ndarray,
                    color=_COLORS["hand"]) -> dict:
    """:func:`geom_primitives` as rerun archetypes (Capsules3D, Boxes3D, Ellipsoids3D)."""
    import rerun as rr

    kinds = {"capsules": rr.Capsules3D, "boxes": rr.Boxes3D, "spheres": rr.Ellipsoids3D}
    out = {}
    for name, fields in geom_primitives(hand, xpos, xmat).items():
        extra = {} if name == "capsules" else {"fill_mode": "solid"}
        out[name] = kinds[name](**fields, colors=color, **extra)
    return out


class Recorder:
    """A rerun recording written to ``path`` (see the module docstring for its entities)."""

    def __init__(self, path: str | os.PathLike, *, tracked: int = TRACKED,
                 max_final: int = MAX_FINAL, application_id: str = "graspd_jax"):
        import rerun as rr

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tracked = tracked
        self.max_final = max_final
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(self.path))
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def history(self) -> History:
        """A fresh history to collect one object's optimisation."""
        return History(tracked=self.tracked)

    def log_object(self, object_id: str, hand: hand_lib.Hand, obj, grasps,
                   history: History | None = None, *, config=None, eval_config=None) -> None:
        """Logs one object, its final grasps and (if given) its optimisation history.

        Args:
          object_id: the entity name under ``objects/``.
          hand: the hand. obj: the GraspObject. grasps: its Grasps (input mesh frame).
          history: the History filled during ``optimize``.
          config: the optimiser Config (contact stiffness for the force arrows).
          eval_config: the EvalConfig (contact threshold).
        """
        import rerun as rr

        rec = self.rec
        base = f"objects/{rr.escape_entity_path_part(object_id)}"
        mesh = obj.mesh
        offset = np.asarray(mesh.offset, np.float64)
        stiffness = config.contact.stiffness if config is not None else 1000.0
        threshold = (eval_config.contact_threshold_m if eval_config is not None
                     else constants.CONTACT_THRESHOLD_M)
        rec.log(f"{base}/mesh", rr.Mesh3D(vertex_positions=mesh.vertices + offset,
                                          triangle_indices=mesh.faces,
                                          albedo_factor=_COLORS["mesh"]), static=True)
        k = min(len(grasps), self.max_final)
        qpos = np.concatenate([grasps.wrist_pos[:k] - offset, grasps.wrist_quat[:k],
                               grasps.joints[:k]], axis=1)
        qpos = np.nan_to_num(qpos, nan=0.0, posinf=0.0, neginf=0.0)
        xpos, xmat, pts, dist, normals, force = (np.asarray(a, np.float64) for a in _final_batch(
            hand, obj.sdf, jnp.asarray(qpos, jnp.float32), jnp.asarray(stiffness, jnp.float32)))
        for g in range(k):
            gb = f"{base}/grasps/{g:03d}"
            for name, arch in geom_archetypes(hand, xpos[g] + offset, xmat[g]).items():
                rec.log(f"{gb}/hand/{name}", arch, static=True)
            near = np.abs(dist[g]) <= threshold
            rec.log(f"{gb}/contacts", rr.Points3D(pts[g][near] + offset, radii=0.001,
                                                  colors=_COLORS["contacts"]), static=True)
            push = force[g] > 0
            rec.log(f"{gb}/forces", rr.Arrows3D(
                origins=pts[g][push] + offset,
                vectors=-normals[g][push] * force[g][push, None] * FORCE_SCALE,
                colors=_COLORS["forces"]), static=True)
        if history is None or not history.steps:
            return
        for t, step in enumerate(history.steps):
            rec.set_time("step", sequence=step)
            losses = history.losses[t]
            rec.log(f"{base}/loss/grasps", rr.Scalars(losses))
            finite = losses[np.isfinite(losses)]
            if finite.size:
                rec.log(f"{base}/loss/best", rr.Scalars(np.min(finite, keepdims=True)))
            txpos, txmat = (np.asarray(a, np.float64) for a in _poses_from_params_batch(
                hand, jnp.asarray(history.wrist_pos[t], jnp.float32),
                jnp.asarray(history.wrist_rot6d[t], jnp.float32),
                jnp.asarray(history.joint_logits[t], jnp.float32)))
            for g in range(txpos.shape[0]):
                for name, arch in geom_archetypes(hand, txpos[g] + offset, txmat[g],
                                                  color=_COLORS["track"]).items():
                    rec.log(f"{base}/optimisation/{g:03d}/hand/{name}", arch)
        rec.reset_time()

    def close(self) -> None:
        """Flushes and closes the file."""
        self.rec.flush()
        self.rec.disconnect()


def entity_paths(path: str | os.PathLike) -> set[str]:
    """Entity paths in a recording file (reads it back with ``rerun.chunk.RrdReader``)."""
    from rerun.chunk import RrdReader

    store = RrdReader(str(path)).store()
    return {chunk.entity_path for chunk in store.stream()}
