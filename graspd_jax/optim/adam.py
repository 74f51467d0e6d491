"""Adam (Kingma & Ba 2015), our own: two pure functions and a NamedTuple state.

Per-leaf learning rates: `lr` is a pytree with the structure of the parameters (one scalar per
leaf, e.g. translation / rotation / joints / forces), or a single scalar for all leaves. All
statistics are per element of ONE grasp's parameters: nothing is averaged over a batch, so a
vmapped update of n grasps equals n independent updates.

    state = adam.init(params)
    updates, state = adam.update(grads, state, lr=lrs)
    params = adam.apply_updates(params, updates)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

PyTree = Any


class AdamState(NamedTuple):
    """count: () int32 steps taken; mu, nu: first and second moments, shaped like params."""

    count: jax.Array
    mu: PyTree
    nu: PyTree


def init(params: PyTree) -> AdamState:
    """Zero moments shaped like `params`, count 0."""
    zeros = jax.tree.map(jnp.zeros_like, params)
    return AdamState(count=jnp.zeros((), jnp.int32), mu=zeros, nu=zeros)


def update(
    grads: PyTree,
    state: AdamState,
    *,
    lr: PyTree | float,
    b1: float = 0.9,
    b2: float = 0.999,
    eps: float = 1e-8,
) -> tuple[PyTree, AdamState]:
    """One Adam step.

    Args:
      grads: gradient pytree (same structure as the params).
      state: the AdamState of these params.
      lr: a scalar, or a pytree of scalars with the params' structure (per-leaf rates).
      b1, b2, eps: Adam's decay rates and denominator offset.

    Returns:
      (updates, new_state): updates to ADD to the params (already negated and scaled).
    """
    count = state.count + 1
    mu = jax.tree.map(lambda m, g: b1 * m + (1.0 - b1) * g, state.mu, grads)
    nu = jax.tree.map(lambda v, g: b2 * v + (1.0 - b2) * jnp.square(g), state.nu, grads)
    if not isinstance(lr, (int, float)) and jax.tree.structure(lr) == jax.tree.structure(grads):
        lrs = lr
    else:
        lrs = jax.tree.map(lambda _: lr, grads)

    def leaf_update(m, v, a):
        t = count.astype(m.dtype)
        return -a * (m / (1.0 - b1**t)) / (jnp.sqrt(v / (1.0 - b2**t)) + eps)

    updates = jax.tree.map(leaf_update, mu, nu, lrs)
    return updates, AdamState(count=count, mu=mu, nu=nu)


def apply_updates(params: PyTree, updates: PyTree) -> PyTree:
    """params + updates, leaf by leaf, keeping each leaf's dtype."""
    return jax.tree.map(lambda p, u: (p + u).astype(p.dtype), params, updates)
