"""Grasp evaluation: the Grasp'D metric table (CA, IV, max penetration, epsilon, Vol) and
MuJoCo CPU rollouts (displacement, rotation, success) for every grasp.

Public names: :func:`evaluate`, :class:`Metrics`, :class:`EvalConfig`, :func:`screen` (candidates
ranked by their closing in MuJoCo, :mod:`graspd_jax.evaluate.screening`); the summary table is
in :mod:`graspd_jax.evaluate.summary`. The JAX-based names are imported lazily, so the
rollout workers (``graspd_jax.evaluate.simulate``) start without importing JAX.
"""

from graspd_jax.evaluate.config import METRIC_FIELDS, EvalConfig

__all__ = ["METRIC_FIELDS", "EvalConfig", "Metrics", "evaluate", "screen"]
_LAZY = ("Metrics", "evaluate")


def __getattr__(name: str):
    if name in _LAZY:
        from graspd_jax.evaluate import core

        return getattr(core, name)
    if name == "screen":
        from graspd_jax.evaluate.screening import screen

        return screen
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
