"""Candidates ranked by their closing in MuJoCo C: keep the grasps whose squeeze holds the
object where it was.

The optimiser's predicted-success score (:func:`graspd_jax.optim.optimizer.grasp_score`) sees
the grasp pose only. What the protocol's approach and squeeze do to the free object it cannot
see: in most failures the object is pushed away or turned while the fingers close, before any
pull (``benchmarks/results/squeeze_plan.md``). :func:`screen` runs that closing once per
candidate (:func:`graspd_jax.evaluate.simulate.closing`: the protocol's start, approach and
squeeze, no pull; 200 of the protocol's up to 3200 steps a direction, one rollout instead of
six) and multiplies the score by :func:`closing_factor`; the grasps kept are those that pass
(factor >= :data:`PASS_FACTOR`) first, each group best first by that product.

    grasps = gj.optimize(hand, obj, key=0, num_grasps=32, config=config)   # candidates
    best = gj.screen(hand, obj, grasps, 8)                                 # the 8 kept

The verdict reported afterwards is still the whole protocol's (six pulls, every check): the
closing alone does not decide success, a grasp that closes well can still slip under a pull.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from graspd_jax.evaluate import simulate
from graspd_jax.evaluate.config import EvalConfig

CLOSING_FACTOR = (1.89, 1.73, 0.233, 0.956)
"""(a, b, c, d) of the closing factor sigmoid(a - b drift_cm - c rotation_deg + d tips):
a logistic fit of MuJoCo C's verdicts (the whole protocol) on the closing's object drift,
rotation and fingertips touching, 1040 grasps of 10 bundled objects (104 each, one size each,
400 steps, one candidate a grasp; ``benchmarks/results/agree29_grasps.npz``). Ranked within
each object, held out one object at a time: AUC 0.88-1.00, mean 0.95 (drift alone 0.92; the
optimiser's score 0.81-0.85 on other sets). ``benchmarks/results/screen.md``."""
MAX_TIPS = 5
PASS_FACTOR = 0.5
"""Closing factor from which a candidate counts as passing the screen (:func:`screen_rounds`).
On the 64 of 256 kept for the box at 20 and 24 cm (H200 table, benchmarks/results/
quality38.md) 17 of the 19 and 8 of the 8 above it held, 2 of 45 and 1 of 56 below it. Over
the 3328 kept in session 40's table (``quality40.md``), 3120 of the 3227 above it held, 26 of
the 101 below it: a grasp that passes is kept before one that does not, whatever their
scores (:func:`screen`)."""
DEFAULT_ROUNDS = 8
"""Rounds of candidates :func:`screen_rounds` draws at most (the sweep's ``--rounds``). In
session 40's table 4 rounds left the box at 24 cm with 28 passing of 1024 candidates, about 7
a round, 24 of them held: half the 64 kept were grasps that do not pass."""


def closing_factor(result: simulate.ClosingResult) -> np.ndarray:
    """(n,) in [0, 1]: how likely the closing leaves a grasp that holds (0 for a grasp that
    fails the start check or is not finite)."""
    a, b, c, d = CLOSING_FACTOR
    tips = np.minimum(np.asarray(result.fingertips_in_contact, np.float64), MAX_TIPS)
    z = (a - b * np.asarray(result.drift_cm, np.float64)
         - c * np.asarray(result.rotation_deg, np.float64) + d * tips)
    f = 0.5 * (1.0 + np.tanh(0.5 * z))  # the logistic sigmoid, without overflow
    return np.where(result.finite & ~result.start_fail & np.isfinite(f), f, 0.0)


def closing_of(hand, obj, grasps, config: EvalConfig | None = None) -> simulate.ClosingResult:
    """The closing of every grasp (:func:`graspd_jax.evaluate.simulate.closing`) on the
    scene :func:`graspd_jax.evaluate.evaluate` simulates (MuJoCo C even when ``config``
    says MJX: it is cheap)."""
    from graspd_jax.evaluate import core

    config = dataclasses.replace(config or EvalConfig(), simulator="mujoco")
    finite, pos, quat, pre_pos, pre_quat, (pre, gra, squ) = core.internal_poses(
        grasps, hand, obj.mesh.offset)
    scene = core.sim_scene(hand, obj, config)
    r = simulate.closing(scene, pos, quat, pre, gra, squ, config=config,
                         pregrasp_wrist_pos=pre_pos, pregrasp_wrist_quat=pre_quat)
    return dataclasses.replace(r, finite=r.finite & finite)


def screen(hand, obj, grasps, num_grasps: int, *, config: EvalConfig | None = None,
           pass_factor: float = PASS_FACTOR):
    """The ``num_grasps`` best of ``grasps``: those whose :func:`closing_factor` passes
    (>= ``pass_factor``) first, then the rest, each by score x factor, best first.

    Args:
      hand, obj: as for :func:`graspd_jax.evaluate.evaluate`.
      grasps: :class:`graspd_jax.Grasps`, the candidates (e.g. ``optimize(num_grasps=k n)``).
      num_grasps: n, the grasps kept.
      config: the protocol (default ``EvalConfig()``).
      pass_factor: the closing factor a candidate passes from.

    Returns:
      Grasps: n of them, best first (ties by the factor, then the input order), ``score``
      multiplied by the closing factor, ``features`` with ``closing_drift_cm``,
      ``closing_rotation_deg``, ``closing_fingertips`` and ``closing_factor`` added.
    """
    r = closing_of(hand, obj, grasps, config)
    factor = closing_factor(r)
    n = len(factor)
    base = np.ones(n) if grasps.score is None else np.asarray(grasps.score, np.float64)
    score = np.where(np.isfinite(base), base, 0.0) * factor
    features = dict(grasps.features or {})
    features.update(closing_drift_cm=np.asarray(r.drift_cm, np.float64),
                    closing_rotation_deg=np.asarray(r.rotation_deg, np.float64),
                    closing_fingertips=np.asarray(r.fingertips_in_contact, np.float64),
                    closing_factor=factor)
    return _best(dataclasses.replace(grasps, score=score, features=features), num_grasps,
                 pass_factor)


def _best(screened, num_grasps: int, pass_factor: float):
    """The ``num_grasps`` best of screened grasps: those whose closing factor passes first,
    each group by score x closing factor (their ``score``), then (grasps scored 0 elsewhere,
    e.g. loaded) by the factor, then in order."""
    factor = screened.features["closing_factor"]
    order = np.lexsort((np.arange(len(factor)), -factor, -np.asarray(screened.score),
                        factor < pass_factor))
    return screened.take(order[: int(num_grasps)])


def screen_rounds(hand, obj, grasps, num_grasps: int, more, *, rounds: int = DEFAULT_ROUNDS,
                  config: EvalConfig | None = None, pass_factor: float = PASS_FACTOR):
    """:func:`screen` over candidates drawn in rounds, for objects where few close well.

    The candidates ``grasps`` are screened; while fewer than ``num_grasps`` of all screened
    so far pass (closing factor >= ``pass_factor``) and fewer than ``rounds`` rounds ran,
    ``more(r)`` (r = 1, 2, ...) gives the next round's candidates (e.g. the optimiser with the
    r-th key folded in), screened alike. One round where enough pass: :func:`screen`.

    Args:
      hand, obj, grasps, num_grasps, config: as for :func:`screen`.
      more: ``r -> Grasps``, round r's candidates.
      rounds: at most this many rounds (1: :func:`screen`).
      pass_factor: the closing factor a candidate passes from.

    Returns:
      Grasps: the ``num_grasps`` best of every round's candidates, as :func:`screen` orders
      them, ``features["screen_round"]`` the round each came from and
      ``features["screen_rounds"]`` how many rounds ran (the same for all).
    """
    from graspd_jax.batching import _concat

    pool, r = [], 0
    while True:
        g = screen(hand, obj, grasps, len(grasps), config=config, pass_factor=pass_factor)
        pool.append(dataclasses.replace(g, features={
            **g.features, "screen_round": np.full(len(g), float(r))}))
        r += 1
        passed = sum(int(np.sum(p.features["closing_factor"] >= pass_factor)) for p in pool)
        if passed >= num_grasps or r >= rounds:
            break
        grasps = more(r)
    kept = _best(_concat(pool), num_grasps, pass_factor)
    return dataclasses.replace(kept, features={
        **kept.features, "screen_rounds": np.full(len(kept), float(r))})
