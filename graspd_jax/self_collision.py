"""Self-collision of a hand by sphere proxies: cheap, and exact where the contacts happen.

Surface samples see a link inside another only where a sample happens to fall: at 768 samples
the Shadow Hand's distal pads carry ~11 each, and a thumb pad 13 mm deep in the index pad
(MuJoCo's contact depth) showed as 4 mm, at 384 samples as nothing. Here every collision geom
is filled with spheres inscribed in it (built once at load, numpy):

  sphere   itself
  capsule  spheres of its radius along its axis, centres half a radius apart (the valleys
           between them are 3 % of the radius)
  cylinder spheres of its radius along its axis, or of its half-height over a disc when flat
  box      spheres of its smallest half-extent on a grid over the other two axes
  mesh     along the hull's principal axis, the largest ball inside each slice (the
           Chebyshev centre of the slice, a small LP), centres half a radius apart

and the depth of a pair is ``max(0, r_s - sdf_b(c_s))``: the overlap of sphere s (of geom a)
with geom b, whose SDF (`geometry.primitive_sdf`; for a mesh its hull's planes, reduced to
a polytope at most HULL_TOLERANCE larger: 116 of 2324 planes for the thumb pad) is exact
inside.
For a capsule or a sphere that is the exact depth between the two geoms; for a box, a
cylinder or a mesh pad it is a lower bound that misses what sticks out of the inscribed
spheres: a pad's rim, a cylinder's rims, a box's edges. Those geoms therefore also carry
points on their surface, spheres of radius 0 after all the inscribed ones (`Hand.solid_spheres`
counts those): a mesh's hull vertices (farthest-point subset of `MESH_SURFACE_POINTS`), a
cylinder's two rims and a box's twelve edges at most `EDGE_SPACING` apart. The pairs are the
geom pairs of links MuJoCo's collision filter lets collide (`Hand.link_exclusion`), each
tested from the side whose spheres are exact (sphere, capsule), or from both sides when
neither is; a pair whose sphere never came within `REACH_SLACK` of the geom in
`REACH_POSES` random poses is left out (`reachable`), and so is a surface point buried in
another geom of its own link.

The Shadow Hand: 36 geoms, 539 inscribed spheres and 2027 surface points, 9192 pairs (4722
against the five mesh pads: `pair_depths`' ``mesh_nearest``). MuJoCo C's hand-hand contacts
0-3 mm deep on 3000 random joint vectors (`benchmarks/self_collision.py --per-pair`): the same
two geoms read short of MuJoCo by p95 0.15 mm, at most 0.88 mm (inscribed spheres alone, 5885
pairs: p95 0.45, max 2.16 mm: a thumb pad's rim into a palm box, a knuckle cylinder's rim into
the thumb pad, pad against pad).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import geometry
from graspd_jax import sdf as sdf_lib

SPACING = 0.5  # centre spacing along an axis, in sphere radii
MESH_SPACING = 0.6  # between the balls inscribed in a mesh hull, in radii
BOX_SPACING = 1.0  # centre spacing of a box's grid, in sphere radii
MAX_SPHERES_PER_GEOM = 64
HULL_TOLERANCE = 3e-4  # m: a mesh geom's SDF here uses planes whose polytope sticks out <= this

_RANK = {geometry.SPHERE: 0, geometry.CAPSULE: 0, geometry.CYLINDER: 1, geometry.MESH: 1,
         geometry.BOX: 2}  # 0: the spheres are the geom exactly
MESH_SURFACE_POINTS = 192  # hull vertices a mesh geom carries as radius-0 spheres
EDGE_SPACING = 4e-3  # m, between the surface points on a cylinder's rims and a box's edges

REACH_SLACK = 5e-3  # m: a pair never this close in REACH_POSES random poses is not tested
REACH_POSES = 2048

_SLICES = 28  # candidate centres along a mesh hull's first axis (a quarter along its second)
MIN_MESH_RADIUS_FRACTION = 0.25


def _line(half: float, radius: float, spacing: float) -> np.ndarray:
    """Evenly spaced centres on [-half, half], at most spacing * radius apart."""
    if half <= 0:
        return np.zeros(1)
    n = int(np.ceil(2 * half / (spacing * radius))) + 1
    return np.linspace(-half, half, n)


def _grid(half_u: float, half_v: float, radius: float, spacing: float) -> np.ndarray:
    """(n, 2) grid over [-half_u, half_u] x [-half_v, half_v], at most MAX_SPHERES_PER_GEOM."""
    while True:
        u, v = _line(half_u, radius, spacing), _line(half_v, radius, spacing)
        if u.size * v.size <= MAX_SPHERES_PER_GEOM:
            return np.stack(np.meshgrid(u, v, indexing="ij"), axis=-1).reshape(-1, 2)
        spacing *= 1.25


def _primitive_spheres(geom_type: int, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (n, 3) and radii (n,) of the spheres inscribed in one primitive (geom frame)."""
    if geom_type == geometry.SPHERE:
        return np.zeros((1, 3)), np.array([size[0]])
    if geom_type == geometry.CAPSULE:
        r, h = float(size[0]), float(size[1])
        z = _line(h, r, SPACING)
        return np.stack([0 * z, 0 * z, z], axis=1), np.full(z.size, r)
    if geom_type == geometry.CYLINDER:
        r, h = float(size[0]), float(size[1])
        if h >= r:
            z = _line(h - r, r, SPACING)
            return np.stack([0 * z, 0 * z, z], axis=1), np.full(z.size, r)
        uv = _grid(r - h, r - h, h, BOX_SPACING)
        uv = uv[np.linalg.norm(uv, axis=1) <= r - h + 1e-12]
        return np.concatenate([uv, np.zeros((len(uv), 1))], axis=1), np.full(len(uv), h)
    if geom_type == geometry.BOX:
        s = np.asarray(size[:3], np.float64)
        k = int(np.argmin(s))
        rho = float(s[k])
        others = [i for i in range(3) if i != k]
        uv = _grid(s[others[0]] - rho, s[others[1]] - rho, rho, BOX_SPACING)
        c = np.zeros((len(uv), 3))
        c[:, others[0]], c[:, others[1]] = uv[:, 0], uv[:, 1]
        return c, np.full(len(uv), rho)
    raise ValueError(f"unsupported geom type {geom_type}")


