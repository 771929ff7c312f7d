"""The large-pool search against exhaustive scoring, and its place in the optimizer."""

from __future__ import annotations

import math

import numpy as np
import pytest

import prefgym as pg
from prefgym import acquisition as acq
from prefgym import fast_scores
from prefgym.candidates import MAX_ALL_SUBSETS, all_subsets, slate_keys
from prefgym.search import FOCUS_ROWS, focused_slates, search_slates, utility_variances

NONE_ASKED = np.empty(0, dtype=np.int64)


def _answered_belief(pool, num_answers, seed, kind=None, num_samples=60):
    kind = kind or pg.Preference(2)
    rng = np.random.default_rng(seed)
    belief = pg.ParticleBelief(pool.dim, num_samples, rng=rng)
    user = pg.SoftmaxUser(pg.sample_unit_sphere(1, pool.dim, rng)[0])
    for _ in range(num_answers):
        query = pg.Query.from_pool(kind, rng.choice(len(pool), kind.size, replace=False), pool)
        belief.update(query, user.respond(query, rng))
    return belief


def _exhaustive(belief, pool, kind):
    slates = all_subsets(len(pool), kind.size)
    exp = fast_scores.exp_utilities(belief.utilities(pool.features), belief.weights, np.float64)
    return fast_scores.scores("mutual_information", kind, exp, slates, belief.delta).max()


@pytest.mark.parametrize("kind, pool_size", [(pg.Preference(2), 1500), (pg.WeakComparison(), 1500),
                                              (pg.Preference(3), 110), (pg.FullRanking(3), 80)],
                         ids=repr)
def test_the_search_finds_at_least_99_percent_of_the_exhaustive_best(kind, pool_size):
    pool = pg.TrajectorySet(np.random.default_rng(7).standard_normal((pool_size, 4)))
    for num_answers, seed in ((0, 1), (8, 2)):
        belief = _answered_belief(pool, num_answers, seed, kind)
        slates, scores = search_slates("mutual_information", kind, belief.utilities,
                                       pool.features, belief.weights, belief.delta, NONE_ASKED,
                                       10, np.random.default_rng(seed))
        assert scores[0] >= 0.99 * _exhaustive(belief, pool, kind)
        assert np.all(np.diff(scores) <= 0) and len(np.unique(slate_keys(slates, pool_size))) == 10


def test_search_scores_are_exact_and_asked_slates_stay_out():
    pool = pg.TrajectorySet(np.random.default_rng(3).standard_normal((800, 3)))
    belief = _answered_belief(pool, 5, 4)
    slates, scores = search_slates("mutual_information", pg.Preference(2), belief.utilities,
                                   pool.features, belief.weights, belief.delta, NONE_ASKED, 20,
                                   np.random.default_rng(0))
    utilities = belief.utilities(pool.features)
    exact = acq.block_scores("mutual_information", slates, utilities, belief.weights,
                             pg.Preference(2), belief.delta, np.random.default_rng(0))
    np.testing.assert_allclose(scores, exact, rtol=0, atol=1e-12)
    asked = slate_keys(slates[:3], len(pool))
    again, _ = search_slates("mutual_information", pg.Preference(2), belief.utilities,
                             pool.features, belief.weights, belief.delta, asked, 20,
                             np.random.default_rng(0))
    assert not np.isin(slate_keys(again, len(pool)), asked).any()
    np.testing.assert_array_equal(again[:5], slates[3:8])


def test_climbs_start_from_asked_slates_when_the_screen_holds_no_other():
    # K = 8 screens 9 members (9 slates): with those asked the search found nothing among
    # the 2.6·10⁹ others
    from prefgym.search import _pass_samples, _screen_members, _stream

    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((60, 3)))
    belief = pg.ParticleBelief(3, 20, rng=0)
    columns, _ = _pass_samples(belief.weights, np.random.default_rng(0))  # M ≤ 32: no draw
    extremes, spread, *_ = _stream(belief.utilities, pool.features, belief.weights, columns)
    members = _screen_members(extremes, spread, 8, 600, np.random.default_rng(0))
    asked = slate_keys(members[all_subsets(len(members), 8)], len(pool))
    assert len(asked) == 9
    slates, scores = search_slates("mutual_information", pg.Preference(8), belief.utilities,
                                   pool.features, belief.weights, belief.delta, asked, 5,
                                   np.random.default_rng(0))
    assert len(slates) == 5 and np.all(scores > 0)
    assert not np.isin(slate_keys(slates, len(pool)), asked).any()


