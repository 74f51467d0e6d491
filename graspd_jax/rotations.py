"""Rotation helpers in JAX: quaternions (w, x, y, z) and the 6D representation.

The 6D representation (Zhou et al., "On the Continuity of Rotation Representations in Neural
Networks", CVPR 2019) is the first two columns of the rotation matrix, concatenated:
``r6 = [R[:, 0], R[:, 1]]``. Every function is for one rotation, pure, and has finite gradients
everywhere (zero-length inputs included).
"""

import jax
import jax.numpy as jnp

from graspd_jax.numerics import safe_normalize as _safe_normalize

_TRACE_FLOOR = 1e-12  # floor of the quaternion candidates' 4 q_i^2 in `mat_to_quat`


def quat_to_mat(q: jax.Array) -> jax.Array:
    """Rotation matrix of a quaternion (normalised first; need not be unit).

    Args:
      q: (4,) quaternion wxyz.

    Returns:
      (3, 3) rotation matrix R, so that R @ v rotates v.
    """
    w, x, y, z = _safe_normalize(q)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def mat_to_quat(m: jax.Array) -> jax.Array:
    """Unit quaternion of a rotation matrix (Shepperd's method), with w >= 0.

    Args:
      m: (3, 3) rotation matrix.

    Returns:
      (4,) unit quaternion wxyz with non-negative w.
    """
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    # Four candidate solutions, each well conditioned when its leading term is the largest.
    t = jnp.stack(
        [
            1 + m00 + m11 + m22,
            1 + m00 - m11 - m22,
            1 - m00 + m11 - m22,
            1 - m00 - m11 + m22,
        ]
    )
    cands = jnp.stack(
        [
            jnp.stack([t[0], m21 - m12, m02 - m20, m10 - m01]),
            jnp.stack([m21 - m12, t[1], m01 + m10, m02 + m20]),
            jnp.stack([m02 - m20, m01 + m10, t[2], m12 + m21]),
            jnp.stack([m10 - m01, m02 + m20, m12 + m21, t[3]]),
        ]
    )
    best = jnp.argmax(t)
    # The largest of the four is >= 1 for a rotation; the floor only guards the others.
    scale = 0.5 / jnp.sqrt(jnp.maximum(t, _TRACE_FLOOR))
    q = cands[best] * scale[best]
    q = _safe_normalize(q)
    return jnp.where(q[0] < 0, -q, q)


def rot6d_to_mat(r6: jax.Array) -> jax.Array:
    """Rotation matrix from the 6D representation by Gram-Schmidt.

    Args:
      r6: (6,) two 3-vectors [a1, a2] (any lengths, not parallel).

    Returns:
      (3, 3) rotation matrix with columns b1 = a1/|a1|, b2 = a2 orthogonalised, b3 = b1 x b2.
    """
    a1, a2 = r6[:3], r6[3:]
    b1 = _safe_normalize(a1)
    b2 = _safe_normalize(a2 - jnp.dot(b1, a2) * b1)
    b3 = jnp.cross(b1, b2)
    return jnp.stack([b1, b2, b3], axis=1)


def mat_to_rot6d(m: jax.Array) -> jax.Array:
    """6D representation of a rotation matrix: its first two columns.

    Args:
      m: (3, 3) rotation matrix.

    Returns:
      (6,) [m[:, 0], m[:, 1]].
    """
    return jnp.concatenate([m[:, 0], m[:, 1]])


def random_quat(key: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
    """Quaternions uniformly distributed over SO(3) (normalised 4D Gaussians), w >= 0.

    Args:
      key: PRNG key.
      shape: batch shape.

    Returns:
      (*shape, 4) unit quaternions wxyz.
    """
    q = _safe_normalize(jax.random.normal(key, (*shape, 4)))
    return jnp.where(q[..., :1] < 0, -q, q)
