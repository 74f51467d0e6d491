"""Candidates ranked by their closing in MuJoCo C: keep the grasps whose squeeze holds the
object where it was.

The optimiser's predicted-success score (:func:`graspd_jax.optim.optimizer.grasp_score`) sees
the grasp pose only. What the protocol's approach and squeeze do to the free object it cannot
see: in most failures the object is pushed away or turned while the fingers close, before any
pull (``benchmarks/results/squeeze_plan.md``). :func:`screen` runs that closing once per
candidate (:func:`graspd_jax.evaluate.simulate.closing`: the protocol's start, approach and
squeeze, no pull; 200 of the protocol's up to 3200 steps a direction, one rollout instead of
six) and multiplies the score by :func:`closing_factor`. The grasps kept are, in three tiers,
each best first by that product: those that pass (factor >= :data:`PASS_FACTOR`) with at least
:data:`MIN_TIPS` fingertips on the object after the squeeze and at most
:data:`MAX_SELF_PENETRATION_MM` of hand–hand penetration at the grasp (both read in MuJoCo C by
the same closing); then the other passing grasps; then the rest. A grasp over one of issue
8's depth targets (:func:`over_limits`: hand–hand or in the object) comes after all of those,
whatever its tier: it is kept only where fewer than n are within both.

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
MIN_TIPS = 3
"""Fingertips on the object after the closing's squeeze from which a passing grasp is kept in
the first tier (:func:`screen`): issue 8's fingertip opposition (>= 3 for 90 % of grasps). In
session 40's table 87.4 % of the kept had 3 or more; the independent evaluation of issue 8
held 60 % of grasps with 2 tips, 78 % with 3, 93 % with 4. Of that table's kept grasps, the
passing ones with >= 3 tips and <= :data:`MAX_SELF_PENETRATION_MM` held 97.1 % (2829), those
with fewer tips 94.1 % (337), those over the depth 90.2 % (61)
(``benchmarks/results/tiers41.md``)."""
MAX_SELF_PENETRATION_MM = 0.5
"""Hand–hand penetration at the grasp pose, MuJoCo's deepest hand–hand contact (mm), up to which
a passing grasp is kept in the first tier (:func:`screen`): issue 8's target (<= 0.5 mm). In
session 40's table 6 of the 52 (object, size) pairs had a p95 over it (bowl and plate at 12-20
cm, worst 0.60 mm), grasps the optimiser's model reads at 0.0-0.49 mm
(``benchmarks/results/self40.md``)."""
MAX_PENETRATION_MM = 1.0
"""Depth in the object at the grasp (mm; the optimiser's ``max_penetration_mm`` feature, the
deepest hand sample in the surface it optimised against) beyond which a candidate counts as
not passing, whatever its closing (:func:`screen_tier`): issue 8's target (p95 <= 1 mm). In
session 47's 52-pair H100 table no kept grasp of the Grasp'D preset was over it; the liu2020
preset kept one of 2.23 mm on the pyramid at 20 cm, in tier 1 for want of enough in tier 0
(``benchmarks/results/quality47_liu2020_screened.md``)."""
UNTIL_TIER = 0
"""The tier (:func:`screen_tier`) :func:`screen_rounds` draws rounds until ``num_grasps`` are
in it or better: 0, passing with >= :data:`MIN_TIPS` fingertips and <=
:data:`MAX_SELF_PENETRATION_MM`; 1, passing (before session 42). In session 42's H200 table
(``benchmarks/results/quality42.md``) four pairs stopped after one round with tier-1 grasps
kept, 34 of them, 30 held (tier 0: 95.0 %), and those pairs held the table's lowest fingertip
share (mug 16 cm, 0.78) and its one self-penetration p95 over 0.5 mm (bowl 16 cm, 0.61)."""
MIN_SCORE = 0.05
"""Score (the optimiser's predicted success x the closing factor) from which a grasp in tier
``until_tier`` counts towards the ``num_grasps`` that stop :func:`screen_rounds` (the kept
grasps are still ranked by tier, then score: a floor only draws more rounds). In session 47's
H100 table (52 pairs, ``benchmarks/results/quality47.md``) the kept tier-0 grasps under it held
78 of 111 (70 %), those from it 3084 of 3205 (96.2 %); the pyramid at 24 cm stopped after 3
rounds with 33 of its 64 under it, 13 of them held (38 of 64 in all). With the floor the 8 pairs
that kept any grasp under it held 478 of 512 against 454 (pyramid 24: 50 against 38, 7 rounds)."""
RULES_VERSION = 5
"""The closing screen's rules, numbered: bumped whenever what it keeps from the same candidates
changes, so that a sweep folder screened under other rules is not resumed as if it were the
same (the sweep's fingerprint holds it when the closing screen runs). 1: tiers by passing,
fingertips and hand–hand depth (session 41); 2: the score floor :data:`MIN_SCORE` (session 47);
3: the object depth limit :data:`MAX_PENETRATION_MM` (session 47); 4: within a tier, grasps
within the depth targets first (:func:`over_limits`, session 48); 5: grasps within them before
any over them, whatever the tiers (session 48: the liu2020 preset's pyramid at 20 cm kept a
passing grasp 0.78 mm into itself before grasps that do not pass)."""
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
           pass_factor: float = PASS_FACTOR, min_tips: int = MIN_TIPS,
           max_self_penetration_mm: float = MAX_SELF_PENETRATION_MM):
    """The ``num_grasps`` best of ``grasps`` by their closing: first those that pass (closing
    factor >= ``pass_factor``, at most :data:`MAX_PENETRATION_MM` deep in the object by the
    ``max_penetration_mm`` feature where the grasps have it) with >= ``min_tips`` fingertips
    after the squeeze and <= ``max_self_penetration_mm`` hand–hand penetration at the grasp,
    then the other passing grasps, then the rest; each tier by score x factor, best first.

    Args:
      hand, obj: as for :func:`graspd_jax.evaluate.evaluate`.
      grasps: :class:`graspd_jax.Grasps`, the candidates (e.g. ``optimize(num_grasps=k n)``).
      num_grasps: n, the grasps kept.
      config: the protocol (default ``EvalConfig()``).
      pass_factor: the closing factor a candidate passes from.
      min_tips, max_self_penetration_mm: what sets the first tier apart from the other
        passing grasps (0 and ``inf``: nothing, passing grasps rank by the product alone).

    Returns:
      Grasps: n of them, best first (ties by the factor, then the input order), ``score``
      multiplied by the closing factor, ``features`` with ``closing_drift_cm``,
      ``closing_rotation_deg``, ``closing_fingertips``, ``closing_self_penetration_mm``,
      ``closing_factor`` and ``screen_tier`` (0, 1, 2) added.
    """
    r = closing_of(hand, obj, grasps, config)
    factor = closing_factor(r)
    n = len(factor)
    base = np.ones(n) if grasps.score is None else np.asarray(grasps.score, np.float64)
    score = np.where(np.isfinite(base), base, 0.0) * factor
    tips = np.asarray(r.fingertips_in_contact, np.float64)
    self_mm = np.asarray(r.self_penetration_mm, np.float64)
    features = dict(grasps.features or {})
    depth = features.get("max_penetration_mm")
    features.update(closing_drift_cm=np.asarray(r.drift_cm, np.float64),
                    closing_rotation_deg=np.asarray(r.rotation_deg, np.float64),
                    closing_fingertips=tips, closing_self_penetration_mm=self_mm,
                    closing_factor=factor,
                    screen_tier=screen_tier(factor, tips, self_mm, pass_factor=pass_factor,
                                            min_tips=min_tips,
                                            max_self_penetration_mm=max_self_penetration_mm,
                                            penetration_mm=depth))
    return _best(dataclasses.replace(grasps, score=score, features=features), num_grasps,
                 max_self_penetration_mm)


def _within(depth_mm, limit_mm: float) -> np.ndarray:
    """(n,) bool: ``depth_mm`` at most ``limit_mm`` (NaN: not within any limit)."""
    depth_mm = np.asarray(depth_mm, np.float64)
    return np.where(np.isnan(depth_mm), np.inf, depth_mm) <= limit_mm


def screen_tier(factor, tips, self_penetration_mm, *, pass_factor: float = PASS_FACTOR,
                min_tips: int = MIN_TIPS,
                max_self_penetration_mm: float = MAX_SELF_PENETRATION_MM,
                penetration_mm=None,
                max_penetration_mm: float = MAX_PENETRATION_MM) -> np.ndarray:
    """(n,) float: 0 for a grasp that passes (``factor`` >= ``pass_factor`` and, where
    ``penetration_mm`` (n,) is given, at most ``max_penetration_mm`` deep in the object) with
    >= ``min_tips`` fingertips and <= ``max_self_penetration_mm`` hand–hand penetration (NaN
    depths count as infinite), 1 for another passing grasp, 2 for the rest."""
    passed = np.asarray(factor, np.float64) >= pass_factor
    if penetration_mm is not None:
        passed = passed & _within(penetration_mm, max_penetration_mm)
    first = (passed & (np.asarray(tips, np.float64) >= min_tips)
             & _within(self_penetration_mm, max_self_penetration_mm))
    return np.where(first, 0.0, np.where(passed, 1.0, 2.0))


def over_limits(self_penetration_mm, penetration_mm=None, *,
                max_self_penetration_mm: float = MAX_SELF_PENETRATION_MM,
                max_penetration_mm: float = MAX_PENETRATION_MM) -> np.ndarray:
    """(n,) bool: grasps deeper than a depth target, hand–hand (``self_penetration_mm``, the
    closing's) or, where ``penetration_mm`` is given, in the object (NaN: deeper). No tier-0
    grasp is; a tier-1 grasp can be over the hand–hand limit (it passes but is not in the first
    tier), a tier-2 grasp over either."""
    out = ~_within(self_penetration_mm, max_self_penetration_mm)
    if penetration_mm is not None:
        out = out | ~_within(penetration_mm, max_penetration_mm)
    return out


def ranking(score, factor, tier, over=None) -> np.ndarray:
    """(n,) indices of screened grasps, best first: those not ``over`` (n,) bool
    (:func:`over_limits`: issue 8's depth targets are limits, no real hand and object take
    such a pose) before those over, whatever their tiers; then by ``tier``
    (:func:`screen_tier`), then by ``score`` (score x closing factor) descending, then
    (grasps scored 0 elsewhere, e.g. loaded) by the closing ``factor``, then in order. The
    order :func:`screen` keeps (:func:`screened_order` reads it from saved features)."""
    factor = np.asarray(factor, np.float64)
    over = np.zeros(len(factor)) if over is None else np.asarray(over, np.float64)
    return np.lexsort((np.arange(len(factor)), -factor, -np.asarray(score, np.float64),
                       np.asarray(tier, np.float64), over))


def features_over_limits(features, **limits) -> np.ndarray | None:
    """:func:`over_limits` of screened grasps' ``features`` (a mapping of name to (n,)), None
    where the closing's hand–hand depth is not among them (grasps screened before it was
    saved)."""
    self_mm = features.get("closing_self_penetration_mm")
    if self_mm is None:
        return None
    return over_limits(self_mm, features.get("max_penetration_mm"), **limits)


def screened_order(score, features, **limits) -> np.ndarray:
    """:func:`ranking` of screened grasps from their ``score`` (n,) and ``features`` (a
    mapping with ``closing_factor``, ``screen_tier`` and, where saved, the depths
    :func:`features_over_limits` reads; ``limits`` as for :func:`over_limits`)."""
    return ranking(score, features["closing_factor"], features["screen_tier"],
                   features_over_limits(features, **limits))


def _best(screened, num_grasps: int,
          max_self_penetration_mm: float = MAX_SELF_PENETRATION_MM):
    """The ``num_grasps`` best of screened grasps (:func:`screened_order`)."""
    order = screened_order(screened.score, screened.features,
                           max_self_penetration_mm=max_self_penetration_mm)
    return screened.take(order[: int(num_grasps)])


def screen_rounds(hand, obj, grasps, num_grasps: int, more, *, rounds: int = DEFAULT_ROUNDS,
                  config: EvalConfig | None = None, pass_factor: float = PASS_FACTOR,
                  min_tips: int = MIN_TIPS,
                  max_self_penetration_mm: float = MAX_SELF_PENETRATION_MM,
                  until_tier: int = UNTIL_TIER, min_score: float = MIN_SCORE):
    """:func:`screen` over candidates drawn in rounds, for objects where few close well.

    The candidates ``grasps`` are screened; while fewer than ``num_grasps`` of all screened
    so far are in tier ``until_tier`` or better (:func:`screen_tier`; 0: passing with the
    fingertips and no self-penetration, 1: passing) with a score (x closing factor) of at
    least ``min_score`` and within the depth targets (:func:`over_limits`: only a tier-1 grasp
    can be over), and fewer than ``rounds`` rounds ran,
    ``more(r)`` (r = 1, 2, ...) gives the next round's candidates (e.g. the optimiser with the
    r-th key folded in), screened alike. One round where enough are: :func:`screen`.

    Args:
      hand, obj, grasps, num_grasps, config, min_tips, max_self_penetration_mm: as for
        :func:`screen`.
      more: ``r -> Grasps``, round r's candidates.
      rounds: at most this many rounds (1: :func:`screen`).
      pass_factor: the closing factor a candidate passes from.
      until_tier: 0 or 1, the tier whose count stops the rounds (:data:`UNTIL_TIER`).
      min_score: the screened score from which a grasp of that tier counts
        (:data:`MIN_SCORE`; 0: every one).

    Returns:
      Grasps: the ``num_grasps`` best of every round's candidates, as :func:`screen` orders
      them, ``features["screen_round"]`` the round each came from and
      ``features["screen_rounds"]`` how many rounds ran (the same for all).
    """
    from graspd_jax.optim.optimizer import Grasps

    pool, r = [], 0
    while True:
        g = screen(hand, obj, grasps, len(grasps), config=config, pass_factor=pass_factor,
                   min_tips=min_tips, max_self_penetration_mm=max_self_penetration_mm)
        pool.append(dataclasses.replace(g, features={
            **g.features, "screen_round": np.full(len(g), float(r))}))
        r += 1
        enough = sum(int(np.sum((p.features["screen_tier"] <= until_tier)
                                & (np.asarray(p.score, np.float64) >= min_score)
                                & ~features_over_limits(
                                    p.features,
                                    max_self_penetration_mm=max_self_penetration_mm)))
                     for p in pool)
        if enough >= num_grasps or r >= rounds:
            break
        grasps = more(r)
    kept = _best(Grasps.concat(pool), num_grasps, max_self_penetration_mm)
    return dataclasses.replace(kept, features={
        **kept.features, "screen_rounds": np.full(len(kept), float(r))})
