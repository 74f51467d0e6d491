"""Liu et al. 2020 ("Deep Differentiable Grasp Planner", §IV): the loss terms of ONE grasp
and the labelled grasp points, for the planner and the learning code alike.

    L = exp(-Q1) + c_coll L_coll + c_self L_self + c_guide L_guide        (Table I: 1, 1, 0.1)

`terms` is the one implementation of the four terms (lengths in units of
`LiuConfig.length_unit`); the planner weighs them through the registry (`q1` = exp(-Q1
upper bound), `coll`, `self_liu`, `guide`: the `config.LossWeights` fields) and
`learning.liu_terms` returns them under the paper's names (`q1` the bound itself, `exp_q1`,
`coll`, `self`, `guide`). The generalized Q1 bounds are `objectives.q1`.

* `l_coll` (§C): gripper sample points inside the object, sum_p min(d_p, 0)^2. The printed
  formula, exp(-beta min[d, 0]^2), is garbled: as written it decreases with penetration and is
  1 without it; the text asks for a monotonic penetration penalty, which is the square of the
  penetration depth (zero without penetration, C^1 at d = 0). Weighting is left to c_coll.
* `l_self` (§D): gripper sample points of one link inside another link,
  sum_p sum_l max(0, -sdf_l(p)), over the links l that MuJoCo's collision filter lets collide
  with the point's link (`Hand.link_exclusion`: not the link itself, nor bodies of one weld,
  parent/child weld bodies, `<exclude>` pairs, or non-matching contype/conaffinity). The paper's
  "-sum max(d, 0)" has its sign garbled; this is the penetration depth, linear as printed. Our
  links are unions of convex primitives and convex hulls, so `hand.link_sdf` replaces the
  convex-hull H-representation distance.
* `l_guide` (§E): sum_i d_i^2 over the labelled grasp points, pulling every grasp point onto
  the object's surface so force closure (Q1 > 0) can appear.

Grasp points: `models/shadow_hand/grasp_points.json` (labels, body, position and outward
normal in the body frame). `load_grasp_points` reads it; `grasp_point_frames` maps the points
to world using the collision-geom poses of `hand.geom_poses`.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from graspd_jax import hand as hand_lib
from graspd_jax import numerics
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import LiuConfig
from graspd_jax.objectives import q1 as q1_lib
from graspd_jax.objectives import registry
from graspd_jax.objectives.registry import Context

METHOD = "Liu 2020"
TERM_NAMES = ("q1", "coll", "self", "guide")
"""The keys of `terms`, the paper's names."""

# --------------------------------------------------------------------------------------------
# Loss terms
# --------------------------------------------------------------------------------------------


def l_coll(hand_points_obj_dist: jax.Array) -> jax.Array:
    """L_coll: squared penetration of gripper sample points into the object.

    Args:
      hand_points_obj_dist: (P,) object signed distance at each gripper sample point, m
        (negative inside the object).

    Returns:
      () sum_p min(d_p, 0)^2, m^2. Zero (with zero gradient) when nothing penetrates.
    """
    with jax.named_scope("l_coll"):
        return jnp.sum(jnp.square(jnp.minimum(hand_points_obj_dist, 0.0)))


def link_exclusion_mask(hand: hand_lib.Hand) -> np.ndarray:
    """(L, L) bool: True where link j is ignored for the points of link i (the body pairs
    MuJoCo's collision filter skips); see `Hand.link_exclusion`, computed once by
    `load_hand`."""
    if hand.link_exclusion is None:
        raise ValueError(f"{hand.path}: hand has no link_exclusion mask (use load_hand)")
    return hand.link_exclusion


def l_self(
    hand: hand_lib.Hand,
    xpos: jax.Array,
    xmat: jax.Array,
    points: jax.Array,
    point_link: jax.Array,
) -> jax.Array:
    """L_self: depth of gripper sample points inside non-adjacent links of the same hand.

    Args:
      hand: the hand (its `link_parent` defines adjacency).
      xpos: (G, 3) collision geom positions (`hand.geom_poses`).
      xmat: (G, 3, 3) collision geom orientations.
      points: (P, 3) world gripper sample points.
      point_link: (P,) int link index of each point.

    Returns:
      () sum over points p and links l not excluded for p's link (`link_exclusion_mask`:
      the pairs MuJoCo's collision filter skips) of
      max(0, -sdf_l(p)), m.
    """
    with jax.named_scope("l_self"):
        dist = hand_lib.link_sdf(hand, xpos, xmat, points)  # (P, L)
        excluded = jnp.asarray(link_exclusion_mask(hand))[point_link]  # (P, L)
        depth = jnp.maximum(0.0, -dist)
        return jnp.sum(jnp.where(excluded, 0.0, depth))


