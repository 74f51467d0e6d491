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
cylinder or a mesh pad it is a lower bound that misses only what sticks out of the
inscribed spheres (corners). The pairs are the geom pairs of links MuJoCo's collision filter
lets collide (`Hand.link_exclusion`), each tested from the side whose spheres are exact
(sphere, capsule), or from both sides when neither is. The Shadow Hand: 36 geoms, 539
spheres, 5885 pairs (1069 against the five mesh pads: `pair_depths`' ``mesh_nearest``).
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

_SLICES = 28  # candidate centres along a mesh hull's first axis (a quarter along its second)
MIN_MESH_RADIUS_FRACTION = 0.25
_RANK = {geometry.SPHERE: 0, geometry.CAPSULE: 0, geometry.CYLINDER: 1, geometry.MESH: 1,
         geometry.BOX: 2}  # 0: the spheres are the geom exactly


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
      (S,), float64.
    """
    geom, local, radius = [], [], []
    for g, (t, s, h) in enumerate(zip(geom_type, geom_size, hulls)):
        c, r = _mesh_spheres(*h) if int(t) == geometry.MESH else _primitive_spheres(int(t), s)
        geom.append(np.full(len(r), g, np.int32))
        local.append(c)
        radius.append(r)
    return np.concatenate(geom), np.concatenate(local), np.concatenate(radius)


def build_pairs(
    sphere_geom: np.ndarray,
    geom_type: np.ndarray,
    geom_link: np.ndarray,
    link_exclusion: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The (sphere, geom) tests: geom pairs of colliding links, each from the exact side.

    Geoms a, b of links that MuJoCo may collide (`Hand.link_exclusion` False) are tested as
    spheres(a) against geom b when rank(a) < rank(b), or ranks equal and (a < b, or neither
    is exact) — rank 0 sphere/capsule (their spheres are the geom), 1 cylinder/mesh, 2 box.

    Returns:
      pair_sphere (K,) int32 sphere index, pair_geom (K,) int32 geom index, sorted by geom.
    """
    num = len(geom_type)
    rank = np.array([_RANK[int(t)] for t in geom_type])
    tested = np.zeros((num, num), dtype=bool)
    for a in range(num):
        for b in range(num):
            if geom_link[a] == geom_link[b] or link_exclusion[geom_link[a], geom_link[b]]:
                continue
            tested[a, b] = rank[a] < rank[b] or (rank[a] == rank[b] and (a < b or rank[a] > 0))
    pair_sphere, pair_geom = [], []
    for b in range(num):
        for a in np.flatnonzero(tested[:, b]):
            s = np.flatnonzero(sphere_geom == a)
            pair_sphere.append(s)
            pair_geom.append(np.full(s.size, b))
    if not pair_sphere:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    return (np.concatenate(pair_sphere).astype(np.int32),
            np.concatenate(pair_geom).astype(np.int32))


def sphere_centres(hand, xpos: jax.Array, xmat: jax.Array) -> jax.Array:
    """(S, 3) world centres of the inscribed spheres (radii: ``hand.sphere_radius``).

    Args:
      hand: a `hand.Hand` with its spheres.
      xpos: (G, 3) geom positions. xmat: (G, 3, 3) geom orientations.
    """
    sg = hand.sphere_geom
    return jnp.einsum("sij,sj->si", xmat[sg], hand.sphere_local) + xpos[sg]


def object_depths(hand, obj: sdf_lib.ObjectSDF, xpos: jax.Array, xmat: jax.Array) -> jax.Array:
    """(S,) how deep each inscribed sphere is in the object, r_s - sdf(c_s), m (negative:
    clear of it by that much). The geoms' true depth, where the surface samples can miss an
    edge between them.

    Args:
      hand: a `hand.Hand` with its spheres. obj: the object's SDF (its internal frame).
      xpos: (G, 3) geom positions. xmat: (G, 3, 3) geom orientations.
    """
    return hand.sphere_radius - sdf_lib.sdf_values(obj, sphere_centres(hand, xpos, xmat))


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
