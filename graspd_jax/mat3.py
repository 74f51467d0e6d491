"""3-vectors and 3 x 3 matrices as broadcast multiply-adds, for the optimiser's hot path.

A product whose contracted axis has length 3 (``R @ v``, ``R.T @ v``, ``A @ B``, ``x @ R.T``)
written as ``jnp.einsum`` or ``@`` becomes an XLA ``dot_general``: on XLA:CPU, under `vmap`,
one of these runs ~4x slower than the same sum written as three broadcast multiply-adds
(the hand geoms' frames at 512 object points, batch 32: 3.2 against 0.8 ms), and on the GPU
XLA hands them to Triton's matrix-product fusions, one of which has no configuration in
XLA's deterministic mode (`benchmarks/results/quality43_triton_error.log`). The functions
here are elementwise, so XLA fuses them with what surrounds them. The optimiser's whole loss
+ gradient is no faster for them: batch 32, bundled mug, CPU, timed in turns in one process
(40 rounds each), min / median 59.8 / 75.0 ms with them against 57.6 / 74.3 ms without
(session 45; `benchmarks/step_profile.py`). They stay for the GPU's deterministic mode.

Every function broadcasts over leading axes like the matching `jnp.matmul`.
"""

from __future__ import annotations

import jax


def apply(m: jax.Array, v: jax.Array) -> jax.Array:
    """``m @ v``: m (..., 3, 3), v (..., 3) -> (..., 3)."""
    return m[..., 0] * v[..., 0:1] + m[..., 1] * v[..., 1:2] + m[..., 2] * v[..., 2:3]


def apply_t(m: jax.Array, v: jax.Array) -> jax.Array:
    """``m.T @ v`` (a point into the frame m): m (..., 3, 3), v (..., 3) -> (..., 3)."""
    return (m[..., 0, :] * v[..., 0:1] + m[..., 1, :] * v[..., 1:2]
            + m[..., 2, :] * v[..., 2:3])


def matmul(a: jax.Array, b: jax.Array) -> jax.Array:
    """``a @ b``: a (..., 3, 3), b (..., 3, 3) -> (..., 3, 3)."""
    return (a[..., :, 0:1] * b[..., 0:1, :] + a[..., :, 1:2] * b[..., 1:2, :]
            + a[..., :, 2:3] * b[..., 2:3, :])


def transform(points: jax.Array, m: jax.Array, p: jax.Array) -> jax.Array:
    """Points (..., 3) of a frame (rotation m (..., 3, 3), origin p (..., 3)) in the outer
    frame: ``points @ m.T + p``, rows or broadcast."""
    return apply(m, points) + p
