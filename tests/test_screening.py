"""The closing screen: the factor's closed form and limits, and the ranking it gives (score x
factor, best first, ties in input order, features recorded). The closing rollouts themselves
are tested against an ``mj_step`` loop in test_simulate.py, the screen inside a sweep in
test_sweep.py."""

import dataclasses

import numpy as np
import pytest

from graspd_jax.evaluate import screening
from graspd_jax.evaluate.simulate import ClosingResult
from graspd_jax.optim.optimizer import Grasps


def _closing(drift, rot, tips, start_fail=None, finite=None, self_mm=None) -> ClosingResult:
    n = len(drift)
    return ClosingResult(drift_cm=np.asarray(drift, float), rotation_deg=np.asarray(rot, float),
                         fingertips_in_contact=np.asarray(tips),
                         start_fail=np.zeros(n, bool) if start_fail is None else
                         np.asarray(start_fail),
                         finite=np.ones(n, bool) if finite is None else np.asarray(finite),
                         self_penetration_mm=np.zeros(n) if self_mm is None else
                         np.asarray(self_mm, float))


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def test_closing_factor_closed_form_and_limits():
    a, b, c, d = screening.CLOSING_FACTOR
    r = _closing([0.0, 0.5, 2.0, 0.3, 1e300, 0.0, 0.0], [0.0, 3.0, 20.0, 1.0, 0.0, 0.0, 0.0],
                 [4, 3, 0, 9, 5, 5, 5], start_fail=[0, 0, 0, 0, 0, 1, 0],
                 finite=[1, 1, 1, 1, 1, 1, 0])
    f = screening.closing_factor(r)
    assert f[0] == pytest.approx(_sigmoid(a + 4 * d), rel=1e-12)
    assert f[1] == pytest.approx(_sigmoid(a - 0.5 * b - 3 * c + 3 * d), rel=1e-12)
    assert f[2] == pytest.approx(_sigmoid(a - 2 * b - 20 * c), rel=1e-12)
    assert f[3] == pytest.approx(_sigmoid(a - 0.3 * b - c + screening.MAX_TIPS * d), rel=1e-12)
    assert f[4] == 0.0  # an object thrown far: no overflow, no NaN
    assert f[5] == 0.0 and f[6] == 0.0  # start-check failure, non-finite grasp
    assert np.all((f >= 0) & (f <= 1))
    # drift, turn and lost fingertips each lower it
    base = screening.closing_factor(_closing([0.5], [5.0], [3]))[0]
    for worse in (_closing([1.5], [5.0], [3]), _closing([0.5], [15.0], [3]),
                  _closing([0.5], [5.0], [1])):
        assert screening.closing_factor(worse)[0] < base


def _grasps(n: int, score) -> Grasps:
    z = np.zeros((n, 3))
    return Grasps(wrist_pos=z + np.arange(n)[:, None], wrist_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
                  joints=np.zeros((n, 2)), pregrasp_joints=np.zeros((n, 2)),
                  squeeze_joints=np.zeros((n, 2)), loss=np.zeros(n), terms={},
                  valid=np.ones(n, bool), joint_names=("a", "b"),
                  score=np.asarray(score, float), features={"escape_margin": np.arange(n) * 1.0})


def test_screen_keeps_the_best_by_score_times_factor(monkeypatch):
    r = _closing([3.0, 0.2, 0.2, 0.2, 0.2], [20.0, 2.0, 2.0, 2.0, 2.0], [0, 4, 4, 1, 4],
                 start_fail=[0, 0, 0, 0, 1])
    monkeypatch.setattr(screening, "closing_of", lambda hand, obj, grasps, config=None: r)
    g = _grasps(5, [0.9, 0.5, 0.5, 0.8, 0.95])
    loose = dict(min_tips=0, max_self_penetration_mm=np.inf)  # no tier within the passing
    best = screening.screen(None, None, g, 3, **loose)
    f = screening.closing_factor(r)
    expected = np.argsort(-(g.score * f), kind="stable")[:3]
    # the score's favourites (0, 4) close badly or fail the start check; 1 and 2 tie
    assert expected.tolist() == [3, 1, 2]
    np.testing.assert_array_equal(best.wrist_pos[:, 0], expected)
    np.testing.assert_allclose(best.score, (g.score * f)[expected], rtol=1e-12)
    np.testing.assert_allclose(best.features["closing_factor"], f[expected])
    np.testing.assert_allclose(best.features["closing_drift_cm"], r.drift_cm[expected])
    np.testing.assert_array_equal(best.features["closing_fingertips"], [1, 4, 4])
    np.testing.assert_array_equal(best.features["escape_margin"], expected)  # kept
    assert len(best.loss) == 3
    # no optimiser score (grasps from elsewhere, scored 0): the factor alone ranks them
    bare = screening.screen(None, None, dataclasses.replace(g, score=None), 2, **loose)
    assert np.all(bare.score == 0.0)
    assert bare.wrist_pos[:, 0].tolist() == [1, 2]  # the factor alone: 4 tips before 1