def l_guide(
    grasp_points: jax.Array,
    obj_dist: jax.Array,
    obj_normals: jax.Array,
    hand_normals: jax.Array,
) -> jax.Array:
    """L_guide: sum of squared distances of the grasp points to the object surface.

    The points and normals are accepted so every grasp-point term takes the same arguments as
    `q1.q1_upper_bound`; the paper's L_guide depends on the distances only.

    Args:
      grasp_points: (N, 3) grasp points (unused, see above).
      obj_dist: (N,) object signed distance at the grasp points, m.
      obj_normals: (N, 3) object normals (unused).
      hand_normals: (N, 3) hand normals (unused).

    Returns:
      () sum_i d_i^2, m^2; zero exactly when every grasp point is on the surface.
    """
    del grasp_points, obj_normals, hand_normals
    with jax.named_scope("l_guide"):
        return jnp.sum(jnp.square(obj_dist))


# --------------------------------------------------------------------------------------------
# Grasp points
# --------------------------------------------------------------------------------------------


def read_grasp_points(path: Path) -> tuple[list[str], list[str], np.ndarray, np.ndarray]:
    """(labels, bodies, pos (N,3), normals (N,3)) of a grasp point JSON; ValueError "<path>:
    <reason>" (one line) when it is malformed."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read the grasp point file ({str(e).splitlines()[0]})"
                         ) from None
    try:
        entries = doc["points"]
        labels = [str(e["label"]) for e in entries]
        bodies = [str(e["body"]) for e in entries]
        pos = np.array([e["pos"] for e in entries], np.float64).reshape(-1, 3)
        nrm = np.array([e["normal"] for e in entries], np.float64).reshape(-1, 3)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: malformed grasp point file ({e})") from None
    if len(set(labels)) != len(labels):
        raise ValueError(f"{path}: duplicate grasp point labels")
    lengths = np.linalg.norm(nrm, axis=1)
    if not np.all(np.abs(lengths - 1.0) < 1e-3):
        raise ValueError(f"{path}: grasp point normals must be unit vectors")
    return labels, bodies, pos, nrm / lengths[:, None]


def load_grasp_points(
    hand: hand_lib.Hand, path: str | Path | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """Labelled grasp points of a hand, in body frames.

    Args:
      hand: the hand (its MJCF `hand.path` resolves the body names).
      path: JSON file; default the hand's `grasp_points_path` (``hand.toml``
        [grasp_points]; a hand without one has no grasp points: ValueError).

    Returns:
      body_index (N,) int32 MuJoCo body ids (index `mjx.Data.xpos` / `xmat`), local_pos (N, 3)
      and local_normal (N, 3) float64 in the body frame (unit normals), labels (N,).

    Raises:
      ValueError: "<path>: <reason>" for a malformed file or a body the hand does not have.
    """
    path = Path(_default_points(hand) if path is None else path)
    labels, bodies, pos, nrm = read_grasp_points(path)
    m = _mj_model(hand.path)
    ids = []
    for b in bodies:
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)
        if bid < 0:
            raise ValueError(f"{path}: body '{b}' is not in {hand.path}")
        ids.append(bid)
    return np.asarray(ids, np.int32), pos, nrm, tuple(labels)


def has_grasp_points(hand: hand_lib.Hand) -> bool:
    """Whether the hand's description names a grasp point file (``[grasp_points] file``)."""
    return bool(hand.grasp_points_path)


def _default_points(hand: hand_lib.Hand) -> Path:
    """The hand's grasp points (``hand.toml`` [grasp_points]); no fallback to another hand's."""
    if not hand.grasp_points_path:
        raise ValueError(f"{hand.path}: the hand has no grasp points (hand.toml [grasp_points] "
                         "file)")
    return Path(hand.grasp_points_path)


@functools.lru_cache(maxsize=8)
def _mj_model(mjcf_path: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(mjcf_path)


@functools.lru_cache(maxsize=8)
def _geom_frame_points(mjcf_path: str, geom_ids: tuple[int, ...], path: str):
    """Grasp points re-expressed in the frame of a collision geom of their body.

    Returns (geom index into our geoms (N,), pos (N,3), normal (N,3) in that geom's frame).
    The geom chosen is the body's collision geom whose origin is nearest the point.
    """
    m = _mj_model(mjcf_path)
    labels, bodies, pos, nrm = read_grasp_points(Path(path))
    geom_ids = np.asarray(geom_ids)
    out_g, out_p, out_n = [], [], []
    for label, b, p, n in zip(labels, bodies, pos, nrm):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)
        mine = np.flatnonzero(m.geom_bodyid[geom_ids] == bid)
        if bid < 0 or mine.size == 0:
            raise ValueError(f"{path}: grasp point '{label}': body '{b}' has no collision geom")
        g = mine[np.argmin(np.linalg.norm(m.geom_pos[geom_ids[mine]] - p, axis=1))]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[geom_ids[g]])
        rot = rot.reshape(3, 3)  # geom frame -> body frame
        out_g.append(g)
        out_p.append(rot.T @ (p - m.geom_pos[geom_ids[g]]))
        out_n.append(rot.T @ n)
    return np.asarray(out_g, np.int32), np.asarray(out_p), np.asarray(out_n)


