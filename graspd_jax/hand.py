"""The hand: an MJCF with a free root joint and hinge finger joints, in MJX.

``load_hand`` reads the MJCF with MuJoCo, puts it in MJX and samples fixed surface points on
its collision primitives. The functions below are for one hand pose, unjitted; callers
jit/vmap them. qpos layout: ``[wrist_pos (3), wrist_quat wxyz (4), joints (J)]``.

Links are the bodies that own collision geoms, in body order. ``finger_of_link`` numbers the
kinematic chains that leave the rigid root assembly: 0 for the root assembly (wrist, palm),
then 1, 2, ... in body order of the first jointed body of each chain. For the Shadow Hand this
gives 1 FF, 2 MF, 3 RF, 4 LF, 5 TH.
"""

import dataclasses
import hashlib
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from graspd_jax import geometry

DEFAULT_HAND_PATH = (
    Path(__file__).resolve().parent / "models" / "shadow_hand" / "shadow_hand.xml"
)

# Palm reference in the root (rh_wrist) frame of the bundled Shadow Hand: the centre of the
# palm's inner face (faces of the palm boxes rh_palm_front / rh_palm_ff_pad at palm-frame
# y = -0.012; palm frame = root + (0, 0, 0.034); mid-height of rh_palm_front, z 0.038 in the
# palm frame; x on the MF/RF midline) and the outward palm normal. See models/shadow_hand.
PALM_CENTER_LOCAL = np.array([0.0, -0.012, 0.072])
PALM_NORMAL_LOCAL = np.array([0.0, -1.0, 0.0])

MIN_POINTS_PER_GEOM = 4
_OVERSAMPLE = 16  # candidates per kept point for farthest-point sampling

# Relaxed, slightly open posture of the Shadow Hand, by joint name without the "rh_"/"lh_"
# prefix (rad): fingers a little flexed, thumb abducted and partly opposed.
_SHADOW_OPEN = {
    "FFJ4": 0.0, "FFJ3": 0.25, "FFJ2": 0.25, "FFJ1": 0.15,
    "MFJ4": 0.0, "MFJ3": 0.25, "MFJ2": 0.25, "MFJ1": 0.15,
    "RFJ4": 0.0, "RFJ3": 0.25, "RFJ2": 0.25, "RFJ1": 0.15,
    "LFJ5": 0.1, "LFJ4": 0.0, "LFJ3": 0.25, "LFJ2": 0.25, "LFJ1": 0.15,
    "THJ5": 0.4, "THJ4": 0.9, "THJ3": 0.0, "THJ2": 0.0, "THJ1": 0.2,
}  # fmt: skip
_GENERIC_OPEN_FRACTION = 0.15  # other hands: this fraction of the way from straight to upper


class _StaticArray:
    """Hashable, content-compared wrapper for a static numpy array in pytree metadata."""

    __slots__ = ("array", "_key")

    def __init__(self, array: np.ndarray):
        self.array = array
        self._key = (zlib.crc32(np.ascontiguousarray(array).tobytes()), array.dtype, array.shape)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _StaticArray) and (
            self.array is other.array
            or (self._key == other._key and np.array_equal(self.array, other.array))
        )


