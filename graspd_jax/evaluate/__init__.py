"""Grasp evaluation: the Grasp'D metric table (CA, IV, max penetration, epsilon, Vol) and
MuJoCo CPU rollouts (displacement, rotation, success) for every grasp.

Public names: :func:`evaluate`, :class:`Metrics`, :class:`EvalConfig`; the summary table is
in :mod:`graspd_jax.evaluate.summary`.
"""

from graspd_jax.evaluate.config import EvalConfig
from graspd_jax.evaluate.core import METRIC_FIELDS, Metrics, evaluate

__all__ = ["METRIC_FIELDS", "EvalConfig", "Metrics", "evaluate"]