def test_screen_keeps_grasps_that_pass_before_those_that_do_not(monkeypatch):
    """A grasp whose closing passes (factor >= PASS_FACTOR) but with a low score is kept
    before one with a higher score x factor that does not pass; within each group, score x
    factor."""
    r = _closing([0.2, 1.5, 0.2, 1.0], [2.0, 6.0, 2.0, 8.0], [4, 1, 4, 1])
    f = screening.closing_factor(r)
    assert f[0] > 0.9 and f[2] > 0.9 and f[1] < screening.PASS_FACTOR and \
        f[3] < screening.PASS_FACTOR
    monkeypatch.setattr(screening, "closing_of", lambda hand, obj, grasps, config=None: r)
    g = _grasps(4, [0.05, 0.9, 0.04, 0.95])
    assert g.score[1] * f[1] > g.score[0] * f[0]  # the product alone would keep 1 first
    best = screening.screen(None, None, g, 4)
    assert best.wrist_pos[:, 0].tolist() == [0, 2, 3, 1]
    # pass_factor 0, no tip or self-penetration tier: the product alone ranks
    prod = screening.screen(None, None, g, 4, pass_factor=0.0, min_tips=0,
                            max_self_penetration_mm=np.inf)
    assert prod.wrist_pos[:, 0].tolist() == np.argsort(-(g.score * f), kind="stable").tolist()


def test_screen_keeps_passing_grasps_with_three_tips_and_no_self_penetration_first(
        monkeypatch):
    """Of five passing grasps, those with >= MIN_TIPS fingertips and <= MAX_SELF_PENETRATION_MM
    (tier 0) come before the other passing ones (tier 1: 2 tips; 0.8 mm; a non-finite depth),
    whatever their scores, and those before a grasp that does not pass (tier 2); the two over
    the hand–hand depth limit (0.8 mm, non-finite) after all of those; then score x factor.
    The tiers are saved; with min_tips 0 and no depth limit, passing alone."""
    r = _closing([0.1, 0.1, 0.1, 0.1, 0.1, 4.0], [1.0] * 6, [2, 3, 4, 5, 3, 1],
                 self_mm=[0.0, 0.8, 0.5, 0.1, np.nan, 0.0])
    f = screening.closing_factor(r)
    assert np.all(f[:5] >= screening.PASS_FACTOR) and f[5] < screening.PASS_FACTOR
    monkeypatch.setattr(screening, "closing_of", lambda hand, obj, grasps, config=None: r)
    g = _grasps(6, [0.9, 0.95, 0.1, 0.2, 0.99, 1.0])
    best = screening.screen(None, None, g, 6)
    assert best.wrist_pos[:, 0].tolist() == [3, 2, 0, 5, 4, 1]
    np.testing.assert_array_equal(best.features["screen_tier"], [0, 0, 1, 2, 1, 1])
    np.testing.assert_array_equal(best.features["closing_self_penetration_mm"],
                                  np.asarray(r.self_penetration_mm)[[3, 2, 0, 5, 4, 1]])
    tiers = screening.screen_tier(f, r.fingertips_in_contact, r.self_penetration_mm)
    np.testing.assert_array_equal(tiers, [1, 1, 0, 0, 1, 2])
    loose = screening.screen(None, None, g, 6, min_tips=0, max_self_penetration_mm=np.inf)
    passing = [int(i) for i in np.argsort(-(g.score * f)[:5], kind="stable")]
    assert loose.wrist_pos[:, 0].tolist() == passing + [5]


def test_ranking_puts_grasps_over_a_depth_limit_last():
    """over_limits: hand–hand depth over MAX_SELF_PENETRATION_MM or object depth over
    MAX_PENETRATION_MM (NaN: over); ranking puts those within the limits first, then orders by
    tier, then score; features_over_limits reads them from the features (None without the hand–hand
    depth)."""
    self_mm = np.array([0.6, 0.0, 0.0, np.nan, 0.2])
    depth = np.array([0.0, 1.5, 0.0, 0.0, 1.0])
    over = screening.over_limits(self_mm, depth)
    np.testing.assert_array_equal(over, [True, True, False, True, False])
    np.testing.assert_array_equal(screening.over_limits(self_mm), [True, False, False, True,
                                                                   False])
    score = np.array([0.9, 0.8, 0.1, 0.7, 0.2])
    tier = np.array([1.0, 2.0, 1.0, 1.0, 2.0])
    factor = np.ones(5)
    assert screening.ranking(score, factor, tier).tolist() == [0, 3, 2, 1, 4]
    assert screening.ranking(score, factor, tier, over).tolist() == [2, 4, 0, 3, 1]
    saved = {"closing_self_penetration_mm": self_mm, "max_penetration_mm": depth}
    np.testing.assert_array_equal(screening.features_over_limits(saved), over)
    assert screening.features_over_limits({"closing_factor": factor}) is None