@dataclass(frozen=True)
class Hand:
    """A hand model with its surface samples. P points, G collision geoms, L links, J joints.

    Attributes:
      model: MJX model of the hand (free root joint first).
      lower: (J,) finger joint lower limits, rad.
      upper: (J,) finger joint upper limits, rad.
      points_local: (P, 3) surface samples, in their geom's frame.
      normals_local: (P, 3) outward unit normals, geom frame.
      point_geom: static (P,) int32 index into our geoms (0..G-1); points are grouped by geom.
      point_link: static (P,) int32 index into links (0..L-1).
      point_area: (P,) m^2 of surface each sample stands for.
      geom_ids: static (G,) int32 MuJoCo geom ids of the collision geoms.
      geom_type: static (G,) int mujoco.mjtGeom values (capsule, box, sphere).
      geom_size: (G, 3) MuJoCo geom_size.
      geom_link: static (G,) int32 link index of each geom.
      geom_point_start: static (G+1,) the points of geom g are
        ``geom_point_start[g]:geom_point_start[g+1]``.
      link_parent: static (L,) parent link index, -1 for the root link.
      joint_names: static (J,) finger joint names in qpos order.
      link_names: static (L,) body names.
      finger_of_link: static (L,) 0 palm/wrist, then one number per finger chain.
      path: static MJCF file path.
      sha256: static hash of the MJCF file.
      link_exclusion: static (L, L) bool, True where link j is ignored for the self-collision
        of link i's points (itself, parent/children, pairs overlapping in the straight pose).
    """

    model: mjx.Model
    lower: jax.Array
    upper: jax.Array
    points_local: jax.Array
    normals_local: jax.Array
    point_geom: np.ndarray = field(metadata=dict(static=True))
    point_link: np.ndarray = field(metadata=dict(static=True))
    point_area: jax.Array
    geom_ids: np.ndarray = field(metadata=dict(static=True))
    geom_type: np.ndarray = field(metadata=dict(static=True))
    geom_size: jax.Array
    geom_link: np.ndarray = field(metadata=dict(static=True))
    geom_point_start: tuple[int, ...] = field(metadata=dict(static=True))
    link_parent: tuple[int, ...] = field(metadata=dict(static=True))
    joint_names: tuple[str, ...] = field(metadata=dict(static=True))
    link_names: tuple[str, ...] = field(metadata=dict(static=True))
    finger_of_link: tuple[int, ...] = field(metadata=dict(static=True))
    path: str = field(metadata=dict(static=True))
    sha256: str = field(metadata=dict(static=True))
    link_exclusion: np.ndarray | None = field(default=None, metadata=dict(static=True))

    @property
    def num_joints(self) -> int:
        """J, the number of finger joints."""
        return len(self.joint_names)

    @property
    def num_links(self) -> int:
        """L, the number of links."""
        return len(self.link_names)


_DATA_FIELDS = tuple(f.name for f in dataclasses.fields(Hand) if not f.metadata.get("static"))
_STATIC_FIELDS = tuple(f.name for f in dataclasses.fields(Hand) if f.metadata.get("static"))


def _flatten_with_keys(hand: Hand):
    children = tuple((jax.tree_util.GetAttrKey(n), getattr(hand, n)) for n in _DATA_FIELDS)
    meta = tuple(
        _StaticArray(v) if isinstance(v, np.ndarray) else v
        for v in (getattr(hand, n) for n in _STATIC_FIELDS)
    )
    return children, meta


def _unflatten(meta, children) -> Hand:
    static = {
        n: (m.array if isinstance(m, _StaticArray) else m) for n, m in zip(_STATIC_FIELDS, meta)
    }
    return Hand(**dict(zip(_DATA_FIELDS, children)), **static)


jax.tree_util.register_pytree_with_keys(Hand, _flatten_with_keys, _unflatten)


def _allocate_points(areas: np.ndarray, total: int, minimum: int) -> np.ndarray:
    """Points per geom: proportional to area (largest remainder), at least ``minimum`` each."""
    quota = total * areas / areas.sum()
    counts = np.maximum(np.floor(quota).astype(np.int64), minimum)
    while counts.sum() < total:
        counts[np.argmax(quota - counts)] += 1
    while counts.sum() > total:
        slack = np.where(counts > minimum, quota - counts, np.inf)
        counts[np.argmin(slack)] -= 1
    return counts


def _finger_roots(m: mujoco.MjModel, root: int) -> dict[int, int]:
    """Map body id -> finger number (0 for the jointless root assembly)."""
    finger = {root: 0}
    roots: list[int] = []
    for b in range(root + 1, m.nbody):
        parent = int(m.body_parentid[b])
        if finger.get(parent, 0) == 0 and m.body_jntnum[b] > 0:
            roots.append(b)
            finger[b] = len(roots)
        else:
            finger[b] = finger.get(parent, 0)
    return finger


