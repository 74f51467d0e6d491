"""Numerical building blocks shared by the package: safe norms, tangent bases, sphere tracing.

Every function is pure, for any leading shape where stated, and keeps value and gradient
finite at its singular point (a zero vector): the "double where" pattern, in which the
unsafe branch never sees the singular input, so its derivative is never evaluated there.

One threshold, `EPS`, decides when a vector counts as zero: its squared length. 1e-24 is a
length of 1e-12 (a picometre for positions, far below float32 resolution of unit vectors),
so the norms are exact for every vector the package meets and only true zeros (or float
underflow) take the safe branch.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

EPS = 1e-24
"""Squared length below which a vector counts as zero (norm 0, unit vector 0)."""


def safe_norm(v: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis; 0 with zero (finite) gradient at v = 0.

    Args:
      v: (..., n) vectors.

    Returns:
      (...) norms.
    """
    sq = jnp.sum(v * v, axis=-1)
    ok = sq > EPS
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def safe_normalize(v: jax.Array) -> jax.Array:
    """v / |v| over the last axis; 0 with zero (finite) gradient at v = 0.

    Args:
      v: (..., n) vectors.

    Returns:
      (..., n) unit vectors (zero where v is zero).
    """
    sq = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = sq > EPS
    return jnp.where(ok, v * jax.lax.rsqrt(jnp.where(ok, sq, 1.0)), 0.0)


def norm_and_unit(v: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(`safe_norm(v)`, `safe_normalize(v)`) of vectors v (..., n): the norm (...) and the
    unit vector (..., n), the norm's gradient."""
    return safe_norm(v), safe_normalize(v)


def tangent_basis(n: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Two unit tangents (..., 3) orthogonal to unit normals n (..., 3), right-handed with n
    (t1 x t2 = n)."""
    ex = jnp.array([1.0, 0.0, 0.0], n.dtype)
    ey = jnp.array([0.0, 1.0, 0.0], n.dtype)
    a = jnp.where(jnp.abs(n[..., :1]) < 0.9, ex, ey)
    t1 = safe_normalize(jnp.cross(n, a))
    t2 = jnp.cross(n, t1)
    return t1, t2


def sphere_trace(sdf: Callable[[jax.Array], jax.Array], u: jax.Array, start: jax.Array,
                 steps: int) -> jax.Array:
    """() distance t from the origin to the first surface point hit by a ray coming from
    `start` along -u, by `steps` signed sphere-tracing steps t <- max(t - sdf(t u), 0) (an
    overshoot into the solid steps back out).

    Args:
      sdf: callable (3,) -> () signed distance, negative inside.
      u: (3,) unit direction from the origin towards the ray's start.
      start: () initial distance along u (outside the solid).
      steps: number of steps (static).
    """
    def body(_, t):
        return jnp.maximum(t - sdf(t * u), 0.0)

    return jax.lax.fori_loop(0, steps, body, start)