def test_a_grasp_deeper_than_the_limit_in_the_object_does_not_pass(monkeypatch):
    """Four grasps that close well with 4 fingertips; the optimiser's max_penetration_mm
    feature 0.0, 2.2, 1.0, NaN: the 2.2 mm and the NaN one fall to tier 2 (not passing),
    behind the others whatever their scores; without the feature the depth is not read."""
    r = _closing([0.1] * 4, [1.0] * 4, [4] * 4)
    monkeypatch.setattr(screening, "closing_of", lambda hand, obj, grasps, config=None: r)
    g = _grasps(4, [0.5, 0.99, 0.4, 0.98])
    g = dataclasses.replace(g, features={"max_penetration_mm": np.array([0.0, 2.2, 1.0, np.nan])})
    assert screening.MAX_PENETRATION_MM == 1.0
    best = screening.screen(None, None, g, 4)
    assert best.wrist_pos[:, 0].tolist() == [0, 2, 1, 3]
    np.testing.assert_array_equal(best.features["screen_tier"], [0, 0, 2, 2])
    f = screening.closing_factor(r)
    np.testing.assert_array_equal(screening.screen_tier(f, r.fingertips_in_contact,
                                                        r.self_penetration_mm), [0, 0, 0, 0])
    blind = screening.screen(None, None, dataclasses.replace(g, features={}), 4)
    assert blind.wrist_pos[:, 0].tolist() == [1, 3, 0, 2]


def test_screen_rounds_draws_more_candidates_until_enough_close_well(monkeypatch):
    """Round r's candidates are 4 grasps of which one closes well (drift 0.1 cm against 3 cm):
    3 kept need rounds 0, 1 and 2; the 3 kept are those, best first, each marked with its
    round; with rounds=2 the third kept is the best of the rest; where round 0 has enough,
    no further round is drawn."""
    def closing(hand, obj, grasps, config=None):  # good: wrist_pos[:, 1] == 1
        good = grasps.wrist_pos[:, 1] == 1.0
        n = len(good)
        return _closing(np.where(good, 0.1, 3.0), np.zeros(n), np.where(good, 4, 0))

    monkeypatch.setattr(screening, "closing_of", closing)

    def candidates(r, good=(2,)):
        g = _grasps(4, [0.5, 0.6, 0.4, 0.3])
        return dataclasses.replace(g, wrist_pos=np.stack(
            [np.full(4, 10.0 * r) + np.arange(4), np.isin(np.arange(4), good) * 1.0,
             np.zeros(4)], axis=1))

    drawn = []

    def more(r):
        drawn.append(r)
        return candidates(r)

    best = screening.screen_rounds(None, None, candidates(0), 3, more, rounds=4)
    assert drawn == [1, 2]
    assert np.all(best.wrist_pos[:, 1] == 1.0)  # the three that close well
    assert sorted(best.features["screen_round"].tolist()) == [0.0, 1.0, 2.0]
    assert np.all(best.features["screen_rounds"] == 3.0)
    assert np.all(best.features["closing_factor"] >= screening.PASS_FACTOR)
    drawn.clear()
    capped = screening.screen_rounds(None, None, candidates(0), 3, more, rounds=2)
    assert drawn == [1]
    assert capped.wrist_pos[:2, 1].tolist() == [1.0, 1.0] and capped.wrist_pos[2, 1] == 0.0
    drawn.clear()
    enough = screening.screen_rounds(None, None, candidates(0, good=(0, 1, 3)), 3, more)
    assert drawn == [] and np.all(enough.wrist_pos[:, 1] == 1.0)
    one = screening.screen(None, None, candidates(0, good=(0, 1, 3)), 3)
    np.testing.assert_array_equal(enough.wrist_pos, one.wrist_pos)