def load_hand(path=None, *, num_points: int = 1024, seed: int = 0) -> Hand:
    """Load an MJCF hand, put it in MJX and sample its collision surfaces.

    Args:
      path: MJCF file; default DEFAULT_HAND_PATH (the bundled Shadow Hand). The first joint
        must be a free joint on the root body; every other joint a limited hinge. Collision
        geoms (contype or conaffinity non-zero) must be spheres, capsules or boxes.
      num_points: P, total surface samples, split over geoms in proportion to area.
      seed: seed of the (deterministic) surface sampling.

    Returns:
      Hand.

    Raises:
      ValueError: "<path>: <reason>" when the file is missing or the model does not fit.
    """
    path = Path(DEFAULT_HAND_PATH if path is None else path).resolve()
    if not path.is_file():
        raise ValueError(f"{path}: no such MJCF file")
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except Exception as e:  # mujoco raises ValueError with a multi-line message
        raise ValueError(f"{path}: MuJoCo could not load it: {str(e).splitlines()[0]}") from e

    if m.njnt == 0 or m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
        raise ValueError(f"{path}: the first joint must be a free joint on the hand's root body")
    root = int(m.jnt_bodyid[0])
    if m.body_parentid[root] != 0:
        raise ValueError(f"{path}: the free joint must be on a body that is a child of world")
    joint_ids = list(range(1, m.njnt))
    for j in joint_ids:
        name = m.joint(j).name
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"{path}: joint '{name}' is not a hinge (only finger hinges allowed)")
        if not m.jnt_limited[j]:
            raise ValueError(f"{path}: hinge joint '{name}' has no range")
    joint_ids.sort(key=lambda j: int(m.jnt_qposadr[j]))
    if m.nq != 7 + len(joint_ids):
        raise ValueError(f"{path}: nq = {m.nq}, expected 7 + {len(joint_ids)} hinge joints")

    collide = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    in_hand = m.body_rootid[m.geom_bodyid] == root
    geom_ids = np.flatnonzero(collide & in_hand)
    if geom_ids.size == 0:
        raise ValueError(f"{path}: no collision geoms (contype/conaffinity all zero)")
    for g in geom_ids:
        if int(m.geom_type[g]) not in geometry.SUPPORTED_GEOM_TYPES:
            name = m.geom(g).name or f"#{g}"
            raise ValueError(
                f"{path}: collision geom '{name}' has type "
                f"{mujoco.mjtGeom(m.geom_type[g]).name}; only sphere, capsule, box are supported"
            )
    if num_points < MIN_POINTS_PER_GEOM * geom_ids.size:
        raise ValueError(
            f"{path}: num_points={num_points} is fewer than {MIN_POINTS_PER_GEOM} per geom "
            f"for {geom_ids.size} collision geoms"
        )

    # Links: bodies owning collision geoms, in body order; parent = nearest link ancestor.
    link_bodies = sorted({int(m.geom_bodyid[g]) for g in geom_ids})
    link_of_body = {b: i for i, b in enumerate(link_bodies)}

    def parent_link(b: int) -> int:
        b = int(m.body_parentid[b])
        while b != 0 and b not in link_of_body:
            b = int(m.body_parentid[b])
        return link_of_body.get(b, -1)

    finger = _finger_roots(m, root)
    geom_type = m.geom_type[geom_ids].astype(np.int64)
    geom_size = m.geom_size[geom_ids].astype(np.float64)
    geom_link = np.array([link_of_body[int(m.geom_bodyid[g])] for g in geom_ids], np.int32)

    # Surface samples: area-proportional counts, farthest-point subsets of dense random draws.
    areas = np.array([geometry.primitive_area(t, s) for t, s in zip(geom_type, geom_size)])
    counts = _allocate_points(areas, num_points, MIN_POINTS_PER_GEOM)
    rng = np.random.default_rng(seed)
    pts, nrms = [], []
    for t, s, n in zip(geom_type, geom_size, counts):
        cand_p, cand_n = geometry.sample_primitive_surface(int(t), s, _OVERSAMPLE * n, rng)
        keep = geometry.farthest_point_subset(cand_p, int(n))
        pts.append(cand_p[keep])
        nrms.append(cand_n[keep])
    point_geom = np.repeat(np.arange(geom_ids.size), counts).astype(np.int32)

    hand = Hand(
        model=mjx.put_model(m),
        lower=jnp.asarray(m.jnt_range[joint_ids, 0], jnp.float32),
        upper=jnp.asarray(m.jnt_range[joint_ids, 1], jnp.float32),
        points_local=jnp.asarray(np.concatenate(pts), jnp.float32),
        normals_local=jnp.asarray(np.concatenate(nrms), jnp.float32),
        point_geom=np.asarray(point_geom, np.int32),
        point_link=np.asarray(geom_link[point_geom], np.int32),
        point_area=jnp.asarray((areas / counts)[point_geom], jnp.float32),
        geom_ids=np.asarray(geom_ids, np.int32),
        geom_type=geom_type,
        geom_size=jnp.asarray(geom_size, jnp.float32),
        geom_link=np.asarray(geom_link, np.int32),
        geom_point_start=tuple(int(c) for c in np.concatenate([[0], np.cumsum(counts)])),
        link_parent=tuple(parent_link(b) for b in link_bodies),
        joint_names=tuple(m.joint(j).name for j in joint_ids),
        link_names=tuple(m.body(b).name for b in link_bodies),
        finger_of_link=tuple(finger[b] for b in link_bodies),
        path=str(path),
        sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
    )
    return dataclasses.replace(hand, link_exclusion=_link_exclusion(hand, m))


