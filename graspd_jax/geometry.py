"""Signed distance functions of MuJoCo collision geoms, in the geom's own frame.

Conventions follow MuJoCo's ``geom_size``: a sphere has radius ``size[0]``; a capsule has
radius ``size[0]`` and half-length ``size[1]`` of its axis segment along local z; a cylinder
radius ``size[0]`` and half-height ``size[1]`` along local z; a box has half-sizes
``size[:3]``. A mesh geom collides in MuJoCo through the convex hull of its (compiled,
re-centred) vertices; here it is that convex polytope, given by its face planes
``n . x <= d`` (``planes`` rows ``(n_x, n_y, n_z, d)``, unit outward n).

Distances are negative inside. The primitives' SDFs are exact. The polytope's SDF is
``max_f (n_f . x - d_f)``: exact inside and on the surface, a lower bound outside (exact where
the nearest surface point is inside a face; below the true distance near edges and vertices,
by a factor ~cos of the angle between the adjacent face normals). `reduce_planes` picks a
conservative subset of a dense hull's planes within a tolerance. Every function is for one
query point and has finite gradients everywhere, including the centre of a sphere, the axis
of a capsule or cylinder, the centre of a box and a polytope's edges and vertices (there the
gradient is some finite subgradient).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from graspd_jax.numerics import safe_norm

SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
MESH = int(mujoco.mjtGeom.mjGEOM_MESH)

PRIMITIVE_GEOM_TYPES = (SPHERE, CAPSULE, CYLINDER, BOX)
SUPPORTED_GEOM_TYPES = PRIMITIVE_GEOM_TYPES + (MESH,)
_PRIMITIVES = "sphere, capsule, cylinder or box"


def sphere_sdf(x: jax.Array, radius: jax.Array) -> jax.Array:
    """Signed distance to a sphere centred at the origin.

    Args:
      x: (3,) query point, geom frame.
      radius: () sphere radius.

    Returns:
      () signed distance.
    """
    return safe_norm(x) - radius


def capsule_sdf(x: jax.Array, radius: jax.Array, half_length: jax.Array) -> jax.Array:
    """Signed distance to a capsule whose axis segment is z in [-half_length, half_length].

    Args:
      x: (3,) query point, geom frame.
      radius: () capsule radius.
      half_length: () half-length of the axis segment.

    Returns:
      () signed distance.
    """
    z = jnp.clip(x[2], -half_length, half_length)
    return safe_norm(x - jnp.stack([0.0, 0.0, z]).astype(x.dtype)) - radius


def box_sdf(x: jax.Array, half_size: jax.Array) -> jax.Array:
    """Exact signed distance to an axis-aligned box centred at the origin.

    Args:
      x: (3,) query point, geom frame.
      half_size: (3,) half extents.

    Returns:
      () signed distance.
    """
    q = jnp.abs(x) - half_size
    # where, not maximum/minimum: those split the gradient in half at ties (on a face).
    outside = safe_norm(jnp.where(q > 0, q, 0.0))
    qmax = jnp.max(q)
    return outside + jnp.where(qmax <= 0, qmax, 0.0)


def cylinder_sdf(x: jax.Array, radius: jax.Array, half_height: jax.Array) -> jax.Array:
    """Exact signed distance to a cylinder with axis z, z in [-half_height, half_height].

    Args:
      x: (3,) query point, geom frame.
      radius: () cylinder radius.
      half_height: () half of the cylinder's height.

    Returns:
      () signed distance.
    """
    q = jnp.stack([safe_norm(x[:2]) - radius, jnp.abs(x[2]) - half_height])
    # outside both the radius and the height: distance to the rim circle; otherwise the
    # larger of the two (exact inside, and outside beside the side or the caps)
    return jnp.where(jnp.all(q > 0), safe_norm(q), jnp.max(q))


def convex_sdf(x: jax.Array, planes: jax.Array) -> jax.Array:
    """Signed distance to the convex polytope ``{y : n_f . y <= d_f for all f}``.

    Exact inside and on the surface; outside the largest plane distance, a lower bound of the
    true distance (see the module docstring). Planes may repeat (padding). The gradient in x
    is the normal of one maximising plane (the first), a unit vector also on edges and
    vertices.

    Args:
      x: (3,) query point, geom frame.
      planes: (F, 4) rows (n, d), unit outward normals n.

    Returns:
      () signed distance.
    """
    return convex_sdf_points(x[None], planes)[0]


@jax.custom_vjp
def convex_sdf_points(x: jax.Array, planes: jax.Array) -> jax.Array:
    """`convex_sdf` of N points against one polytope: one (N, 3) @ (3, F) product.

    Args:
      x: (N, 3) query points, geom frame.
      planes: (F, 4) rows (n, d), unit outward normals n.

    Returns:
      (N,) signed distances. Gradient in x: the maximising plane's normal; none in planes
      (hand geometry is constant).
    """
    return jnp.max(_heights(x, planes), axis=0)


def _heights(x, planes):
    """(F, N) plane heights: broadcast FMAs, planes-major so the max over planes is an
    elementwise max of rows (vectorised; a K = 3 matmul and a minor-axis max are slow on
    XLA CPU)."""
    n, d = planes[:, :3], planes[:, 3]
    return n[:, :1] * x[:, 0] + n[:, 1:2] * x[:, 1] + n[:, 2:3] * x[:, 2] - d[:, None]


def _convex_fwd(x, planes):
    return jnp.max(_heights(x, planes), axis=0), (x, planes)


def _convex_bwd(res, g):
    x, planes = res  # recompute: the forward pass keeps no (F, N) array
    best = jnp.argmax(_heights(x, planes), axis=0)
    return g[:, None] * planes[best, :3], jnp.zeros_like(planes)


convex_sdf_points.defvjp(_convex_fwd, _convex_bwd)


def primitive_sdf(geom_type: int, size: jax.Array, x: jax.Array) -> jax.Array:
    """Signed distance to one MuJoCo primitive; ``geom_type`` is static.

    Args:
      geom_type: mujoco.mjtGeom value (sphere, capsule, cylinder or box), a Python int.
      size: (3,) MuJoCo geom_size.
      x: (3,) query point, geom frame.

    Returns:
      () signed distance.
    """
    if geom_type == SPHERE:
        return sphere_sdf(x, size[0])
    if geom_type == CAPSULE:
        return capsule_sdf(x, size[0], size[1])
    if geom_type == CYLINDER:
        return cylinder_sdf(x, size[0], size[1])
    if geom_type == BOX:
        return box_sdf(x, size)
    raise ValueError(f"unsupported geom type {geom_type}; use {_PRIMITIVES}")


def primitive_area(geom_type: int, size: np.ndarray) -> float:
    """Surface area of one MuJoCo primitive, m^2.

    Args:
      geom_type: mujoco.mjtGeom value (sphere, capsule, cylinder or box).
      size: (3,) MuJoCo geom_size.

    Returns:
      Surface area.
    """
    if geom_type == SPHERE:
        return float(4 * np.pi * size[0] ** 2)
    if geom_type == CAPSULE:
        r, h = size[0], size[1]
        return float(4 * np.pi * r**2 + 4 * np.pi * r * h)
    if geom_type == CYLINDER:
        r, h = size[0], size[1]
        return float(2 * np.pi * r**2 + 4 * np.pi * r * h)
    if geom_type == BOX:
        a, b, c = size[0], size[1], size[2]
        return float(8 * (a * b + b * c + c * a))
    raise ValueError(f"unsupported geom type {geom_type}; use {_PRIMITIVES}")


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_primitive_surface(
    geom_type: int, size: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform random points on a primitive's surface, with outward normals (numpy).

    Args:
      geom_type: mujoco.mjtGeom value (sphere, capsule, cylinder or box).
      size: (3,) MuJoCo geom_size.
      n: number of points.
      rng: numpy random generator.

    Returns:
      points (n, 3) and unit outward normals (n, 3), geom frame, float64.
    """
    if geom_type == SPHERE:
        nrm = _unit_vectors(rng, n)
        return size[0] * nrm, nrm
    if geom_type == CYLINDER:
        r, h = float(size[0]), float(size[1])
        on_side = rng.uniform(size=n) < (4 * np.pi * r * h) / primitive_area(geom_type, size)
        theta = rng.uniform(0.0, 2 * np.pi, size=n)
        radial = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], axis=1)
        side_p = r * radial + np.outer(rng.uniform(-h, h, size=n), [0.0, 0.0, 1.0])
        # caps: uniform on a disc of radius r (sqrt of a uniform radius fraction), at z = +-h
        sign = rng.choice([-1.0, 1.0], size=n)
        phi = rng.uniform(0.0, 2 * np.pi, size=n)
        rho = r * np.sqrt(rng.uniform(size=n))
        cap_p = np.stack([rho * np.cos(phi), rho * np.sin(phi), sign * h], axis=1)
        cap_n = np.outer(sign, [0.0, 0.0, 1.0])
        sel = on_side[:, None]
        return np.where(sel, side_p, cap_p), np.where(sel, radial, cap_n)
    if geom_type == CAPSULE:
        r, h = float(size[0]), float(size[1])
        on_side = rng.uniform(size=n) < (4 * np.pi * r * h) / primitive_area(geom_type, size)
        theta = rng.uniform(0.0, 2 * np.pi, size=n)
        side_n = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], axis=1)
        side_p = r * side_n + np.outer(rng.uniform(-h, h, size=n), [0.0, 0.0, 1.0])
        # Two hemispherical caps together form one sphere split at z = 0, shifted by +-h.
        cap_n = _unit_vectors(rng, n)
        cap_p = r * cap_n + np.outer(np.where(cap_n[:, 2] >= 0, h, -h), [0.0, 0.0, 1.0])
        sel = on_side[:, None]
        return np.where(sel, side_p, cap_p), np.where(sel, side_n, cap_n)
    if geom_type == BOX:
        half = np.asarray(size[:3], float)
        face_area = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
        axis = rng.choice(3, size=n, p=face_area / face_area.sum())
        sign = rng.choice([-1.0, 1.0], size=n)
        p = rng.uniform(-1.0, 1.0, size=(n, 3)) * half
        p[np.arange(n), axis] = sign * half[axis]
        nrm = np.zeros((n, 3))
        nrm[np.arange(n), axis] = sign
        return p, nrm
    raise ValueError(f"unsupported geom type {geom_type}; use {_PRIMITIVES}")