def _mesh_spheres(vertices: np.ndarray, planes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (n, 3) and radii (n,) of balls inscribed in a convex hull.

    Candidate centres lie on a grid over the hull's two principal axes (a, e1, of its
    vertices); each gets the largest ball centred on its line along the third axis e2 and
    inside every face plane: maximise r subject to n_f . (c0 + t a + u e1 + w e2) + r <= d_f
    over (w, r) (scipy's HiGHS LP). Kept: balls of at least MIN_MESH_RADIUS_FRACTION of the
    largest, largest first, none whose centre is closer than MESH_SPACING radii to a kept one.
    ``planes`` (F, 4) are the hull's (n, d) rows (unit outward n), as the SDF uses them.
    """
    from scipy.optimize import linprog

    n, d = planes[:, :3], planes[:, 3]
    c0 = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - c0, full_matrices=False)
    a, e1, e2 = vt[0], vt[1], vt[2]
    ta, tu = (vertices - c0) @ a, (vertices - c0) @ e1
    centres, radii = [], []
    a_ub = np.stack([n @ e2, np.ones(len(n))], axis=1)
    for t in np.linspace(ta.min(), ta.max(), _SLICES)[1:-1]:
        for u in np.linspace(tu.min(), tu.max(), _SLICES // 4)[1:-1]:
            base = c0 + t * a + u * e1
            res = linprog(c=[0.0, -1.0], A_ub=a_ub, b_ub=d - n @ base,
                          bounds=[(None, None), (0.0, None)], method="highs")
            if res.status == 0 and res.x[1] > 0:
                centres.append(base + res.x[0] * e2)
                radii.append(res.x[1])
    if not centres:
        raise ValueError("a mesh hull with no inscribed ball (degenerate hull)")
    centres, radii = np.asarray(centres), np.asarray(radii)
    chosen: list[int] = []
    for i in np.argsort(-radii, kind="stable"):
        if radii[i] < MIN_MESH_RADIUS_FRACTION * radii.max():
            break
        if all(np.linalg.norm(centres[i] - centres[j]) >= MESH_SPACING * radii[j]
               for j in chosen):
            chosen.append(int(i))
        if len(chosen) == MAX_SPHERES_PER_GEOM:
            break
    return centres[chosen], radii[chosen]


def _surface_points(geom_type: int, size: np.ndarray,
                    hull: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """(n, 3) points on a geom's surface where its inscribed spheres leave it uncovered
    (geom frame): none for a sphere or a capsule (their spheres are the geom), a cylinder's
    two rims and a box's corners and edges at most `EDGE_SPACING` apart, and
    `MESH_SURFACE_POINTS` of a mesh hull's vertices (farthest-point subset; ``hull`` its
    (vertices (V, 3), planes (F, 4)))."""
    if geom_type in (geometry.SPHERE, geometry.CAPSULE):
        return np.zeros((0, 3))
    if geom_type == geometry.CYLINDER:
        r, h = float(size[0]), float(size[1])
        n = max(8, int(np.ceil(2 * np.pi * r / EDGE_SPACING)))
        a = 2 * np.pi * np.arange(n) / n
        ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        return np.concatenate([np.concatenate([ring, np.full((n, 1), z)], axis=1)
                               for z in (-h, h)])
    if geom_type == geometry.BOX:
        s = np.asarray(size[:3], np.float64)
        pts = []
        for k in range(3):  # the four edges along axis k
            t = np.linspace(-s[k], s[k], max(2, int(np.ceil(2 * s[k] / EDGE_SPACING)) + 1))
            for sign_u in (-1.0, 1.0):
                for sign_v in (-1.0, 1.0):
                    p = np.zeros((t.size, 3))
                    u, v = [i for i in range(3) if i != k]
                    p[:, k], p[:, u], p[:, v] = t, sign_u * s[u], sign_v * s[v]
                    pts.append(p)
        return np.unique(np.round(np.concatenate(pts), 12), axis=0)
    if geom_type == geometry.MESH:
        vertices, planes = hull
        v = np.asarray(vertices, np.float64)
        on_hull = np.max(v @ planes[:, :3].T - planes[:, 3], axis=1) > -1e-6
        v = v[on_hull] if on_hull.any() else v
        return v[geometry.farthest_point_subset(v, min(MESH_SURFACE_POINTS, len(v)))]
    raise ValueError(f"unsupported geom type {geom_type}")


def build_spheres(
    geom_type: np.ndarray,
    geom_size: np.ndarray,
    hulls: list[tuple[np.ndarray, np.ndarray] | None],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inscribed spheres of every geom (numpy, once per hand).

    Args:
      geom_type: (G,) mujoco.mjtGeom values.
      geom_size: (G, 3) MuJoCo geom_size.
      hulls: (G,) per geom, its convex hull (vertices (V, 3), planes (F, 4) rows (n, d)) in
        the geom frame for a mesh, None for a primitive.

    Returns:
      sphere_geom (S,) int32, sphere_local (S, 3) centres in the geom frame, sphere_radius
      (S,) float64, and the number of inscribed spheres: they come first, the surface points
      (`_surface_points`, radius 0) after them.
    """
    geom, local, radius = [], [], []
    meshes: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}  # a hull shared by geoms
    for g, (t, s, h) in enumerate(zip(geom_type, geom_size, hulls)):
        if int(t) == geometry.MESH:
            key = (id(h[0]), id(h[1]))
            c, r = meshes[key] if key in meshes else meshes.setdefault(key, _mesh_spheres(*h))
        else:
            c, r = _primitive_spheres(int(t), s)
        geom.append(np.full(len(r), g, np.int32))
        local.append(c)
        radius.append(r)
    solid = sum(len(r) for r in radius)
    for g, (t, s, h) in enumerate(zip(geom_type, geom_size, hulls)):
        p = _surface_points(int(t), s, h)
        geom.append(np.full(len(p), g, np.int32))
        local.append(p)
        radius.append(np.zeros(len(p)))
    return np.concatenate(geom), np.concatenate(local), np.concatenate(radius), solid


