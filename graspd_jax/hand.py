"""The hand: an MJCF with a free root joint and hinge finger joints, in MJX.

``load_hand`` reads the MJCF with MuJoCo, puts it in MJX, reads the hand description
``hand.toml`` beside it (palm frame, open pose, fingertips, grasp points, export order; generic
fallbacks without one) and samples fixed surface points on its collision geoms: spheres,
capsules, cylinders, boxes and meshes, a mesh being the convex hull MuJoCo collides with. The
functions below are for one hand pose, unjitted; callers jit/vmap them. qpos layout:
``[wrist_pos (3), wrist_quat wxyz (4), joints (J)]``.

Degrees of freedom: the optimiser's finger variables are the D actuated DoF, not the J joints.
An actuator driving a fixed tendon that couples two joints with coefficients (1, 1) (the
Shadow Hand's J1 + J2 of FF/MF/RF/LF) makes one DoF theta with both joints = theta; every
other joint is its own DoF. ``joints = coupling @ dof``.

Links are the bodies that own collision geoms, in body order. ``finger_of_link`` numbers the
kinematic chains that leave the rigid root assembly: 0 for the root assembly (wrist, palm),
then 1, 2, ... in body order of the first jointed body of each chain. For the Shadow Hand this
gives 1 FF, 2 MF, 3 RF, 4 LF, 5 TH.
"""

import dataclasses
import hashlib
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from scipy.spatial import ConvexHull

from graspd_jax import geometry, kinematics, mat3, pytree, self_collision
from graspd_jax.config import HandConfig

_MODELS = Path(__file__).resolve().parent / "models"
BUNDLED_HANDS = {
    "shadow": _MODELS / "shadow_hand" / "shadow_hand.xml",
    "allegro": _MODELS / "allegro_hand" / "allegro_hand.xml",
    "leap": _MODELS / "leap_hand" / "leap_hand.xml",
}
"""The bundled hands by name (`load_hand("allegro")`); each folder holds the MJCF, its
``hand.toml`` and a README with provenance and licence."""
DEFAULT_HAND_PATH = BUNDLED_HANDS["shadow"]
DESCRIPTION_NAME = "hand.toml"  # the hand description beside the MJCF

MIN_POINTS_PER_GEOM = 4
_OVERSAMPLE = 16  # candidates per kept point for farthest-point sampling
BURIED_DEPTH = 5e-4  # m: a self-collision surface point this deep in its own link is dropped
TIP_PROBES_PER_GEOM = 128
"""Probe points per collision geom of a fingertip link (`tip_probes`): a farthest-point
subset of a mesh geom's hull vertices (a primitive's surface samples). Against a locally flat
surface the closest point of a convex pad is one of its hull vertices, where the ~11 area
samples of a Shadow distal pad (at 768) read its gap 1-2 mm long. The probes read it to
0.05 mm (median; p95 0.2 mm). They measure (benchmarks/diagnose.py); the loss does not use
them: wired into the fingertip terms and the penetration they did not raise success
(benchmarks/results/tip_probes.md)."""
_GENERIC_OPEN_FRACTION = 0.15  # no open pose given: this fraction from straight to upper
HULL_TOLERANCE = 1e-4  # m, default outward tolerance of the reduced mesh-hull planes


@pytree.dataclass
class Hand:
    """A hand model with its surface samples. P points, G collision geoms, L links, J joints,
    D actuated degrees of freedom, H distinct convex hulls of mesh geoms with F planes each.

    Attributes:
      model: MJX model of the hand (free root joint first), for kinematics: its collision
        bits are cleared (MJX rejects e.g. cylinder-mesh pairs); collide with MuJoCo C.
      lower: (J,) finger joint lower limits, rad.
      upper: (J,) finger joint upper limits, rad.
      dof_lower: (D,) DoF lower limits, rad (a coupled DoF: its joints' common range).
      dof_upper: (D,) DoF upper limits, rad.
      points_local: (P, 3) surface samples, in their geom's frame.
      normals_local: (P, 3) outward unit normals, geom frame.
      point_area: (P,) m^2 of surface each sample stands for.
      geom_size: (G, 3) MuJoCo geom_size.
      hull_planes: (H, F, 4) face planes (n, d) of each mesh geom's convex hull in its geom
        frame, ``n . x <= d`` inside (the subset of `load_hand`'s ``hull_tolerance``); padded
        to F by repeating a plane. (0, 1, 4) if no mesh.
      hull_radius: (H,) largest distance of each hull's vertices from its geom origin, m
        (every point inside the hull lies within it: `hand_sdf`'s ``mesh_nearest``).
      palm_center_local: (3,) palm centre in the root frame, m (``hand.toml`` [palm]).
      palm_normal_local: (3,) outward unit palm normal, root frame.
      open_joints: (J,) relaxed open posture, rad, coupled joints equal.
      point_geom: static (P,) int32 index into our geoms (0..G-1); points are grouped by geom.
      point_link: static (P,) int32 index into links (0..L-1).
      geom_ids: static (G,) int32 MuJoCo geom ids of the collision geoms.
      geom_type: static (G,) int mujoco.mjtGeom values (sphere, capsule, cylinder, box, mesh).
      geom_hull: static (G,) int32 row of hull_planes of a mesh geom, -1 for primitives.
      geom_link: static (G,) int32 link index of each geom.
      geom_point_start: static (G+1,) the points of geom g are
        ``geom_point_start[g]:geom_point_start[g+1]``.
      link_parent: static (L,) parent link index, -1 for the root link.
      joint_names: static (J,) finger joint names in qpos order.
      coupling: static (J, D) float64, ``joints = coupling @ dof``.
      dof_names: static (D,) tendon name of a coupled DoF, else the joint name.
      link_names: static (L,) body names.
      finger_of_link: static (L,) 0 palm/wrist, then one number per finger chain.
      fingertip_links: static link indices of the fingertips (one per finger, file order).
      thumb_link: static link index of the thumb's fingertip (one of fingertip_links).
      grasp_points_path: static path of the labelled grasp points JSON, "" if none.
      export_joint_names: static (J,) joint order of exported grasps (a permutation of
        joint_names).
      root_body: static name of the root body whose frame wrist poses are given in.
      path: static MJCF file path.
      sha256: static hash of the MJCF file.
      link_exclusion: static (L, L) bool, True where link j is ignored for the self-collision
        of link i's points: exactly the body pairs MuJoCo's collision filter skips.
      sphere_local: (S, 3) centres of the spheres inscribed in the geoms, geom frame
        (`self_collision`); sphere_radius: (S,); sphere_geom: static (S,) their geom;
        solid_spheres: static, how many of them are inscribed spheres (the rest, radius 0,
        are points on the surfaces the spheres leave uncovered).
      self_hull_planes: (H, F', 4) like hull_planes, reduced with
        `self_collision.HULL_TOLERANCE` (the self-collision's mesh SDF: fewer planes).
      self_pair_sphere, self_pair_geom: static (K,) the (sphere, geom) pairs the sphere
        self-collision tests (`self_collision.build_pairs`).
    """

    model: mjx.Model
    lower: jax.Array
    upper: jax.Array
    dof_lower: jax.Array
    dof_upper: jax.Array
    points_local: jax.Array
    normals_local: jax.Array
    point_area: jax.Array
    geom_size: jax.Array
    hull_planes: jax.Array
    palm_center_local: jax.Array
    palm_normal_local: jax.Array
    open_joints: jax.Array
    point_geom: np.ndarray = pytree.static()
    point_link: np.ndarray = pytree.static()
    geom_ids: np.ndarray = pytree.static()
    geom_type: np.ndarray = pytree.static()
    geom_hull: np.ndarray = pytree.static()
    geom_link: np.ndarray = pytree.static()
    geom_point_start: tuple[int, ...] = pytree.static()
    link_parent: tuple[int, ...] = pytree.static()
    joint_names: tuple[str, ...] = pytree.static()
    coupling: np.ndarray = pytree.static()
    dof_names: tuple[str, ...] = pytree.static()
    link_names: tuple[str, ...] = pytree.static()
    finger_of_link: tuple[int, ...] = pytree.static()
    fingertip_links: tuple[int, ...] = pytree.static()
    thumb_link: int = pytree.static()
    grasp_points_path: str = pytree.static()
    export_joint_names: tuple[str, ...] = pytree.static()
    root_body: str = pytree.static()
    path: str = pytree.static()
    sha256: str = pytree.static()
    link_exclusion: np.ndarray | None = pytree.static(default=None)
    sphere_local: jax.Array | None = None
    self_hull_planes: jax.Array | None = None
    sphere_radius: jax.Array | None = None
    sphere_geom: np.ndarray | None = pytree.static(default=None)
    solid_spheres: int = pytree.static(default=0)
    self_pair_sphere: np.ndarray | None = pytree.static(default=None)
    self_pair_geom: np.ndarray | None = pytree.static(default=None)
    probe_local: jax.Array | None = None
    probe_blocks: tuple[tuple[int, int, int], ...] = pytree.static(default=())
    probe_tip_start: tuple[int, ...] = pytree.static(default=(0,))
    clearance_local: jax.Array | None = None
    clearance_radius: jax.Array | None = None
    clearance_geom: np.ndarray | None = pytree.static(default=None)
    hull_radius: jax.Array | None = None

    @property
    def num_joints(self) -> int:
        """J, the number of finger joints."""
        return len(self.joint_names)

    @property
    def num_dof(self) -> int:
        """D, the number of actuated finger degrees of freedom (optimisation variables)."""
        return len(self.dof_names)

    @property
    def num_links(self) -> int:
        """L, the number of links."""
        return len(self.link_names)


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


