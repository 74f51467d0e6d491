"""A faster Newton Hessian for MJX's elliptic cones (the same matrix, assembled by blocks).

MJX 3.17's Newton solver (``mujoco.mjx._src.solver._update_gradient``) builds the constraint
Hessian of elliptic friction cones as ``J^T C J`` with ``C`` a dense ``nefc x nefc`` matrix: the
diagonal ``efc_D * active``, plus each contact's ``condim x condim`` cone block written in by
one ``.at[].add`` per contact. On the evaluation scenes (the Shadow Hand and an object: ~115
contact slots, ~510 constraint rows, nv 34) that is ~115 sequential updates of a 510 x 510
matrix and a 34 x 510 x 510 product at every solver iteration: 92-94 % of an MJX step on a CPU
(``benchmarks/results/mjx_step_profile.md``), and the reason batched rollouts ran at
~1.4 a second on an H100.

:func:`update_gradient` computes the same ``J^T C J`` without forming ``C``:
``(J^T * D * active) J + sum_c J_c^T H_c J_c``, the second term one ``einsum`` over the
contacts of each condim (``J_c``: the contact's ``condim`` rows of ``J``, ``H_c``: its cone
block). Everything else is MJX's code path unchanged. :func:`patched` installs it around the
tracing of our rollouts; ``tests/test_mjx_solver.py`` checks it against MJX's own function.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np
from mujoco.mjx._src import solver, support
from mujoco.mjx._src.types import ConeType, SolverType

_ORIGINAL = solver._update_gradient


def cone_blocks(dim: np.ndarray, efc_address: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Static layout of the elliptic cone blocks, grouped by condim.

    Args:
      dim, efc_address: (ncon,) the contacts' condim and first constraint row (MJX's static
        ``contact.dim`` / ``contact.efc_address``).

    Returns:
      per condim ``c`` > 1 present: (positions among the contacts with condim > 1 (k,),
      constraint rows (k, c)).
    """
    dim, addr = np.asarray(dim), np.asarray(efc_address)
    cones = dim > 1
    dim, addr = dim[cones], addr[cones]
    out = []
    for c in np.unique(dim):
        sel = np.flatnonzero(dim == c)
        out.append((sel, addr[sel, None] + np.arange(int(c))[None]))
    return out


def update_gradient(m, d, ctx):
    """``solver._update_gradient`` with the elliptic-cone Hessian assembled by blocks.

    Same signature and result as MJX's (grad and M⁻¹ grad in ``ctx``); other solvers and
    cones go to MJX's own function.
    """
    if m.opt.solver != SolverType.NEWTON or m.opt.cone != ConeType.ELLIPTIC:
        return _ORIGINAL(m, d, ctx)
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    j = d._impl.efc_J  # (nefc, nv)
    h = (j.T * (d._impl.efc_D * ctx.active)) @ j
    contact = d._impl.contact
    for sel, rows in cone_blocks(contact.dim, contact.efc_address):
        c = rows.shape[1]
        jc = j[rows]  # (k, c, nv)
        h = h + jnp.einsum("kai,kab,kbj->ij", jc, ctx.h[sel, :c, :c], jc)
    h = support.full_m(m, d) + h
    h_sym = (h + h.T) * 0.5  # as MJX: symmetrised before the Cholesky factorisation
    mgrad = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(h_sym), grad)
    return ctx.replace(grad=grad, Mgrad=mgrad)


@contextlib.contextmanager
def patched():
    """MJX's solver uses :func:`update_gradient` inside this block (install it around the
    first call of a jitted function: what is traced there keeps it)."""
    solver._update_gradient = update_gradient
    try:
        yield
    finally:
        solver._update_gradient = _ORIGINAL


__all__ = ["cone_blocks", "patched", "update_gradient"]