@pytest.mark.parametrize("others", ["two_tips", "into_the_hand"])
def test_screen_rounds_go_on_until_enough_are_in_the_first_tier(monkeypatch, others):
    """Every candidate closes well (drift 0.1 cm); round r's wrist_pos[:, 1] == 1 ones keep 4
    fingertips on the object, the others are in tier 1: 2 fingertips, or 4 but 0.8 mm into
    the hand (over the hand–hand limit). With 3 kept and one first-tier candidate a round, the
    default rounds run until 3 are in tier 0 (rounds 0-2) and keep those; with until_tier=1
    round 0's 4 passing candidates are enough, unless 3 of them are over the limit: those do
    not count, and the rounds go on as for tier 0."""
    def closing(hand, obj, grasps, config=None):
        good = grasps.wrist_pos[:, 1] == 1.0
        deep = others == "into_the_hand"
        return _closing(np.full(len(good), 0.1), np.zeros(len(good)),
                        np.where(good | deep, 4, 2), self_mm=np.where(good | (not deep), 0.0, 0.8))

    monkeypatch.setattr(screening, "closing_of", closing)

    def candidates(r):
        g = _grasps(4, [0.5, 0.6, 0.4, 0.3])
        return dataclasses.replace(g, wrist_pos=np.stack(
            [np.full(4, 10.0 * r) + np.arange(4), (np.arange(4) == 3) * 1.0, np.zeros(4)],
            axis=1))

    drawn = []

    def more(r):
        drawn.append(r)
        return candidates(r)

    assert screening.UNTIL_TIER == 0
    best = screening.screen_rounds(None, None, candidates(0), 3, more, rounds=8)
    assert drawn == [1, 2]
    assert np.all(best.features["screen_tier"] == 0)
    assert sorted(best.wrist_pos[:, 0].tolist()) == [3.0, 13.0, 23.0]
    drawn.clear()
    passing = screening.screen_rounds(None, None, candidates(0), 3, more, until_tier=1)
    if others == "two_tips":
        assert drawn == []
        assert passing.features["screen_tier"].tolist() == [0.0, 1.0, 1.0]
    else:
        assert drawn == [1, 2]
        assert sorted(passing.wrist_pos[:, 0].tolist()) == [3.0, 13.0, 23.0]


def test_screen_rounds_count_only_grasps_from_the_score_floor(monkeypatch):
    """Every candidate is in tier 0 (drift 0.1 cm, 4 fingertips, factor ~0.99); round r's
    scores are 0.01 but for one of 0.5 in round 2. With 3 kept, min_score 0 stops after
    round 0; the default floor (0.05) draws until round 2 gives one over it and the rounds
    reach the cap, and the grasp over the floor is kept first."""
    def closing(hand, obj, grasps, config=None):
        n = len(grasps.score)
        return _closing(np.full(n, 0.1), np.zeros(n), np.full(n, 4))

    monkeypatch.setattr(screening, "closing_of", closing)

    def candidates(r):
        g = _grasps(4, [0.5 if (r == 2 and i == 1) else 0.01 for i in range(4)])
        return dataclasses.replace(g, wrist_pos=g.wrist_pos + 10.0 * r)

    drawn = []

    def more(r):
        drawn.append(r)
        return candidates(r)

    every = screening.screen_rounds(None, None, candidates(0), 3, more, min_score=0.0)
    assert drawn == [] and np.all(every.features["screen_tier"] == 0)
    assert screening.MIN_SCORE == 0.05
    floor = screening.screen_rounds(None, None, candidates(0), 3, more, rounds=4)
    assert drawn == [1, 2, 3]
    assert np.all(floor.features["screen_rounds"] == 4.0)
    assert floor.wrist_pos[0, 0] == 21.0 and floor.score[0] > 0.45
    assert np.all(floor.score[1:] < screening.MIN_SCORE)


def test_the_sweeps_default_rounds_are_the_screens():
    from graspd_jax.sweep import settings

    assert settings.DEFAULT_ROUNDS == screening.DEFAULT_ROUNDS
    assert settings.SweepOptions().rounds == screening.DEFAULT_ROUNDS
    assert settings.DEFAULT_UNTIL_TIER == screening.UNTIL_TIER
    assert settings.SweepOptions().until_tier == screening.UNTIL_TIER


def test_grasps_concat_undoes_take():
    """``Grasps.concat`` of consecutive ``take`` slices is the grasps they came from (every
    array field, terms and features), as the screen's rounds pool them."""
    g = _grasps(5, [0.1, 0.2, 0.3, 0.4, 0.5])
    g = dataclasses.replace(g, terms={"task": np.arange(5.0)})
    back = Grasps.concat([g.take(slice(0, 2)), g.take(slice(2, 3)), g.take(slice(3, 5))])
    for f in dataclasses.fields(Grasps):
        a, b = getattr(g, f.name), getattr(back, f.name)
        if isinstance(a, dict):
            assert a.keys() == b.keys()
            for k in a:
                np.testing.assert_array_equal(a[k], b[k])
        elif isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b
    assert Grasps.concat([g]) is g