def _fail(path: Path, reason: str) -> ValueError:
    return ValueError(f"{path}: {reason}")


def _mesh_hull(m: mujoco.MjModel, mesh: int) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull MuJoCo collides mesh ``mesh`` with, in its (compiled) geom frame.

    Vertices are ``m.mesh_vert`` (MuJoCo re-centres and re-orients a mesh at compile time and
    folds the offset into ``geom_pos``/``geom_quat``, so they are in the geom frame). Faces
    are MuJoCo's own hull (``mesh_graph``: numvert, numface, vert_edgeadr, vert_globalid,
    edge_localid, face_globalid); qhull via scipy if MuJoCo kept no graph.

    Returns:
      vertices (V, 3) float64 and faces (F, 3) int64 indices into them.
    """
    adr, num = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
    vert = np.asarray(m.mesh_vert[adr : adr + num], np.float64)
    gadr = int(m.mesh_graphadr[mesh])
    if gadr < 0:
        return vert, ConvexHull(vert).simplices.astype(np.int64)
    nv, nf = int(m.mesh_graph[gadr]), int(m.mesh_graph[gadr + 1])
    start = gadr + 2 + 3 * nv + 3 * nf
    faces = np.asarray(m.mesh_graph[start : start + 3 * nf], np.int64).reshape(nf, 3)
    return vert, faces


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


def _coupling(
    m: mujoco.MjModel, joint_ids: list[int]
) -> tuple[np.ndarray, tuple[str, ...], np.ndarray, np.ndarray]:
    """Joint <- DoF map from the actuated (1, 1) fixed tendons.

    Returns:
      coupling (J, D), dof_names (D,), dof_lower (D,), dof_upper (D,). A coupled DoF sits at
      the position of its first joint; its range is the intersection of its joints' ranges.
    """
    col_of_joint = {j: i for i, j in enumerate(joint_ids)}
    group = {i: (i,) for i in range(len(joint_ids))}  # joint column -> its DoF's joints
    name = {i: m.joint(joint_ids[i]).name for i in range(len(joint_ids))}
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_TENDON:
            continue
        t = int(m.actuator_trnid[a, 0])
        adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
        wraps = range(adr, adr + num)
        if num != 2 or any(m.wrap_type[w] != mujoco.mjtWrap.mjWRAP_JOINT for w in wraps):
            continue
        if not np.allclose(m.wrap_prm[adr : adr + num], 1.0):
            continue
        cols = tuple(sorted(col_of_joint[int(m.wrap_objid[w])] for w in wraps))
        for c in cols:
            group[c] = cols
        name[cols[0]] = m.tendon(t).name
    heads = sorted({g[0] for g in group.values()})
    coupling = np.zeros((len(joint_ids), len(heads)))
    lo, hi = np.empty(len(heads)), np.empty(len(heads))
    rng = m.jnt_range[joint_ids]
    for d, h in enumerate(heads):
        cols = list(group[h])
        coupling[cols, d] = 1.0
        lo[d], hi[d] = rng[cols, 0].max(), rng[cols, 1].min()
    coupling.setflags(write=False)
    return coupling, tuple(name[h] for h in heads), lo, hi


def _stack_planes(planes: list[np.ndarray]) -> np.ndarray:
    """(H, F, 4) from H (F_h, 4) plane sets, each padded by repeating its first plane (a
    repeated plane changes no max over planes); (0, 1, 4) when there are none."""
    if not planes:
        return np.zeros((0, 1, 4))
    f = max(p.shape[0] for p in planes)
    return np.stack([np.concatenate([p, np.repeat(p[:1], f - p.shape[0], axis=0)])
                     for p in planes])


def hand_kwargs(config) -> dict:
    """``load_hand`` keyword arguments of a :class:`graspd_jax.config.HandConfig`:
    ``load_hand(path, **hand_kwargs(cfg.hand))``."""
    return dict(num_points=config.num_points, seed=config.point_seed,
                fingertip_density=config.fingertip_density)


def saved_hand_kwargs(hand_config: dict) -> dict:
    """``load_hand`` keyword arguments from a saved result's ``config["optimizer"]["hand"]``
    (a dict; results written before a field existed get the value they were made with)."""
    return dict(num_points=int(hand_config.get("num_points", 1024)),
                seed=int(hand_config.get("point_seed", 0)),
                fingertip_density=float(hand_config.get("fingertip_density", 1.0)))


def resolve_hand_path(path=None) -> Path:
    """The MJCF of a hand given by name, file or folder.

    Args:
      path: None (the bundled Shadow Hand), a ``BUNDLED_HANDS`` name, an MJCF file, or a
        folder holding ``hand.toml`` and the MJCF (``[model] mjcf`` in ``hand.toml`` names
        it; else the folder's only ``*.xml``).

    Returns:
      the absolute MJCF path.

    Raises:
      ValueError: one line naming the path and the reason.
    """
    if path is None:
        return DEFAULT_HAND_PATH
    if isinstance(path, str) and path in BUNDLED_HANDS:
        return BUNDLED_HANDS[path]
    p = Path(path).expanduser().resolve()
    if p.is_dir():
        doc = _read_description(p / DESCRIPTION_NAME)
        name = doc.get("model", {}).get("mjcf")
        xmls = [p / name] if name else sorted(p.glob("*.xml"))
        if len(xmls) != 1 or not xmls[0].is_file():
            raise _fail(p, "a hand folder needs hand.toml with [model] mjcf, or exactly one "
                           f"*.xml (found {len(xmls)})")
        return xmls[0].resolve()
    if not p.is_file():
        known = ", ".join(BUNDLED_HANDS)
        raise _fail(p, f"no such MJCF file (bundled hands: {known})")
    return p


def load_hand(
    path=None, *, num_points: int = HandConfig.num_points, seed: int = HandConfig.point_seed,
    hull_tolerance: float = HULL_TOLERANCE,
    fingertip_density: float = HandConfig.fingertip_density,
) -> Hand:
    """Load an MJCF hand, put it in MJX, read its description and sample its surfaces.

    Args:
      path: a bundled hand's name (``BUNDLED_HANDS``: "shadow", "allegro", "leap"), an MJCF
        file, or a folder holding ``hand.toml`` and one MJCF (`resolve_hand_path`); default
        the bundled Shadow Hand. The first joint must be a free joint on the root body; every
        other joint a limited hinge, at least one; the root body (the palm) must own a
        collision geom and so must some finger body. Collision geoms (contype or conaffinity
        non-zero) must be spheres, capsules, cylinders, boxes or meshes. ``hand.toml`` beside
        it (optional) describes the hand; see ``docs/CONTRACTS.md``.
      num_points: P, total surface samples, split over geoms in proportion to area (the
        fingertip links' area counted `fingertip_density` times). The defaults of
        `num_points`, `seed` and `fingertip_density` are `config.HandConfig`'s, so
        ``load_hand()`` is the hand the sweep loads for a default `Config`.
      seed: seed of the (deterministic) surface sampling.
      hull_tolerance: m. The SDF of a mesh geom uses the subset of its hull's face planes
        (`geometry.reduce_planes`) whose polytope sticks out of the hull by at most this: the
        SDF is never above the exact hull's (penetration is never under-reported) and at most
        this below it. 0: every face plane (exact inside; Menagerie's distal pads have
        2126 / 2324 faces, ~10x the cost). Surface samples are always on the exact hull.
      fingertip_density: samples per unit area on the fingertip links (``[fingers] tips`` of
        ``hand.toml``, else the last link of each finger) relative to the other links, at the
        same total P. The tips carry the grasp: at density 1 and P = 768 each Shadow Hand
        distal pad gets 11-15 samples ~10 mm apart, and a pad touches an object between
        them while its closest sample reads several mm; at 4 (36-49 samples) the median
        over-read halves, but `make run` held fewer grasps (18.3 % vs 29.8 %), so 1 is the
        default (`benchmarks/results/fingertip_density.md`).

    Returns:
      Hand.

    Raises:
      ValueError: "<path>: <reason>" when a file is missing or the model does not fit.
    """
    path = resolve_hand_path(path)
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except Exception as e:  # mujoco raises ValueError with a multi-line message
        raise _fail(path, f"MuJoCo could not load it: {str(e).splitlines()[0]}") from e

    if m.njnt == 0 or m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
        raise _fail(path, "the first joint must be a free joint on the hand's root body")
    root = int(m.jnt_bodyid[0])
    if m.body_parentid[root] != 0:
        raise _fail(path, "the free joint must be on a body that is a child of world")
    joint_ids = list(range(1, m.njnt))
    for j in joint_ids:
        name = m.joint(j).name
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise _fail(path, f"joint '{name}' is not a hinge (only finger hinges allowed)")
        if not m.jnt_limited[j]:
            raise _fail(path, f"hinge joint '{name}' has no range")
    joint_ids.sort(key=lambda j: int(m.jnt_qposadr[j]))
    if not joint_ids:
        raise _fail(path, "not a hand: no finger joints (hinges after the free joint)")
    if m.nq != 7 + len(joint_ids):
        raise _fail(path, f"nq = {m.nq}, expected 7 + {len(joint_ids)} hinge joints")

    collide = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    in_hand = m.body_rootid[m.geom_bodyid] == root
    geom_ids = np.flatnonzero(collide & in_hand)
    if geom_ids.size == 0:
        raise _fail(path, "no collision geoms (contype/conaffinity all zero)")
    for g in geom_ids:
        if int(m.geom_type[g]) not in geometry.SUPPORTED_GEOM_TYPES:
            name = m.geom(g).name or f"#{g}"
            raise _fail(
                path,
                f"collision geom '{name}' has type {mujoco.mjtGeom(m.geom_type[g]).name}; "
                "only sphere, capsule, cylinder, box, mesh are supported",
            )
    if num_points < MIN_POINTS_PER_GEOM * geom_ids.size:
        raise _fail(
            path,
            f"num_points={num_points} is fewer than {MIN_POINTS_PER_GEOM} per geom "
            f"for {geom_ids.size} collision geoms",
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
    owners = {finger[int(m.geom_bodyid[g])] for g in geom_ids}
    if 0 not in owners:
        raise _fail(path, f"not a hand: no palm (the root body '{m.body(root).name}' and the "
                          "bodies welded to it own no collision geom)")
    if owners == {0}:
        raise _fail(path, "not a hand: no finger body owns a collision geom")
    geom_type = m.geom_type[geom_ids].astype(np.int64)
    geom_size = m.geom_size[geom_ids].astype(np.float64)
    geom_link = np.array([link_of_body[int(m.geom_bodyid[g])] for g in geom_ids], np.int32)

    # Convex hulls of the mesh geoms (one per distinct mesh), in the geom frame.
    meshes = sorted({int(m.geom_dataid[g]) for g, t in zip(geom_ids, geom_type)
                     if t == geometry.MESH})
    hulls = [_mesh_hull(m, k) for k in meshes]
    all_planes = [geometry.hull_planes(v, f) for v, f in hulls]
    planes = [geometry.reduce_planes(p, hull_tolerance) for p in all_planes]
    self_planes = [geometry.reduce_planes(p, max(hull_tolerance, self_collision.HULL_TOLERANCE))
                   for p in all_planes]
    geom_hull = np.array(
        [meshes.index(int(m.geom_dataid[g])) if t == geometry.MESH else -1
         for g, t in zip(geom_ids, geom_type)], np.int32)

    # Surface samples: area-proportional counts, farthest-point subsets of dense random draws.
    def area(t, s, h):
        return geometry.triangle_areas(*hulls[h]).sum() if h >= 0 else \
            geometry.primitive_area(int(t), s)

    def sample(t, s, h, n, rng):
        if h >= 0:
            return geometry.sample_hull_surface(*hulls[h], n, rng)
        return geometry.sample_primitive_surface(int(t), s, n, rng)

    areas = np.array([area(t, s, h) for t, s, h in zip(geom_type, geom_size, geom_hull)])
    doc = _read_description(path.parent / DESCRIPTION_NAME)
    link_names = tuple(m.body(b).name for b in link_bodies)
    finger_of_link = tuple(finger[b] for b in link_bodies)
    tips = _tip_links(doc.get("fingers", {}), link_names, finger_of_link,
                      path.parent / DESCRIPTION_NAME)
    density = np.where(np.isin(geom_link, tips), float(fingertip_density), 1.0)
    counts = _allocate_points(areas * density, num_points, MIN_POINTS_PER_GEOM)
    rng = np.random.default_rng(seed)
    pts, nrms = [], []
    for t, s, h, n in zip(geom_type, geom_size, geom_hull, counts):
        cand_p, cand_n = sample(t, s, h, _OVERSAMPLE * n, rng)
        keep = geometry.farthest_point_subset(cand_p, int(n))
        pts.append(cand_p[keep])
        nrms.append(cand_n[keep])
    point_geom = np.repeat(np.arange(geom_ids.size), counts).astype(np.int32)

    coupling, dof_names, dof_lo, dof_hi = _coupling(m, joint_ids)
    kinematic = mujoco.MjModel.from_xml_path(str(path))  # MJX copy without collisions
    kinematic.geom_contype[:] = 0
    kinematic.geom_conaffinity[:] = 0
    joint_names = tuple(m.joint(j).name for j in joint_ids)
    hand = Hand(
        model=mjx.put_model(kinematic),
        lower=jnp.asarray(m.jnt_range[joint_ids, 0], jnp.float32),
        upper=jnp.asarray(m.jnt_range[joint_ids, 1], jnp.float32),
        dof_lower=jnp.asarray(dof_lo, jnp.float32),
        dof_upper=jnp.asarray(dof_hi, jnp.float32),
        points_local=jnp.asarray(np.concatenate(pts), jnp.float32),
        normals_local=jnp.asarray(np.concatenate(nrms), jnp.float32),
        point_area=jnp.asarray((areas / counts)[point_geom], jnp.float32),
        geom_size=jnp.asarray(geom_size, jnp.float32),
        hull_planes=jnp.asarray(_stack_planes(planes), jnp.float32),
        hull_radius=jnp.asarray([np.max(np.linalg.norm(v, axis=1)) + hull_tolerance
                                 for v, _ in hulls] or np.zeros(0), jnp.float32),
        palm_center_local=jnp.zeros(3, jnp.float32),  # set from the description below
        palm_normal_local=jnp.zeros(3, jnp.float32),
        open_joints=jnp.zeros(len(joint_ids), jnp.float32),
        point_geom=np.asarray(point_geom, np.int32),
        point_link=np.asarray(geom_link[point_geom], np.int32),
        geom_ids=np.asarray(geom_ids, np.int32),
        geom_type=geom_type,
        geom_hull=geom_hull,
        geom_link=np.asarray(geom_link, np.int32),
        geom_point_start=tuple(int(c) for c in np.concatenate([[0], np.cumsum(counts)])),
        link_parent=tuple(parent_link(b) for b in link_bodies),
        joint_names=joint_names,
        coupling=coupling,
        dof_names=dof_names,
        link_names=link_names,
        finger_of_link=finger_of_link,
        fingertip_links=(),
        thumb_link=-1,
        grasp_points_path="",
        export_joint_names=joint_names,
        root_body=m.body(root).name,
        path=str(path),
        sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
    )
    exclusion = _link_exclusion(hand, m)
    sphere_geom, sphere_local, sphere_radius, solid = self_collision.build_spheres(
        geom_type, geom_size,
        [(hulls[h][0], planes[h]) if h >= 0 else None for h in geom_hull])
    hand = dataclasses.replace(
        hand, link_exclusion=exclusion,
        self_hull_planes=jnp.asarray(_stack_planes(self_planes), jnp.float32),
        sphere_local=jnp.asarray(sphere_local, jnp.float32),
        sphere_radius=jnp.asarray(sphere_radius, jnp.float32),
        sphere_geom=sphere_geom, solid_spheres=solid)
    geom_pos, geom_mat = _random_geom_poses(hand, m, np.random.default_rng(0))
    keep = np.arange(sphere_geom.size) < solid
    keep[solid:] = ~_buried(hand, np.asarray(sphere_local[solid:]), sphere_geom[solid:],
                            geom_pos[0], geom_mat[0])
    pair_sphere, pair_geom = self_collision.build_pairs(
        sphere_geom[keep], geom_type, np.asarray(geom_link), exclusion, solid)
    hull_radius = np.array([np.max(np.linalg.norm(hulls[h][0], axis=1)) if h >= 0 else 0.0
                            for h in geom_hull])
    near = self_collision.reachable(
        pair_sphere, pair_geom, sphere_geom[keep], np.asarray(sphere_local)[keep],
        np.asarray(sphere_radius)[keep],
        self_collision.bounding_radius(geom_type, geom_size, hull_radius), geom_pos, geom_mat)
    pair_sphere, pair_geom = pair_sphere[near], pair_geom[near]
    hand = dataclasses.replace(
        hand, sphere_local=hand.sphere_local[keep], sphere_radius=hand.sphere_radius[keep],
        sphere_geom=sphere_geom[keep], self_pair_sphere=pair_sphere, self_pair_geom=pair_geom)
    hand = _describe(hand, m, path.parent / DESCRIPTION_NAME, doc)
    hand = _with_tip_probes(hand, hulls, np.random.default_rng(seed))
    return _with_clearance_probes(hand, hulls)


def _with_clearance_probes(hand: Hand, hulls: list) -> Hand:
    """The hand with the clearance probes of every collision geom
    (`geometry.clearance_probes`; `Hand.clearance_local`, `clearance_radius`,
    `clearance_geom`); a mesh's are `TIP_PROBES_PER_GEOM` of its hull vertices (farthest-point
    subset, as the fingertip probes); hulls: (vertices, faces) of each distinct mesh."""
    local, radius, owner = [], [], []
    for g, (t, size, h) in enumerate(zip(hand.geom_type, np.asarray(hand.geom_size),
                                         hand.geom_hull)):
        verts = _hull_vertex_probes(hulls[int(h)]) if h >= 0 else None
        p, r = geometry.clearance_probes(int(t), np.asarray(size, np.float64), verts)
        local.append(p)
        radius.append(r)
        owner.append(np.full(len(r), g, np.int32))
    return dataclasses.replace(
        hand, clearance_local=jnp.asarray(np.concatenate(local), jnp.float32),
        clearance_radius=jnp.asarray(np.concatenate(radius), jnp.float32),
        clearance_geom=np.concatenate(owner))


def _random_geom_poses(hand: Hand, m: mujoco.MjModel, rng: np.random.Generator,
                       n: int = self_collision.REACH_POSES) -> tuple[np.ndarray, np.ndarray]:
    """World positions (n, G, 3) and orientations (n, G, 3, 3) of the collision geoms in n
    random poses: the root at qpos0, every finger joint uniform within its limits (MuJoCo
    C's kinematics; coupled joints drawn independently: a superset of the poses the
    optimiser reaches)."""
    d = mujoco.MjData(m)
    adr = [int(m.joint(name).qposadr[0]) for name in hand.joint_names]
    joints = rng.uniform(np.asarray(hand.lower), np.asarray(hand.upper), (n, len(adr)))
    ids = np.asarray(hand.geom_ids)
    pos, mat = np.empty((n, ids.size, 3)), np.empty((n, ids.size, 3, 3))
    for i in range(n):
        d.qpos[:] = m.qpos0
        d.qpos[adr] = joints[i]
        mujoco.mj_kinematics(m, d)
        pos[i], mat[i] = d.geom_xpos[ids], d.geom_xmat[ids].reshape(-1, 3, 3)
    return pos, mat


def _buried(hand: Hand, local: np.ndarray, geom: np.ndarray, xpos: np.ndarray,
            xmat: np.ndarray, depth: float = BURIED_DEPTH) -> np.ndarray:
    """(n,) True for the points (local (n, 3) in the frames of the geoms ``geom`` (n,))
    more than ``depth`` inside another geom of their own link: another link reaches them
    only through that geom, whose own pairs read it. xpos (G, 3), xmat (G, 3, 3): the geoms'
    poses in any one pose of the hand."""
    world = np.einsum("nij,nj->ni", xmat[geom], local) + xpos[geom]
    sdf = np.asarray(jax.jit(geom_sdf)(hand, jnp.asarray(xpos, jnp.float32),
                              jnp.asarray(xmat, jnp.float32), jnp.asarray(world, jnp.float32)))
    link = np.asarray(hand.geom_link)
    other = (link[None, :] == link[geom][:, None]) & (np.arange(link.size)[None, :]
                                                        != geom[:, None])
    return np.any(other & (sdf < -depth), axis=1)


def _hull_vertex_probes(hull: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(k, 3) `TIP_PROBES_PER_GEOM` (or all, if fewer) of a mesh hull's vertices, farthest-point
    subset (deterministic); hull: (vertices, faces) in the geom frame."""
    verts, faces = hull
    cand = np.asarray(verts, np.float64)[np.unique(faces)]
    return cand[geometry.farthest_point_subset(cand, min(TIP_PROBES_PER_GEOM, len(cand)))]


def _with_tip_probes(hand: Hand, hulls: list, rng: np.random.Generator) -> Hand:
    """The hand with its fingertip probes (`Hand.probe_local`, `TIP_PROBES_PER_GEOM` per
    geom of each fingertip link); hulls: (vertices, faces) of each distinct mesh."""
    local, blocks, tip_start = [], [], [0]
    geom_link = np.asarray(hand.geom_link)
    n = 0
    for t in hand.fingertip_links:
        for g in np.flatnonzero(geom_link == t):
            h = int(hand.geom_hull[g])
            if h >= 0:
                probes = _hull_vertex_probes(hulls[h])
            else:
                cand, _ = geometry.sample_primitive_surface(
                    int(hand.geom_type[g]), np.asarray(hand.geom_size[g], np.float64),
                    _OVERSAMPLE * TIP_PROBES_PER_GEOM, rng)
                probes = cand[geometry.farthest_point_subset(cand, TIP_PROBES_PER_GEOM)]
            k = len(probes)
            local.append(probes)
            blocks.append((int(g), n, n + k))
            n += k
        tip_start.append(n)
    return dataclasses.replace(
        hand, probe_local=jnp.asarray(np.concatenate(local) if local else np.zeros((0, 3)),
                                      jnp.float32),
        probe_blocks=tuple(blocks), probe_tip_start=tuple(tip_start))


def _link_exclusion(hand: Hand, m: mujoco.MjModel) -> np.ndarray:
    """(L, L) bool: True where MuJoCo's collision filter skips every geom pair of links i, j.

    The rules of MuJoCo C (engine_collision_driver.c): geoms of one body, or of bodies welded
    together (same ``body_weldid``), never collide; nor do bodies whose weld bodies are
    parent and child (unless the filterparent flag is disabled; the world is never a parent
    here); nor the pairs in ``<contact><exclude>``; nor two geoms whose contype/conaffinity
    bits do not match (``ct1 & ca2 or ct2 & ca1``). A link pair is excluded when no geom pair
    of it passes.
    """
    n = hand.num_links
    link_body = [m.body(name).id for name in hand.link_names]
    weld = m.body_weldid
    filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    exclude = {(int(sig) >> 16, int(sig) & 0xFFFF) for sig in m.exclude_signature}  # body ids
    geoms = [hand.geom_ids[np.asarray(hand.geom_link) == i] for i in range(n)]

    def skipped(b1: int, b2: int) -> bool:
        w1, w2 = int(weld[b1]), int(weld[b2])
        if w1 == w2:
            return True
        p1, p2 = int(weld[m.body_parentid[w1]]), int(weld[m.body_parentid[w2]])
        if filter_parent and w1 != 0 and w2 != 0 and (w1 == p2 or w2 == p1):
            return True
        return (b1, b2) in exclude or (b2, b1) in exclude

    def bits_pass(g1: int, g2: int) -> bool:
        ct, ca = m.geom_contype, m.geom_conaffinity
        return bool((ct[g1] & ca[g2]) or (ct[g2] & ca[g1]))

    mask = np.ones((n, n), dtype=bool)
    for i in range(n):
        for j in range(n):
            if i != j and not skipped(link_body[i], link_body[j]):
                mask[i, j] = not any(bits_pass(a, b) for a in geoms[i] for b in geoms[j])
    mask.setflags(write=False)
    return mask


# ---------------------------------------------------------------- the hand description


def _read_description(toml_path: Path) -> dict:
    """``hand.toml`` parsed ({} when there is none)."""
    if not toml_path.is_file():
        return {}
    try:
        return tomllib.loads(toml_path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise _fail(toml_path, f"not valid TOML ({e})") from None


def _tip_links(fingers: dict, names: tuple[str, ...], finger_of_link: tuple[int, ...],
               toml_path: Path) -> tuple[int, ...]:
    """Link indices of the fingertips: ``[fingers] tips``, else the last link of each finger."""
    if "tips" in fingers:
        for b in fingers["tips"]:
            if b not in names:
                raise _fail(toml_path, f"body '{b}' is not a link (a body with collision geoms)")
        return tuple(names.index(b) for b in fingers["tips"])
    return tuple(max(i for i, f in enumerate(finger_of_link) if f == k)
                 for k in sorted(set(finger_of_link) - {0}))


def _describe(hand: Hand, m: mujoco.MjModel, toml_path: Path, doc: dict) -> Hand:
    """Fill the description fields from ``hand.toml`` (``doc``, parsed; generic fallbacks
    where it is silent)."""
    names = hand.link_names

    def link_index(body: str) -> int:
        if body not in names:
            raise _fail(toml_path, f"body '{body}' is not a link (a body with collision geoms)")
        return names.index(body)

    # Open pose (by joint name), projected onto the DoF so coupled joints are equal.
    lower, upper = np.asarray(hand.lower, np.float64), np.asarray(hand.upper, np.float64)
    straight = np.clip(0.0, lower, upper)
    q = straight + _GENERIC_OPEN_FRACTION * (upper - straight)
    for name, value in doc.get("open_pose", {}).items():
        if name not in hand.joint_names:
            raise _fail(toml_path, f"[open_pose] joint '{name}' is not in {hand.path}")
        q[hand.joint_names.index(name)] = float(value)
    q = hand.coupling @ (np.linalg.pinv(hand.coupling) @ q)
    open_joints = np.clip(q, lower, upper)

    fingers = doc.get("fingers", {})
    tips = _tip_links(fingers, names, hand.finger_of_link, toml_path)
    if "thumb" in fingers:
        thumb = link_index(fingers["thumb"])
        if thumb not in tips:
            raise _fail(toml_path, f"[fingers] thumb '{fingers['thumb']}' is not in tips")
    else:
        thumb = tips[-1] if tips else -1

    palm = doc.get("palm", {})
    if "center" in palm and "normal" in palm:
        center = np.asarray(palm["center"], np.float64).reshape(3)
        normal = np.asarray(palm["normal"], np.float64).reshape(3)
        if not np.linalg.norm(normal) > 0:
            raise _fail(toml_path, "[palm] normal must be a non-zero vector")
    else:
        center, normal = _generic_palm(hand, m, tips, open_joints)
    normal = normal / np.linalg.norm(normal)

    gp = doc.get("grasp_points", {}).get("file", "")
    gp_path = str((toml_path.parent / gp).resolve()) if gp else ""
    if gp_path and not Path(gp_path).is_file():
        raise _fail(toml_path, f"[grasp_points] file '{gp}' does not exist")
    if gp_path:
        from graspd_jax.objectives.liu2020 import read_grasp_points

        labels, bodies, _, _ = read_grasp_points(Path(gp_path))  # one-line ValueError
        for label, b in zip(labels, bodies):
            if b not in names:
                raise _fail(Path(gp_path), f"grasp point '{label}': body '{b}' is not a link "
                                           f"of {hand.path} (a body with collision geoms)")

    export = doc.get("export", {})
    order = tuple(export.get("joint_order", hand.joint_names))
    if sorted(order) != sorted(hand.joint_names):
        raise _fail(toml_path, "[export] joint_order must be a permutation of the hand's joints")
    root_body = export.get("root_body", hand.root_body)
    if root_body != hand.root_body:
        raise _fail(toml_path, f"[export] root_body '{root_body}' is not the free-joint body")

    return dataclasses.replace(
        hand,
        palm_center_local=jnp.asarray(center, jnp.float32),
        palm_normal_local=jnp.asarray(normal, jnp.float32),
        open_joints=jnp.asarray(open_joints, jnp.float32),
        fingertip_links=tips,
        thumb_link=thumb,
        grasp_points_path=gp_path,
        export_joint_names=order,
    )


def _generic_palm(hand: Hand, m: mujoco.MjModel, tips: tuple[int, ...], open_joints):
    """Palm centre and normal (root frame) for a hand without a description.

    Normal: the mean direction in which the fingertips move from the straight to the open
    pose, made perpendicular to the mean finger direction (root origin -> fingertips).
    Centre: the centroid of the root link's geoms, moved along the normal onto its surface.
    """
    data = mujoco.MjData(m)

    geom_link = np.asarray(hand.geom_link)

    def tip_positions(joints):  # mean geom centre of each fingertip link
        data.qpos[:] = np.concatenate([np.zeros(3), [1.0, 0.0, 0.0, 0.0], joints])
        mujoco.mj_kinematics(m, data)
        return np.array(
            [data.geom_xpos[hand.geom_ids[geom_link == t]].mean(axis=0) for t in tips]
        ).reshape(-1, 3)

    straight = np.clip(0.0, np.asarray(hand.lower), np.asarray(hand.upper))
    a, b = tip_positions(straight), tip_positions(np.asarray(open_joints))
    along = a.mean(axis=0) if len(tips) else np.array([0.0, 0.0, 1.0])
    along = along / max(np.linalg.norm(along), 1e-12)
    move = (b - a).mean(axis=0) if len(tips) else np.zeros(3)
    normal = move - (move @ along) * along
    if np.linalg.norm(normal) < 1e-9:
        normal = np.cross(along, [1.0, 0.0, 0.0] if abs(along[0]) < 0.9 else [0.0, 1.0, 0.0])
    normal = normal / np.linalg.norm(normal)
    tip_positions(straight)  # leaves data at the straight pose: geom poses of the root link
    own = np.flatnonzero(np.asarray(hand.geom_link) == 0)
    gids = hand.geom_ids
    xpos = data.geom_xpos[gids]
    xmat = data.geom_xmat[gids].reshape(-1, 3, 3)
    centroid = xpos[own].mean(axis=0)
    far = centroid + normal * float(np.max(np.linalg.norm(xpos[own] - centroid, axis=1)) + 0.1)
    t = 0.0
    for _ in range(64):  # sphere-trace the root link's SDF from outside towards the centroid
        x = far - t * normal
        d = float(link_sdf(hand, xpos, xmat, jnp.asarray(x[None], jnp.float32))[0, 0])
        if d < 1e-6:
            break
        t += d
    return far - t * normal, normal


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
    """World poses of the collision geoms by forward kinematics (`kinematics.geom_poses`,
    MuJoCo's arithmetic for free, hinge and slide joints; MJX's ``kinematics`` for a model
    with other joints).

    Args:
      hand: the hand.
      qpos: (7 + J,) hand qpos (the wrist quaternion need not be unit).

    Returns:
      xpos (G, 3) and xmat (G, 3, 3) of our geoms.
    """
    with jax.named_scope("hand.geom_poses"):
        if kinematics.supports(hand.model):
            return kinematics.geom_poses(hand.model, qpos, hand.geom_ids)
        data = mjx.make_data(hand.model).replace(qpos=qpos)
        data = mjx.kinematics(hand.model, data)
        return data.geom_xpos[hand.geom_ids], data.geom_xmat[hand.geom_ids]


def samples_and_jacobian(hand: Hand, wrist_pos: jax.Array, wrist_rot: jax.Array,
                         q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The hand's surface samples (P, 3), world frame, and their Jacobian (P, 3, J) with
    respect to the finger joints q (J,), the wrist at ``wrist_pos`` (3,), ``wrist_rot``
    (3, 3): one forward pass (`kinematics.forward`), the Jacobian analytic
    (`kinematics.point_jacobian`); for a model `kinematics.supports`."""
    local = qpos_from(jnp.zeros(3, q.dtype), jnp.array([1.0, 0.0, 0.0, 0.0], q.dtype), q)
    xpos, xmat, xanchor, xaxis = kinematics.forward(hand.model, local)
    gpos, gmat = kinematics.geom_poses_of(hand.model, xpos, xmat, hand.geom_ids)
    points, _ = surface_points_from_poses(hand, gpos, gmat)  # wrist frame
    body = np.asarray(hand.model.geom_bodyid)[hand.geom_ids[hand.point_geom]]
    jac = kinematics.point_jacobian(hand.model, xanchor, xaxis, points, body,
                                    7 + np.arange(hand.num_joints))
    return points @ wrist_rot.T + wrist_pos, jnp.einsum("ij,pjk->pik", wrist_rot, jac)


def tip_probes(hand: Hand, xpos: jax.Array, xmat: jax.Array) -> jax.Array:
    """(Q, 3) the fingertip probes (`Hand.probe_local`) placed by geom poses xpos (G, 3),
    xmat (G, 3, 3), in their frame."""
    with jax.named_scope("hand.tip_probes"):
        if not hand.probe_blocks:
            return jnp.zeros((0, 3), xpos.dtype)
        return jnp.concatenate([mat3.transform(hand.probe_local[a:b], xmat[g], xpos[g])
                                for g, a, b in hand.probe_blocks])


def clearance_probes(hand: Hand, xpos: jax.Array, xmat: jax.Array
                     ) -> tuple[jax.Array, jax.Array]:
    """The clearance probes of every collision geom placed by geom poses xpos (G, 3), xmat
    (G, 3, 3): points (C, 3) in their frame and radii (C,). ``min(d(points) - radii)`` over
    a signed distance d reads the hand's gap to that surface from above, to ~0.1-0.5 mm
    (`geometry.clearance_probes`), where the surface samples read it up to ~3 mm long."""
    with jax.named_scope("hand.clearance_probes"):
        if hand.clearance_local is None:
            raise ValueError("this Hand has no clearance probes (built by load_hand)")
        g = hand.clearance_geom
        points = mat3.transform(hand.clearance_local, xmat[g], xpos[g])
        return points, hand.clearance_radius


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
            points.append(mat3.transform(hand.points_local[a:b], xmat[g], xpos[g]))
            normals.append(mat3.apply(xmat[g], hand.normals_local[a:b]))
        return jnp.concatenate(points), jnp.concatenate(normals)


def geom_sdf(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array,
             mesh_nearest: int = 0) -> jax.Array:
    """Signed distance of each query point to each collision geom.

    Primitives are exact; a mesh geom is its convex hull (exact inside, a lower bound of the
    distance outside: see `geometry.convex_sdf`).

    Args:
      hand: the hand (its geom_type and geom_hull are static).
      xpos: (G, 3) geom positions (from geom_poses).
      xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points.
      mesh_nearest: k > 0: a mesh geom's hull is evaluated only at the k query points nearest
        its origin (one (k, F) product instead of (M, F): the hulls' hundreds of planes are
        most of the cost); the other points read their distance to the hull's bounding ball
        (`Hand.hull_radius`), floored at 0: a lower bound, and never inside. Exact for every
        point inside a hull whenever at most k points lie in its bounding ball
        (`mesh_nearest_misses` counts those it can miss). 0: every point (exact).

    Returns:
      (M, G) signed distances, negative inside, our geom order.
    """
    with jax.named_scope("hand.geom_sdf"):
        per_point = jax.vmap(geometry.primitive_sdf, in_axes=(None, None, 0))
        per_geom = jax.vmap(per_point, in_axes=(None, 0, 1), out_axes=1)
        local = mat3.apply_t(xmat, x[:, None, :] - xpos[None])  # (M, G, 3): R^T (x - p)
        m = x.shape[0]
        nearest = mesh_nearest if 0 < mesh_nearest < m else 0
        blocks, order = [], []
        for t in np.unique(hand.geom_type):
            idx = np.flatnonzero(hand.geom_type == t)
            if t == geometry.MESH and nearest:
                blocks.append(_mesh_sdf_nearest(hand, local[:, idx], idx, nearest))
            elif t == geometry.MESH:  # one (M k, 3) @ (3, F) product per distinct hull
                cols_of = [np.flatnonzero(hand.geom_hull[idx] == h)
                           for h in np.unique(hand.geom_hull[idx])]
                parts = [
                    geometry.convex_sdf_points(
                        local[:, idx[c]].reshape(-1, 3), hand.hull_planes[hand.geom_hull[idx[c[0]]]]
                    ).reshape(m, c.size)
                    for c in cols_of
                ]
                blocks.append(jnp.concatenate(parts, axis=1))
                idx = np.concatenate([idx[c] for c in cols_of])
            else:
                blocks.append(per_geom(int(t), hand.geom_size[idx], local[:, idx]))
            order.append(idx)
        dist = jnp.concatenate(blocks, axis=1)
        return dist[:, np.argsort(np.concatenate(order))]


def _mesh_sdf_nearest(hand: Hand, local: jax.Array, geoms: np.ndarray, k: int) -> jax.Array:
    """(M, n) `geom_sdf`'s columns of the mesh geoms ``geoms`` (n,) with ``mesh_nearest`` k,
    from the query points in their frames, local (M, n, 3): all n in one batched block."""
    hulls = np.asarray(hand.geom_hull)[geoms]
    r = jnp.sqrt(jnp.sum(local**2, axis=-1) + 1e-12).T  # (n, M)
    _, near = jax.lax.top_k(-jax.lax.stop_gradient(r), k)  # (n, k)
    pts = jnp.take_along_axis(jnp.swapaxes(local, 0, 1), near[..., None], axis=1)  # (n, k, 3)
    inside = jax.vmap(geometry.convex_sdf_points)(pts, hand.hull_planes[hulls])  # (n, k)
    ball = jnp.maximum(r - hand.hull_radius[hulls][:, None], 0.0)
    return ball.at[np.arange(len(geoms))[:, None], near].set(inside).T


def mesh_nearest_misses(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array,
                        mesh_nearest: int) -> jax.Array:
    """() int: query points inside some mesh geom's bounding ball but not among that geom's
    ``mesh_nearest`` nearest, summed over the mesh geoms (0: `geom_sdf` with ``mesh_nearest``
    is exact at every point inside the hand). Args as `geom_sdf`."""
    idx = np.flatnonzero(hand.geom_type == geometry.MESH)
    if idx.size == 0 or not 0 < mesh_nearest < x.shape[0]:
        return jnp.zeros((), jnp.int32)
    local = mat3.apply_t(xmat[idx], x[:, None, :] - xpos[None, idx])
    inside = jnp.sum(local**2, axis=-1) < hand.hull_radius[hand.geom_hull[idx]] ** 2  # (M, H)
    return jnp.sum(jnp.maximum(jnp.sum(inside, axis=0) - mesh_nearest, 0))


def hand_sdf(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array,
             mesh_nearest: int = 0) -> jax.Array:
    """Signed distance to the union of the hand's collision geoms.

    Args:
      hand: the hand.
      xpos: (G, 3) geom positions (from geom_poses).
      xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points.
      mesh_nearest: see `geom_sdf` (0: exact).

    Returns:
      (M,) signed distances, negative inside the hand.
    """
    with jax.named_scope("hand.hand_sdf"):
        return jnp.min(geom_sdf(hand, xpos, xmat, x, mesh_nearest), axis=1)


def deepest_sdf(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array,
                k: int) -> jax.Array:
    """Signed distances to the hand of the k query points deepest in it, differentiable,
    chosen by a pass without gradient. The backward pass of `hand_sdf` over every point and
    geom is most of its cost, and only points inside the hand have a gradient in a
    penetration term: a sum of ``max(0, -d)`` over the result equals the one over every point
    whenever at most k points are inside the hand, no mesh geom has more than k points in its
    bounding ball (the ranking pass tests each mesh geom against its k nearest points,
    `geom_sdf`'s ``mesh_nearest``; `mesh_nearest_misses`) and at most k / 4 of the k in it
    (the exact pass tests each against its k / 4 nearest of them).

    Args:
      hand: the hand. xpos: (G, 3) geom positions. xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points. k: how many; k <= 0 or k >= M: every point.

    Returns:
      (min(k, M),) signed distances, negative inside the hand (any order).
    """
    if not 0 < k < x.shape[0]:
        return hand_sdf(hand, xpos, xmat, x)
    with jax.named_scope("hand.deepest_sdf"):
        deep = deepest_indices(hand, xpos, xmat, x, k)
        return hand_sdf(hand, xpos, xmat, x[deep], mesh_nearest=max(k // 4, 1))


def deepest_indices(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array,
                    k: int) -> jax.Array:
    """(k,) int32 indices of the k query points deepest in the hand: `deepest_sdf`'s ranking
    pass (no gradient; each mesh geom tested against its k nearest points), 0 < k < M.

    Args:
      hand: the hand. xpos: (G, 3) geom positions. xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points. k: how many.
    """
    rank = jax.lax.stop_gradient(hand_sdf(hand, xpos, xmat, x, mesh_nearest=k))
    return jax.lax.top_k(-rank, k)[1]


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
        geom_link = np.asarray(hand.geom_link)
        # one min over each link's own columns: no (M, L, G) masked broadcast (whose fused
        # reduction the GPU compiler took minutes over); 1e6 for a link without geoms
        return jnp.stack([jnp.min(dist[:, geom_link == k], axis=1) if np.any(geom_link == k)
                          else jnp.full(dist.shape[:1], 1e6, dist.dtype)
                          for k in range(hand.num_links)], axis=1)


def other_link_depth(hand: Hand, xpos: jax.Array, xmat: jax.Array, x: jax.Array,
                     x_link: np.ndarray, excluded: np.ndarray) -> jax.Array:
    """How deep each query point lies in the hand's links other than its own, m.

    Equals ``max_l max(0, -link_sdf[:, l])`` over the links l not excluded for the point's
    link, computed over the (M, G) geom distances: the depth in a union is the largest depth
    in its members. (Reducing `link_sdf`'s (M, L, G) tensor instead made one fused reduction
    that took the GPU compiler minutes: benchmarks/results/compile_time.md.)

    Args:
      hand: the hand. xpos: (G, 3) geom positions. xmat: (G, 3, 3) geom orientations.
      x: (M, 3) world query points.
      x_link: (M,) int (static), the link each query point belongs to.
      excluded: (L, L) bool (static), True where link j is ignored for points of link i
        (`Hand.link_exclusion`).

    Returns:
      (M,) max(0, -sdf) over the geoms of the links not excluded for each point, m.
    """
    with jax.named_scope("hand.other_link_depth"):
        dist = geom_sdf(hand, xpos, xmat, x)  # (M, G)
        skip = np.asarray(excluded)[np.asarray(x_link)][:, np.asarray(hand.geom_link)]
        return jnp.max(jnp.where(skip, 0.0, jnp.maximum(0.0, -dist)), axis=1)


def default_open_joints(hand: Hand) -> jax.Array:
    """The hand's relaxed, slightly open posture (``hand.open_joints``, from ``hand.toml``).

    Args:
      hand: the hand.

    Returns:
      (J,) joint angles, rad, inside the limits, coupled joints equal.
    """
    return hand.open_joints