# --------------------------------------------------------------------------------------------
# Convex polytopes (mesh geoms collide through their convex hull)
# --------------------------------------------------------------------------------------------


def hull_planes(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Face planes of a closed convex triangle mesh (numpy).

    Args:
      vertices: (V, 3) hull vertices.
      faces: (F, 3) int triangles (either winding; each is oriented outwards here).

    Returns:
      (F, 4) rows (n, d): unit outward normal n and offset d = n . (any vertex of the face).
    """
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = np.einsum("fi,fi->f", n, tri[:, 0])
    flip = d < n @ vertices.mean(axis=0)  # the centroid must be on the inner side
    n[flip], d[flip] = -n[flip], -d[flip]
    return np.concatenate([n, d[:, None]], axis=1)


def reduce_planes(planes: np.ndarray, tolerance: float) -> np.ndarray:
    """A subset of a convex polytope's planes whose polytope sticks out by at most tolerance.

    Fewer half-spaces bound a larger polytope, so the subset's SDF is never above the full
    one's (it reports at least the true penetration) and its corners lie at most
    ``tolerance`` outside the full polytope (measured by the full polytope's SDF). Greedy: start
    from the planes most aligned with +-x, +-y, +-z, then repeatedly add, for every corner of
    the current polytope that sticks out more than tolerance, the full plane that is maximal
    there (scipy's HalfspaceIntersection for the corners).

    Args:
      planes: (F, 4) rows (n, d) of a bounded polytope containing its vertex centroid.
      tolerance: m; 0 returns all planes.

    Returns:
      (K, 4) the subset, K <= F, in the input's order.
    """
    from scipy.spatial import HalfspaceIntersection

    if tolerance <= 0:
        return planes
    n, d = planes[:, :3], planes[:, 3]
    # an interior point: the Chebyshev centre would do; the mean of the plane "feet" suffices
    inner = np.linalg.lstsq(n, d - np.min(d) * 0.5, rcond=None)[0]
    if not np.all(n @ inner - d < 0):
        inner = np.zeros(3)
    keep = set(int(i) for i in np.argmax(np.concatenate([n, -n], axis=1), axis=0))
    for _ in range(planes.shape[0]):
        sub = planes[sorted(keep)]
        corners = HalfspaceIntersection(
            np.concatenate([sub[:, :3], -sub[:, 3:]], axis=1), inner
        ).intersections
        height = corners @ n.T - d  # (C, F)
        out = height.max(axis=1) > tolerance
        if not out.any():
            break
        keep |= set(int(i) for i in np.argmax(height[out], axis=1))
    return planes[sorted(keep)]


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) areas of the triangles ``vertices[faces]``."""
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def sample_hull_surface(
    vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform random points on a convex triangle mesh, with outward face normals.

    Args:
      vertices: (V, 3) hull vertices.
      faces: (F, 3) int triangles.
      n: number of points.
      rng: numpy random generator.

    Returns:
      points (n, 3) and unit outward normals (n, 3), float64.
    """
    areas = triangle_areas(vertices, faces)
    f = rng.choice(faces.shape[0], size=n, p=areas / areas.sum())
    u, v = rng.uniform(size=(2, n))
    flip = u + v > 1.0  # reflect into the triangle: uniform barycentric coordinates
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    tri = vertices[faces[f]]
    p = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return p, hull_planes(vertices, faces)[f, :3]


def farthest_point_subset(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of n points chosen by greedy farthest-point sampling (deterministic).

    Args:
      points: (N, 3) candidates, N >= n.
      n: number to keep.

    Returns:
      (n,) int indices into points; the first is index 0.
    """
    chosen = np.zeros(n, dtype=np.int64)
    dist = np.linalg.norm(points - points[0], axis=1)
    for i in range(1, n):
        chosen[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[i]], axis=1))
    return chosen


# --------------------------------------------------------------------------------------------
# Clearance probes: read a convex geom's gap to a surface from above, near exactly
# --------------------------------------------------------------------------------------------

CLEARANCE_SPACING = 0.002
"""m, spacing of the clearance probes along a capsule's axis."""
CLEARANCE_FACE_SPACING = 0.006
"""m, spacing of the clearance probes on box faces and cylinder sides and caps."""


def _axis(half: float, spacing: float) -> np.ndarray:
    return np.linspace(-half, half, max(2, int(np.ceil(2 * half / spacing)) + 1))


def clearance_probes(geom_type: int, size: np.ndarray, hull_vertices: np.ndarray | None = None,
                     spacing: float = CLEARANCE_SPACING,
                     face_spacing: float = CLEARANCE_FACE_SPACING
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Points and radii whose ``min(d(points) - radii)`` reads a convex geom's signed distance
    to a surface ``d`` (numpy, once per hand).

    Every probe lies inside the geom (a sphere of ``radius`` around it does), so the reading
    is never below the geom's true gap; it is above it by at most the sag between probes:
    ~0.06 mm on a capsule (spheres every ``spacing`` along the axis); on a box or a
    cylinder the sag of a ``face_spacing`` grid (0.1-0.5 mm against a surface of 2-8 cm
    curvature radius; more against an edge, which the hand's samples also read); the
    distance to the
    nearest hull vertex on a mesh (exact against a locally flat surface, where a convex
    body's closest point is a vertex). Samples spread over the area read a pad's gap 1-3 mm
    long (`benchmarks/results/tip_probes.md`).

    Args:
      geom_type: mujoco.mjtGeom value.
      size: (3,) MuJoCo geom_size.
      hull_vertices: (V, 3) a mesh geom's convex-hull vertices (geom frame); mesh only.
      spacing: m, probe spacing along a capsule's axis.
      face_spacing: m, probe spacing on box faces and cylinders.

    Returns:
      points (n, 3) geom frame, radius (n,), float64.
    """
    if geom_type == SPHERE:
        return np.zeros((1, 3)), np.array([float(size[0])])
    if geom_type == CAPSULE:
        z = _axis(float(size[1]), spacing)
        return np.stack([0 * z, 0 * z, z], axis=1), np.full(z.size, float(size[0]))
    if geom_type == CYLINDER:
        r, h = float(size[0]), float(size[1])
        theta = np.linspace(0.0, 2 * np.pi, max(16, int(np.ceil(2 * np.pi * r / face_spacing))),
                            endpoint=False)
        z = _axis(h, face_spacing)
        side = np.stack([np.repeat(r * np.cos(theta), z.size), np.repeat(r * np.sin(theta), z.size),
                         np.tile(z, theta.size)], axis=1)
        u = _axis(r, face_spacing)
        cap = np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
        cap = cap[np.linalg.norm(cap, axis=1) <= r]
        caps = np.concatenate([np.c_[cap, np.full(len(cap), s * h)] for s in (-1.0, 1.0)])
        return np.concatenate([side, caps]), np.zeros(len(side) + len(caps))
    if geom_type == BOX:
        half = np.asarray(size[:3], np.float64)
        grid = np.stack(np.meshgrid(*(_axis(float(x), face_spacing) for x in half),
                                    indexing="ij"),
                        -1).reshape(-1, 3)
        on_face = np.any(np.isclose(np.abs(grid), half), axis=1)
        return grid[on_face], np.zeros(int(on_face.sum()))
    if geom_type == MESH:
        if hull_vertices is None:
            raise ValueError("a mesh geom's clearance probes need its hull vertices")
        v = np.asarray(hull_vertices, np.float64)
        return v, np.zeros(len(v))
    raise ValueError(f"unsupported geom type {geom_type}; use {_PRIMITIVES} or mesh")