def test_the_screens_random_members_come_from_the_whole_pool():
    # they were the lowest indices of twice as many draws: on a pool of 100,000 none above
    # ~34,000, so the search depended on the order of the pool
    from prefgym.search import _screen_members

    members = _screen_members(np.array([0, 1]), np.zeros(100_000), 2, 600,
                              np.random.default_rng(0))
    assert len(members) == 600 == len(np.unique(members))
    assert np.count_nonzero(members >= 50_000) > 100  # ~200 of the ~400 random ones


@pytest.mark.parametrize("change, error, message", [
    ({"num": -1}, ValueError, "^num: expected an integer ≥ 1"),  # returned 1,223 slates
    ({"name": "random"}, ValueError, "^name: unknown value 'random'"),  # scored as volume
    ({"name": "bogus"}, ValueError, "^name: unknown value"),  # a KeyError
    ({"screen": 2}, ValueError, "^screen: expected an integer ≥ 3"),  # returned nothing
    ({"starts": 0}, ValueError, "^starts: "), ({"shortlist": 2.5}, TypeError, "^shortlist: "),
    ({"query_type": pg.Preference(60)}, ValueError, "^size: K = 60 is more than"),
])
def test_bad_search_arguments_are_named_before_any_work(change, error, message):
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((50, 3)))
    belief = pg.ParticleBelief(3, 10, rng=0)
    arguments = {"name": "mutual_information", "query_type": pg.Preference(2),
                 "utilities": belief.utilities, "features": pool.features,
                 "weights": belief.weights, "delta": belief.delta, "asked": NONE_ASKED,
                 "num": 5, "rng": np.random.default_rng(0), **change}
    with pytest.raises(error, match=message):
        search_slates(**arguments)


@pytest.mark.parametrize("change, error, message", [
    ({"num": -5}, ValueError, "^num: "), ({"size": 0}, ValueError, "^size: "),
    ({"size": 60}, ValueError, "^size: K = 60"), ({"focus": -3}, ValueError, "^focus: "),
    ({"focus": 2.5}, TypeError, "^focus: "),
])
def test_bad_focused_slates_arguments_are_named(change, error, message):
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((50, 3)))
    belief = pg.ParticleBelief(3, 10, rng=0)
    arguments = {"utilities": belief.utilities, "features": pool.features,
                 "weights": belief.weights, "size": 2, "num": 5, "focus": 10,
                 "asked": NONE_ASKED, "rng": np.random.default_rng(0), **change}
    with pytest.raises(error, match=message):
        focused_slates(**arguments)


def test_the_optimizer_searches_pools_too_large_to_list():
    pool_size = 3200
    assert math.comb(pool_size, 2) > MAX_ALL_SUBSETS
    pool = pg.TrajectorySet(np.random.default_rng(5).standard_normal((pool_size, 4)))
    belief = pg.ParticleBelief(4, 40, rng=1)
    for method in ("greedy", "dpp"):
        selection = pg.QueryOptimizer(batch_method=method, batch_size=5).select(belief, pool, 0)
        assert selection.slates.shape == (5, 2)
        assert len(np.unique(slate_keys(selection.slates, pool_size))) == 5
    with pytest.raises(ValueError, match="num_candidates"):  # random lists every pair
        pg.QueryOptimizer("random").select(belief, pool, 0)


def test_search_on_request_agrees_with_listing_on_a_small_pool():
    pool = pg.TrajectorySet(np.random.default_rng(9).standard_normal((60, 3)))
    belief = _answered_belief(pool, 3, 6)
    listed = pg.QueryOptimizer().select(belief, pool, 0)
    searched = pg.QueryOptimizer(search=True).select(belief, pool, 0)
    np.testing.assert_array_equal(np.sort(searched.slates, axis=1), np.sort(listed.slates, axis=1))
    np.testing.assert_allclose(searched.scores, listed.scores, rtol=0, atol=1e-12)


def test_search_is_refused_where_it_does_not_apply():
    with pytest.raises(ValueError, match="search"):
        pg.QueryOptimizer("random", search=True)
    with pytest.raises(ValueError, match="search"):
        pg.QueryOptimizer(search=True, num_candidates=100)


