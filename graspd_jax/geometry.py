"""Analytic signed distance functions of MuJoCo primitives, in the geom's own frame.

Conventions follow MuJoCo's ``geom_size``: a sphere has radius ``size[0]``; a capsule has
radius ``size[0]`` and half-length ``size[1]`` of its axis segment along local z; a box has
half-sizes ``size[:3]``. Distances are negative inside. Every function is for one query point
and has finite gradients everywhere, including the centre of a sphere, the axis of a capsule
and the centre of a box (there the gradient is some finite subgradient).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

_TINY = 1e-24  # squared length (m^2) below which a vector counts as zero

SUPPORTED_GEOM_TYPES = (
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_BOX),
)


def safe_norm(v: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis, exact, with zero (finite) gradient at v = 0.

    Args:
      v: (..., n) vectors.

    Returns:
      (...) norms.
    """
    n2 = jnp.sum(v * v, axis=-1)
    ok = n2 > _TINY
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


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


def primitive_sdf(geom_type: int, size: jax.Array, x: jax.Array) -> jax.Array:
    """Signed distance to one MuJoCo primitive; ``geom_type`` is static.

    Args:
      geom_type: mujoco.mjtGeom value (sphere, capsule or box), a Python int.
      size: (3,) MuJoCo geom_size.
      x: (3,) query point, geom frame.

    Returns:
      () signed distance.
    """
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return sphere_sdf(x, size[0])
    if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return capsule_sdf(x, size[0], size[1])
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        return box_sdf(x, size)
    raise ValueError(f"unsupported geom type {geom_type}; use sphere, capsule or box")


def primitive_area(geom_type: int, size: np.ndarray) -> float:
    """Surface area of one MuJoCo primitive, m^2.

    Args:
      geom_type: mujoco.mjtGeom value (sphere, capsule or box).
      size: (3,) MuJoCo geom_size.

    Returns:
      Surface area.
    """
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(4 * np.pi * size[0] ** 2)
    if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
        r, h = size[0], size[1]
        return float(4 * np.pi * r**2 + 4 * np.pi * r * h)
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        a, b, c = size[0], size[1], size[2]
        return float(8 * (a * b + b * c + c * a))
    raise ValueError(f"unsupported geom type {geom_type}; use sphere, capsule or box")


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_primitive_surface(
    geom_type: int, size: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform random points on a primitive's surface, with outward normals (numpy).

    Args:
      geom_type: mujoco.mjtGeom value (sphere, capsule or box).
      size: (3,) MuJoCo geom_size.
      n: number of points.
      rng: numpy random generator.

    Returns:
      points (n, 3) and unit outward normals (n, 3), geom frame, float64.
    """
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        nrm = _unit_vectors(rng, n)
        return size[0] * nrm, nrm
    if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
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
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        half = np.asarray(size[:3], float)
        face_area = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
        axis = rng.choice(3, size=n, p=face_area / face_area.sum())
        sign = rng.choice([-1.0, 1.0], size=n)
        p = rng.uniform(-1.0, 1.0, size=(n, 3)) * half
        p[np.arange(n), axis] = sign * half[axis]
        nrm = np.zeros((n, 3))
        nrm[np.arange(n), axis] = sign
        return p, nrm
    raise ValueError(f"unsupported geom type {geom_type}; use sphere, capsule or box")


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