def _link_exclusion(hand: Hand, m: mujoco.MjModel) -> np.ndarray:
    """(L, L) bool: True where link j is ignored for the points of link i.

    Ignored: the link itself, its parent and children, and every pair of links that already
    overlap in the straight pose (root at the origin, joints at 0 clipped into their limits)
    -- links that touch by construction, like MuJoCo's <exclude> pairs (for the Shadow Hand:
    rh_thproximal / rh_thmiddle, joined through the small rh_thhub). MuJoCo C kinematics.
    """
    n = hand.num_links
    mask = np.eye(n, dtype=bool)
    for child, parent in enumerate(hand.link_parent):
        if parent >= 0:
            mask[child, parent] = mask[parent, child] = True
    data = mujoco.MjData(m)
    lower, upper = np.asarray(hand.lower), np.asarray(hand.upper)
    data.qpos[:] = np.concatenate([np.zeros(3), [1.0, 0.0, 0.0, 0.0], np.clip(0.0, lower, upper)])
    mujoco.mj_kinematics(m, data)
    gids = hand.geom_ids
    xpos, xmat = data.geom_xpos[gids], data.geom_xmat[gids].reshape(-1, 3, 3)
    pg = hand.point_geom
    points = np.einsum("pab,pb->pa", xmat[pg], np.asarray(hand.points_local)) + xpos[pg]
    dist = np.asarray(link_sdf(hand, xpos, xmat, points))  # (P, L)
    inside = np.zeros((n, n), dtype=bool)
    np.logical_or.at(inside, hand.point_link, dist < 0.0)
    mask |= inside | inside.T
    mask.setflags(write=False)
    return mask


def qpos_from(wrist_pos: jax.Array, wrist_quat: jax.Array, joints: jax.Array) -> jax.Array:
    """Assemble a hand qpos.

    Args:
      wrist_pos: (3,) root position, m.
      wrist_quat: (4,) root orientation, wxyz.
      joints: (J,) finger joint angles, rad, in qpos order.

    Returns:
      (7 + J,) qpos.
    """
    return jnp.concatenate([wrist_pos, wrist_quat, joints])