def build_pairs(
    sphere_geom: np.ndarray,
    geom_type: np.ndarray,
    geom_link: np.ndarray,
    link_exclusion: np.ndarray,
    solid: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The (sphere, geom) tests: geom pairs of colliding links, each from the exact side.

    Geoms a, b of links that MuJoCo may collide (`Hand.link_exclusion` False) are tested as
    spheres(a) against geom b when rank(a) < rank(b), or ranks equal and (a < b, or neither
    is exact) — rank 0 sphere/capsule (their spheres are the geom), 1 cylinder/mesh, 2 box.
    The surface points (the spheres from index ``solid`` on; None: there are none) of a
    geom a are tested against every geom b that is not exact: whatever of a lies outside
    its inscribed spheres and inside b.

    Returns:
      pair_sphere (K,) int32 sphere index, pair_geom (K,) int32 geom index, sorted by geom.
    """
    num = len(geom_type)
    rank = np.array([_RANK[int(t)] for t in geom_type])
    tested = np.zeros((num, num), dtype=bool)  # a's inscribed spheres against b
    surface = np.zeros((num, num), dtype=bool)  # a's surface points against b
    for a in range(num):
        for b in range(num):
            if geom_link[a] == geom_link[b] or link_exclusion[geom_link[a], geom_link[b]]:
                continue
            tested[a, b] = rank[a] < rank[b] or (rank[a] == rank[b] and (a < b or rank[a] > 0))
            surface[a, b] = rank[b] > 0
    is_point = np.arange(sphere_geom.size) >= (sphere_geom.size if solid is None else solid)
    pair_sphere, pair_geom = [], []
    for b in range(num):
        for a in range(num):
            s = np.flatnonzero((sphere_geom == a)
                               & ((tested[a, b] & ~is_point) | (surface[a, b] & is_point)))
            pair_sphere.append(s)
            pair_geom.append(np.full(s.size, b))
    if not pair_sphere:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    return (np.concatenate(pair_sphere).astype(np.int32),
            np.concatenate(pair_geom).astype(np.int32))


def bounding_radius(geom_type: np.ndarray, geom_size: np.ndarray,
                    hull_radius: np.ndarray) -> np.ndarray:
    """(G,) radius of the ball about each geom's origin that holds it, m (a mesh geom's:
    ``hull_radius`` (G,), its hull's; the other entries are not read)."""
    out = np.empty(len(geom_type))
    for g, (t, s) in enumerate(zip(geom_type, np.asarray(geom_size, np.float64))):
        out[g] = {geometry.SPHERE: s[0], geometry.CAPSULE: s[0] + s[1],
                  geometry.CYLINDER: np.hypot(s[0], s[1]), geometry.BOX: np.linalg.norm(s[:3]),
                  geometry.MESH: hull_radius[g]}[int(t)]
    return out


def reachable(pair_sphere: np.ndarray, pair_geom: np.ndarray, sphere_geom: np.ndarray,
              sphere_local: np.ndarray, sphere_radius: np.ndarray, bound: np.ndarray,
              geom_pos: np.ndarray, geom_mat: np.ndarray,
              slack: float = REACH_SLACK) -> np.ndarray:
    """(K,) True for the pairs whose sphere came within ``slack`` of its geom's bounding ball
    in some pose: the others cannot overlap in any pose like them (numpy).

    Args:
      pair_sphere, pair_geom: (K,) the pairs (`build_pairs`).
      sphere_geom: (S,) their geoms. sphere_local: (S, 3) centres, geom frame.
      sphere_radius: (S,). bound: (G,) `bounding_radius`.
      geom_pos: (N, G, 3), geom_mat: (N, G, 3, 3) the geoms' world poses in N poses.
    """
    # geoms first (their bounding balls), then the spheres of the geom pairs that came near
    dist = np.linalg.norm(geom_pos[:, :, None] - geom_pos[:, None, :], axis=-1).min(axis=0)
    near = (dist - bound[:, None] - bound[None, :])[sphere_geom[pair_sphere], pair_geom] < slack
    s, b = pair_sphere[near], pair_geom[near]
    local = np.asarray(sphere_local, np.float32)
    gap = np.full(s.size, np.inf, np.float32)
    for start in range(0, geom_pos.shape[0], 64):
        pos = np.asarray(geom_pos[start:start + 64], np.float32)
        mat = np.asarray(geom_mat[start:start + 64], np.float32)
        centres = np.einsum("nsij,sj->nsi", mat[:, sphere_geom], local) + pos[:, sphere_geom]
        d = centres[:, s] - pos[:, b]
        gap = np.minimum(gap, np.sqrt(np.einsum("nki,nki->nk", d, d).min(axis=0)))
    near[near] = gap - sphere_radius[s] - bound[b] < slack
    return near


def sphere_centres(hand, xpos: jax.Array, xmat: jax.Array, n: int | None = None) -> jax.Array:
    """(S, 3) world centres of the inscribed spheres (radii: ``hand.sphere_radius``).

    Args:
      hand: a `hand.Hand` with its spheres.
      xpos: (G, 3) geom positions. xmat: (G, 3, 3) geom orientations.
      n: static, only the first n (None: all).
    """
    sg = hand.sphere_geom[:n]
    return jnp.einsum("sij,sj->si", xmat[sg], hand.sphere_local[:n]) + xpos[sg]


def object_depths(hand, obj: sdf_lib.ObjectSDF, xpos: jax.Array, xmat: jax.Array) -> jax.Array:
    """(S',) how deep each inscribed sphere is in the object, r_s - sdf(c_s), m (negative:
    clear of it by that much; the first `Hand.solid_spheres`, not the surface points). The
    geoms' true depth, where the surface samples can miss an edge between them.

    Args:
      hand: a `hand.Hand` with its spheres. obj: the object's SDF (its internal frame).
      xpos: (G, 3) geom positions. xmat: (G, 3, 3) geom orientations.
    """
    n = hand.solid_spheres or hand.sphere_geom.size
    return hand.sphere_radius[:n] - sdf_lib.sdf_values(obj, sphere_centres(hand, xpos, xmat, n))


def pair_depths(hand, xpos: jax.Array, xmat: jax.Array, mesh_nearest: int = 0,
                margin: float = 0.0) -> jax.Array:
    """Overlap of every tested (sphere, geom) pair, m.

    Args:
      hand: a `hand.Hand` with its spheres (`load_hand` builds them).
      xpos: (G, 3) geom positions (`hand.geom_poses`).
      xmat: (G, 3, 3) geom orientations.
      mesh_nearest: k > 0: a mesh geom (its hull's ~100 planes are most of the cost) is
        tested only against the k of its paired spheres nearest its bounding ball
        (`Hand.hull_radius`); the others read 0. Exact while at most k of them reach the ball
        (in 8192 random joint vectors of the Shadow Hand, fingers crossed through each other
        included, at most 63 did, p99 39; far fewer at a grasp). 0: every pair (exact).
      margin: m, added to every sphere's radius: a pair reads its overlap plus this much,
        and a pair closer than this reads the shortfall (0: the overlap itself).

    Returns:
      (K,) max(0, r_s + margin - sdf_b(c_s)) per pair, in the order of the pairs (sorted by
      geom).
    """
    with jax.named_scope("self_collision.pair_depths"):
        ps, pg = hand.self_pair_sphere, hand.self_pair_geom
        if ps.size == 0:
            return jnp.zeros((0,), xpos.dtype)
        centres = sphere_centres(hand, xpos, xmat)
        types = np.asarray(hand.geom_type)[pg]
        blocks, order = [], []
        for t in np.unique(types[types != geometry.MESH]):  # one block per primitive type
            k = np.flatnonzero(types == t)
            local = jnp.einsum("ki,kij->kj", centres[ps[k]] - xpos[pg[k]], xmat[pg[k]])
            sdf = jax.vmap(lambda size, x, t=int(t): geometry.primitive_sdf(t, size, x))(
                hand.geom_size[pg[k]], local)
            blocks.append(jnp.maximum(0.0, hand.sphere_radius[ps[k]] + margin - sdf))
            order.append(k)
        for b in np.unique(pg[types == geometry.MESH]):  # a mesh geom: its own hull's planes
            k = np.flatnonzero(pg == b)
            s = ps[k]
            local = (centres[s] - xpos[b]) @ xmat[b]  # R^T (c - p)
            hull = int(hand.geom_hull[b])
            if 0 < mesh_nearest < s.size:
                blocks.append(_mesh_pair_depths(hand, local, s, hull, mesh_nearest, margin))
            else:
                sdf = geometry.convex_sdf_points(local, hand.self_hull_planes[hull])
                blocks.append(jnp.maximum(0.0, hand.sphere_radius[s] + margin - sdf))
            order.append(k)
        return jnp.concatenate(blocks)[np.argsort(np.concatenate(order))]


def _mesh_pair_depths(hand, local: jax.Array, spheres: np.ndarray, hull: int,
                      k: int, margin: float = 0.0) -> jax.Array:
    """(n,) `pair_depths` of one mesh geom's pairs with ``mesh_nearest`` k: local (n, 3) the
    spheres' centres in its frame, spheres (n,) their indices, hull its row of the hulls,
    margin added to the radii (m)."""
    radius = hand.sphere_radius[spheres] + margin
    gap = jnp.sqrt(jnp.sum(local**2, axis=-1) + 1e-12) - radius  # to the geom origin
    _, near = jax.lax.top_k(-jax.lax.stop_gradient(gap), k)
    sdf = geometry.convex_sdf_points(local[near], hand.self_hull_planes[hull])
    return jnp.zeros(spheres.size, local.dtype).at[near].set(
        jnp.maximum(0.0, radius[near] - sdf))