def test_a_climb_pass_finds_the_best_partner_that_every_sample_would():
    """A pass scores the pool with 32 of the M = 100 samples and re-scores its shortlist with
    all of them: its best partner of each anchor is the exhaustive (all-sample) best one."""
    from prefgym import search

    pool = pg.TrajectorySet(np.random.default_rng(11).standard_normal((4000, 5)))
    kind = pg.Preference(2)
    for num_answers, seed in ((0, 1), (10, 2), (25, 3)):
        belief = _answered_belief(pool, num_answers, seed, num_samples=100)
        rng = np.random.default_rng(seed)
        problem = search._Problem("mutual_information", kind, belief.utilities, pool.features,
                                  belief.weights, belief.delta, NONE_ASKED, rng)
        columns, pass_weights = search._pass_samples(belief.weights, rng)
        assert len(columns) == 32 and np.allclose(pass_weights, 1 / 32)
        utilities = belief.utilities(pool.features)
        coarse = fast_scores.exp_utilities(utilities[:, columns], pass_weights)
        exact = fast_scores.exp_utilities(utilities, belief.weights, np.float64)
        for anchor in rng.choice(len(pool), 5, replace=False):
            best = search._pass(np.array([anchor]), problem, coarse, shortlist=128)
            every = fast_scores.anchored_scores("mutual_information", kind, exact,
                                                np.array([anchor]), belief.delta)
            every[anchor] = -np.inf
            assert best[0, 1] == every.argmax()


def test_pass_samples_are_drawn_by_weight():
    from prefgym.search import _pass_samples

    weights = np.zeros(100)
    weights[[3, 70]] = [0.25, 0.75]
    columns, pass_weights = _pass_samples(weights, np.random.default_rng(0))
    assert np.bincount(columns, minlength=100)[[3, 70]].tolist() == [8, 24]
    few = np.full(20, 0.05)  # M ≤ 32: every sample, with its own weight
    columns, pass_weights = _pass_samples(few, np.random.default_rng(0))
    np.testing.assert_array_equal(columns, np.arange(20))
    assert pass_weights is few


def test_utility_variances_by_hand():
    utilities = np.array([[1.0, 3.0], [2.0, 2.0]])  # (n = 2, M = 2)
    weights = np.array([0.25, 0.75])  # means 2.5 and 2: variances 0.25·2.25 + 0.75·0.25
    np.testing.assert_allclose(utility_variances(utilities, weights), [0.75, 0.0])


def test_a_tie_at_the_focus_cut_takes_its_lowest_rows_on_any_cpu():
    # 3 distinct trajectories, each repeated: the variances tie in blocks of 100
    features = np.repeat(np.random.default_rng(4).standard_normal((3, 4)), 100, axis=0)
    pool = pg.TrajectorySet(features)
    belief = _answered_belief(pool, 2, 3)
    variances = utility_variances(belief.utilities(pool.features), belief.weights)
    order = np.argsort(-variances[::100])  # the blocks, least certain first
    slates = focused_slates(belief.utilities, pool.features, belief.weights, 2, 10_000, 150,
                            NONE_ASKED, np.random.default_rng(0))
    expected = np.r_[np.arange(100) + 100 * order[0], np.arange(50) + 100 * order[1]]
    assert set(slates.ravel().tolist()) == set(expected.tolist())  # not argpartition's pick


def test_focused_slates_come_from_the_least_certain_rows_of_a_sample():
    pool = pg.TrajectorySet(np.random.default_rng(2).standard_normal((25_000, 4)))
    belief = _answered_belief(pool, 6, 3, num_samples=100)
    unasked = focused_slates(belief.utilities, pool.features, belief.weights, 2, 500, 64,
                             NONE_ASKED, np.random.default_rng(9))
    asked = slate_keys(unasked[:50], len(pool))  # slates it would offer: left out now
    slates = focused_slates(belief.utilities, pool.features, belief.weights, 2, 500, 64,
                            asked, np.random.default_rng(9))
    rng = np.random.default_rng(9)  # the same draws: the sampled rows come first
    rows = np.sort(rng.choice(len(pool), FOCUS_ROWS, replace=False))
    variances = utility_variances(belief.utilities(pool.features[rows]), belief.weights)
    assert set(slates.ravel().tolist()) <= set(rows[np.argsort(-variances)[:64]].tolist())
    keys = slate_keys(slates, len(pool))
    assert slates.shape == (500, 2) and len(np.unique(keys)) == 500
    assert not np.isin(keys, asked).any() and np.all(slates[:, 0] != slates[:, 1])
    few = focused_slates(belief.utilities, pool.features, belief.weights, 2, 500, 10,
                         NONE_ASKED, np.random.default_rng(9))
    assert len(few) == 45  # every pair of the 10 least certain, no more
    again = focused_slates(belief.utilities, pool.features, belief.weights, 2, 500, 64,
                           asked, np.random.default_rng(9))
    np.testing.assert_array_equal(again, slates)