def geom_poses(hand: Hand, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World poses of the collision geoms by MJX forward kinematics.

    Args:
      hand: the hand.
      qpos: (7 + J,) hand qpos (the wrist quaternion need not be unit).

    Returns:
      xpos (G, 3) and xmat (G, 3, 3) of our geoms.
    """
    with jax.named_scope("hand.geom_poses"):
        data = mjx.make_data(hand.model).replace(qpos=qpos)
        data = mjx.kinematics(hand.model, data)
        return data.geom_xpos[hand.geom_ids], data.geom_xmat[hand.geom_ids]


def surface_points(hand: Hand, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World-frame surface samples and outward normals.

    Args:
      hand: the hand.
      qpos: (7 + J,) hand qpos.

    Returns:
      points (P, 3) and normals (P, 3), world frame.
    """
    with jax.named_scope("hand.surface_points"):
        return surface_points_from_poses(hand, *geom_poses(hand, qpos))


def surface_points_from_poses(
    hand: Hand, xpos: jax.Array, xmat: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Surface samples and normals placed by given geom poses.

    Uses static per-geom blocks of points (``geom_point_start``): on CPU several times faster
    under vmap than gathering one rotation per point.

    Args:
      hand: the hand.
      xpos: (G, 3) geom positions (e.g. from geom_poses).
      xmat: (G, 3, 3) geom orientations.

    Returns:
      points (P, 3) and normals (P, 3), in the frame of xpos/xmat.
    """
    with jax.named_scope("hand.surface_points_from_poses"):
        points, normals = [], []
        for g, (a, b) in enumerate(zip(hand.geom_point_start[:-1], hand.geom_point_start[1:])):
            points.append(hand.points_local[a:b] @ xmat[g].T + xpos[g])
            normals.append(hand.normals_local[a:b] @ xmat[g].T)
        return jnp.concatenate(points), jnp.concatenate(normals)


def geom_sdf(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array) -> jax.Array:
    """Signed distance of each query point to each collision geom.

    Args:
      hand: the hand (its geom_type is static).
      xpos: (G, 3) geom positions (from geom_poses).
      xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points.

    Returns:
      (M, G) signed distances, negative inside, our geom order.
    """
    with jax.named_scope("hand.geom_sdf"):
        per_point = jax.vmap(geometry.primitive_sdf, in_axes=(None, None, 0))
        per_geom = jax.vmap(per_point, in_axes=(None, 0, 1), out_axes=1)
        local = jnp.einsum("mgi,gij->mgj", x[:, None, :] - xpos[None], xmat)  # R^T (x - p)
        blocks, order = [], []
        for t in np.unique(hand.geom_type):
            idx = np.flatnonzero(hand.geom_type == t)
            blocks.append(per_geom(int(t), hand.geom_size[idx], local[:, idx]))
            order.append(idx)
        dist = jnp.concatenate(blocks, axis=1)
        return dist[:, np.argsort(np.concatenate(order))]


def hand_sdf(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array) -> jax.Array:
    """Signed distance to the union of the hand's collision geoms.

    Args:
      hand: the hand.
      xpos: (G, 3) geom positions (from geom_poses).
      xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points.

    Returns:
      (M,) signed distances, negative inside the hand.
    """
    with jax.named_scope("hand.hand_sdf"):
        return jnp.min(geom_sdf(hand, xpos, xmat, x), axis=1)


def link_sdf(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array) -> jax.Array:
    """Signed distance to each link (the union of that link's geoms).

    Args:
      hand: the hand.
      xpos: (G, 3) geom positions (from geom_poses).
      xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points.

    Returns:
      (M, L) signed distances, negative inside the link.
    """
    with jax.named_scope("hand.link_sdf"):
        dist = geom_sdf(hand, xpos, xmat, x)
        member = np.arange(hand.num_links)[:, None] == np.asarray(hand.geom_link)[None, :]
        big = jnp.asarray(1e6, dist.dtype)  # finite stand-in for "not this link's geom"
        return jnp.min(jnp.where(member[None], dist[:, None, :], big), axis=2)


def default_open_joints(hand: Hand) -> jax.Array:
    """A relaxed, slightly open hand posture inside the joint limits.

    For Shadow Hand joint names (rh_/lh_ prefix) a fixed table: fingers a little flexed, thumb
    abducted and partly opposed. Any other joint goes a fraction of the way from its straight
    position (0 clipped into range) towards its upper limit.

    Args:
      hand: the hand.

    Returns:
      (J,) joint angles, rad.
    """
    lower, upper = np.asarray(hand.lower), np.asarray(hand.upper)
    out = np.empty(hand.num_joints)
    for i, name in enumerate(hand.joint_names):
        key = name.split("_", 1)[-1]
        if key in _SHADOW_OPEN:
            out[i] = _SHADOW_OPEN[key]
        else:
            straight = np.clip(0.0, lower[i], upper[i])
            out[i] = straight + _GENERIC_OPEN_FRACTION * (upper[i] - straight)
    return jnp.asarray(np.clip(out, lower, upper), jnp.float32)