def grasp_point_frames(
    hand: hand_lib.Hand,
    xpos: jax.Array,
    xmat: jax.Array,
    path: str | Path | None = None,
) -> tuple[jax.Array, jax.Array]:
    """World positions and outward normals of the labelled grasp points.

    Args:
      hand: the hand (concrete: its geom ids fix the constants, as in `hand.link_sdf`).
      xpos: (G, 3) collision geom positions (`hand.geom_poses`).
      xmat: (G, 3, 3) collision geom orientations.
      path: grasp point JSON; default the hand's (`load_grasp_points`).

    Returns:
      points (N, 3) and normals (N, 3), world frame, in the file's order.
    """
    path = str(Path(_default_points(hand) if path is None else path).resolve())
    geom_ids = tuple(int(g) for g in np.asarray(hand.geom_ids))
    gidx, local_p, local_n = _geom_frame_points(hand.path, geom_ids, path)
    with jax.named_scope("grasp_point_frames"):
        rot = xmat[gidx]  # (N, 3, 3)
        pts = jnp.einsum("nab,nb->na", rot, jnp.asarray(local_p, xpos.dtype)) + xpos[gidx]
        nrm = jnp.einsum("nab,nb->na", rot, jnp.asarray(local_n, xpos.dtype))
        return pts, nrm


# --------------------------------------------------------------------------------------------
# The terms
# --------------------------------------------------------------------------------------------


def terms(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, hs, lc: LiuConfig,
          which: tuple[str, ...] = TERM_NAMES) -> dict[str, jax.Array]:
    """The unweighted terms of one grasp named in `which` (of `TERM_NAMES`): "q1" the Q1
    upper bound itself, "coll" L_coll, "self" L_self, "guide" L_guide, lengths in units of
    `lc.length_unit` (torques scaled by `lc.torque_scale`).

    Args:
      hand: the hand (concrete: its grasp points and link exclusions are constants).
      obj: the object SDF, object frame.
      hs: the grasp's `losses.HandState`.
      lc: the terms' parameters.
      which: the terms to compute (q1 and guide share the grasp points' SDF lookups).
    """
    out: dict[str, jax.Array] = {}
    unit = lc.length_unit
    if "q1" in which or "guide" in which:
        gp, gn = grasp_point_frames(hand, hs.geom_pos, hs.geom_mat)
        gd, gg = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj, x))(gp)
        g_normals = numerics.safe_normalize(gg)
    if "q1" in which:
        out["q1"] = q1_lib.q1_upper_bound(
            gp / unit,
            gn,
            gd / unit,
            g_normals,
            mu=lc.mu,
            alpha=lc.alpha,
            beta=lc.beta,
            metric_m=lc.metric_m,
            num_directions=lc.num_directions,
            torque_scale=lc.torque_scale * unit,
        )
    if "coll" in which:
        d = jax.vmap(lambda x: sdf_lib.sdf_value(obj, x))(hs.points)
        out["coll"] = l_coll(d / unit)
    if "self" in which:
        out["self"] = l_self(hand, hs.geom_pos, hs.geom_mat, hs.points, hand.point_link) / unit
    if "guide" in which:
        out["guide"] = l_guide(gp / unit, gd / unit, g_normals, gn)
    return out


# The planner's terms: the weights q1, coll, self_liu, guide of `config.LossWeights`. The four
# share one `terms` call per grasp (the terms with non-zero weight).
_PLANNER_KEYS = {"q1": "q1", "coll": "coll", "self_liu": "self", "guide": "guide"}


def _planner_terms(ctx: Context) -> dict[str, jax.Array]:
    def build():
        w = ctx.config.weights
        which = tuple(key for name, key in _PLANNER_KEYS.items() if getattr(w, name) > 0
                      and (name != "guide" or has_grasp_points(ctx.hand)))
        return terms(ctx.hand, ctx.obj, ctx.hs, ctx.config.liu, which=which)

    return ctx.memo("liu2020", build)


@registry.term("q1", METHOD)
def q1(ctx: Context) -> jax.Array:
    """exp(-Q1 upper bound) on the labelled grasp points (1 without force closure)."""
    return jnp.exp(-_planner_terms(ctx)["q1"])


@registry.term("coll", METHOD)
def coll(ctx: Context) -> jax.Array:
    """L_coll, length_unit^2."""
    return _planner_terms(ctx)["coll"]


@registry.term("self_liu", METHOD)
def self_liu(ctx: Context) -> jax.Array:
    """L_self, length_unit."""
    return _planner_terms(ctx)["self"]


@registry.term("guide", METHOD, available=has_grasp_points)
def guide(ctx: Context) -> jax.Array:
    """L_guide, length_unit^2 (skipped for a hand without grasp points)."""
    return _planner_terms(ctx)["guide"]
