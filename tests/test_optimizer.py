"""QueryOptimizer: candidates, masking, scoring, batches and bad arguments."""

from __future__ import annotations

import math

import numpy as np
import pytest

import prefgym as pg
from prefgym import acquisition as acq
from prefgym.candidates import all_subsets, first_distinct, in_keys, random_subsets, slate_keys


@pytest.fixture
def pool(rng):
    return pg.TrajectorySet(rng.standard_normal((12, 3)))


def test_all_subsets_are_every_sorted_k_subset():
    for size in (2, 3):
        subsets = all_subsets(7, size)
        assert subsets.shape == (math.comb(7, size), size)
        assert np.all(np.diff(subsets, axis=1) > 0)
        assert len(set(map(tuple, subsets.tolist()))) == len(subsets)


def test_random_subsets_are_distinct_and_valid(rng):
    subsets = random_subsets(30, 3, 200, rng)
    assert subsets.shape == (200, 3)
    assert np.all(np.diff(subsets, axis=1) > 0) and subsets.max() < 30
    assert len(np.unique(slate_keys(subsets, 30))) == 200
    assert len(random_subsets(5, 2, 100, rng)) == 10  # asks for more than exist: all of them


@pytest.mark.parametrize("pool_size, size, num", [(200, 2, 19_899), (100, 2, 3000),
                                                   (18, 16, 100), (20, 10, 1000),
                                                   (3163, 2, 5_000_703 - 2000)])
def test_random_subsets_near_the_total_or_with_k_near_n(pool_size, size, num, rng):
    # Independent draws here are mostly repeats (19,899 of 19,900 pairs took 13 s; all but
    # 2,000 of 5,000,703, more than can be listed with num_candidates=None, ran for hours):
    # most of the list is chosen from the list, and K near N draws K distinct members.
    subsets = random_subsets(pool_size, size, num, rng)
    assert subsets.shape == (num, size)
    assert np.all(np.diff(subsets, axis=1) > 0) and subsets.max() < pool_size
    assert np.all(np.diff(np.sort(slate_keys(subsets, pool_size))) > 0)  # distinct
    assert not np.array_equal(subsets, np.sort(subsets, axis=0))  # in random order
    counts = np.bincount(subsets.ravel(), minlength=pool_size)  # every member about as often
    assert counts.min() > 0.6 * counts.mean() and counts.max() < 1.4 * counts.mean()


def test_first_distinct_keeps_each_rows_first_valid_occurrence_in_draw_order():
    draws = np.array([[[3, 1], [1, 3], [2, 2], [0, 4], [4, 0], [1, 2]],
                      [[2, 2], [4, 0], [1, 3], [3, 1], [0, 4], [4, 3]]])
    ordered, keys, kept = first_distinct(draws, 5)
    np.testing.assert_array_equal(ordered[0], [[1, 3], [1, 3], [2, 2], [0, 4], [0, 4], [1, 2]])
    np.testing.assert_array_equal(keys[0], [8, 8, 12, 4, 4, 7])
    np.testing.assert_array_equal(kept, [[1, 0, 0, 1, 0, 1], [0, 1, 1, 0, 0, 1]])
    triples = np.array([[[2, 0, 1], [1, 2, 0], [0, 0, 1], [4, 3, 0]]])
    ordered, keys, kept = first_distinct(triples, 5)
    np.testing.assert_array_equal(keys[0], [7, 7, 1, 19])
    np.testing.assert_array_equal(kept[0], [1, 0, 0, 1])


def test_first_distinct_of_a_large_pool_of_triples_does_not_overflow():
    # keys reach N³ = 1.25·10¹⁷: de-duplicating must not multiply them further (int64);
    # the kept ones are np.unique's first occurrences
    rng = np.random.default_rng(3)
    draws = rng.integers(500_000, size=(1500, 3))
    draws = np.concatenate([draws, draws[rng.integers(1500, size=500)]])[None]
    _, keys, kept = first_distinct(draws, 500_000)
    _, first = np.unique(keys[0], return_index=True)
    expected = np.zeros(2000, dtype=bool)
    expected[first] = True
    np.testing.assert_array_equal(kept[0], expected)
    subsets = random_subsets(500_000, 3, 1000, rng)
    assert subsets.shape == (1000, 3) and np.all(np.diff(subsets, axis=1) > 0)
    assert len(np.unique(slate_keys(subsets, 500_000))) == 1000


def test_slate_keys_ignore_order():
    np.testing.assert_array_equal(slate_keys(np.array([[3, 1], [1, 3], [2, 0]]), 5),
                                  [8, 8, 2])


def test_in_keys_of_many_keys_needs_no_keys_by_table_temporary():
    import tracemalloc

    keys = np.arange(2_000_000, dtype=np.int64)  # all pairs of N = 2000 have as many keys
    table = np.arange(0, 128, 2, dtype=np.int64)  # 64 asked: the broadcast's size
    tracemalloc.start()
    found = in_keys(keys, table)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert np.flatnonzero(found).tolist() == table.tolist()
    assert peak < 40 * 2**20  # the (C, A) bools were 128 MiB
    np.testing.assert_array_equal(in_keys(keys[:100], table), np.isin(keys[:100], table))


def test_scores_equal_the_acquisition_on_the_full_block(pool, rng):
    belief = pg.ParticleBelief(3, 64, rng=rng)
    for kind in (pg.Preference(2), pg.WeakComparison(), pg.FullRanking(3)):
        for name, function in (("mutual_information", acq.mutual_information),
                               ("volume_removal", acq.volume_removal)):
            optimizer = pg.QueryOptimizer(name, query_type=kind, chunk_elements=500,
                                          precision="float64")
            slates = all_subsets(len(pool), kind.size)
            utilities = np.einsum("ckd,md->cmk", pool.features[slates], belief.samples)
            expected = function(kind.log_likelihoods(utilities, belief.delta), belief.weights)
            np.testing.assert_allclose(optimizer.scores(belief, pool, slates), expected,
                                       atol=1e-12)


def test_select_returns_the_best_candidates(pool, rng):
    belief = pg.ParticleBelief(3, 64, rng=rng)
    optimizer = pg.QueryOptimizer("mutual_information", batch_size=3)
    selection = optimizer.select(belief, pool, rng)
    every = optimizer.scores(belief, pool, all_subsets(12, 2))
    np.testing.assert_allclose(selection.scores, np.sort(every)[::-1][:3])
    assert selection.slates.shape == (3, 2) and len(selection.queries) == 3
    assert selection.num_candidates == math.comb(12, 2)
    for query, slate in zip(selection.queries, selection.slates, strict=True):
        assert query.slate == tuple(slate)
        np.testing.assert_array_equal(query.features, pool.features[slate])


def test_the_same_query_is_never_asked_twice(rng):
    # The reference re-asks its favourite pair again and again; here every pair of a
    # 10-trajectory pool is asked once, then the optimizer says none is left.
    pool = pg.TrajectorySet(rng.standard_normal((10, 3)))
    belief = pg.ParticleBelief(3, 100, rng=rng)
    user = pg.SoftmaxUser(rng.standard_normal(3))
    optimizer = pg.QueryOptimizer("mutual_information")
    asked = set()
    for _ in range(math.comb(10, 2)):
        query = optimizer.select(belief, pool, rng).queries[0]
        asked.add(tuple(sorted(query.slate)))
        belief.update(query, user.respond(query, rng))
    assert len(asked) == math.comb(10, 2)
    with pytest.raises(ValueError, match="batch_size"):
        optimizer.select(belief, pool, rng)


def test_exclude_overrides_history(pool, rng):
    belief = pg.ParticleBelief(3, 64, rng=rng)
    optimizer = pg.QueryOptimizer("mutual_information")
    first = optimizer.select(belief, pool, rng).slates[0]
    second = optimizer.select(belief, pool, rng, exclude=[first[::-1]]).slates[0]
    assert set(first) != set(second)


@pytest.mark.parametrize("acquisition", acq.ACQUISITIONS)
@pytest.mark.parametrize("batch_method", ["greedy", "medoids", "boundary_medoids",
                                          "successive_elimination", "dpp"])
def test_every_combination_gives_distinct_valid_batches(acquisition, batch_method, rng):
    pool = pg.TrajectorySet(rng.standard_normal((25, 3)))
    belief = pg.ParticleBelief(3, 80, rng=rng)
    user = pg.SoftmaxUser(rng.standard_normal(3))
    for _ in range(3):
        query = pg.Query.from_pool(pg.Preference(2), rng.choice(25, 2, replace=False), pool)
        belief.update(query, user.respond(query, rng))
    optimizer = pg.QueryOptimizer(acquisition, batch_method, batch_size=4, top_candidates=30)
    selection = optimizer.select(belief, pool, rng)
    assert selection.slates.shape == (4, 2)
    assert np.all(selection.slates[:, 0] != selection.slates[:, 1])
    assert len(np.unique(slate_keys(selection.slates, 25))) == 4
    asked = set(slate_keys(np.array([q.slate for q, _ in belief.history]), 25).tolist())
    assert not asked & set(slate_keys(selection.slates, 25).tolist())


def test_random_candidates_and_mcmc_belief(rng):
    pool = pg.TrajectorySet(rng.standard_normal((300, 4)))
    belief = pg.MCMCBelief(4, rng=rng)
    selection = pg.QueryOptimizer("mutual_information", num_candidates=50, query_type="ranking",
                                  query_size=3).select(belief, pool, rng)
    assert selection.num_candidates == 50
    assert isinstance(selection.queries[0].query_type, pg.FullRanking)


@pytest.mark.parametrize(
    "options, name",
    [
        ({"acquisition": "info_gain"}, "acquisition: unknown value 'info_gain'; expected one of "
                                       "mutual_information, volume_removal, random"),
        ({"batch_method": "kmeans"}, "batch_method: .*greedy, medoids"),
        ({"query_type": "pairwise"}, "query_type: .*preference, weak, ranking"),
        ({"batch_size": 0}, "batch_size"),
        ({"num_candidates": 0}, "num_candidates"),
        ({"acquisition": "disagreement", "query_type": "ranking", "query_size": 3},
         "acquisition"),
        ({"query_type": "ranking", "query_size": 9}, "^query_size: "),
        ({"query_size": 1}, "^query_size: "),  # named the query type's own "size"
    ],
)
def test_bad_arguments_name_themselves(options, name):
    with pytest.raises(ValueError, match=name):
        pg.QueryOptimizer(**options)


def test_bad_select_arguments(pool, rng):
    belief = pg.ParticleBelief(3, 32, rng=rng)
    with pytest.raises(ValueError, match="query_size"):
        pg.QueryOptimizer(query_size=20).select(belief, pool, rng)
    with pytest.raises(ValueError, match="batch_size"):
        pg.QueryOptimizer(batch_size=67).select(belief, pool, rng)
    with pytest.raises(ValueError, match="pool"):
        pg.QueryOptimizer().select(pg.ParticleBelief(2, 32), pool, rng)
    with pytest.raises(TypeError, match="belief"):
        pg.QueryOptimizer().select("belief", pool, rng)
    with pytest.raises(TypeError, match="pool"):
        pg.QueryOptimizer().select(belief, pool.features, rng)
    with pytest.raises(ValueError, match="num_candidates"):  # MI would search instead
        pg.QueryOptimizer("random", query_size=4).select(
            pg.ParticleBelief(3, 8), pg.TrajectorySet(np.ones((200, 3))), rng)
    with pytest.raises(TypeError, match="allow_fewer"):  # "no" allowed fewer
        pg.QueryOptimizer(batch_size=5).select(belief, pool, rng, allow_fewer="no")


@pytest.mark.parametrize(
    ("slates", "error", "message"),
    [([[0, 12]], ValueError, r"in 0\.\.11"),  # its key, 0·12 + 12, is the key of (1, 0)
     ([[0, -1]], ValueError, r"in 0\.\.11"),
     ([[0, 1], [0, 1, 2]], ValueError, r"shape \(C, 2\)"),
     ([[0.5, 1]], TypeError, "integer"),
     ([[0, 1, 2]], ValueError, r"shape \(C, 2\)"),
     ([0, 1], ValueError, r"shape \(C, 2\)"),
     ([[3, 3]], ValueError, "twice")],
)
def test_bad_slates_are_refused_by_scores_and_exclude(pool, rng, slates, error, message):
    belief = pg.ParticleBelief(3, 32, rng=rng)
    optimizer = pg.QueryOptimizer(batch_size=3)
    with pytest.raises(error, match="slates: .*" + message):
        optimizer.scores(belief, pool, slates)
    with pytest.raises(error, match="exclude: .*" + message):
        optimizer.select(belief, pool, rng, exclude=slates)
    with pytest.raises(TypeError, match="belief"):
        optimizer.scores("belief", pool, [[0, 1]])
    with pytest.raises(ValueError, match="pool"):
        optimizer.scores(pg.ParticleBelief(2, 8), pool, [[0, 1]])


def test_choose_checks_its_scores_and_slates(pool, rng):
    belief = pg.ParticleBelief(3, 16, rng=rng)
    optimizer = pg.QueryOptimizer()
    slates = [[0, 1], [2, 3], [4, 5]]
    assert optimizer.choose([1.0, 3.0, 2.0], slates, pool, belief).tolist() == [1]
    for scores, bad, error, message in (
            ([1.0, 0.0], slates, ValueError, r"scores: .*shape \(3,\), got shape \(2,\)"),
            ([1.0, np.nan, 0.0], slates, ValueError, "scores: contains NaN"),
            (["a", "b", "c"], slates, TypeError, "scores"),
            ([1.0, 0.0, 2.0], [[0, 1, 2], [2, 3, 4], [4, 5, 6]], ValueError, "slates"),
            ([1.0, 0.0, 2.0], [[0, 50], [2, 3], [4, 5]], ValueError, r"slates: .*0\.\.11"),
            ([1.0, 0.0, 2.0], [[0, 0], [2, 3], [4, 5]], ValueError, "slates: .*twice")):
        with pytest.raises(error, match=message):
            optimizer.choose(scores, bad, pool, belief)
    with pytest.raises(TypeError, match="exclude: expected slates"):
        optimizer.select(belief, pool, rng, exclude=3)
    with pytest.raises(TypeError, match="search: expected True or False"):
        pg.QueryOptimizer(search="False")
    with pytest.raises(TypeError, match="exclude_asked"):
        pg.QueryOptimizer(exclude_asked="no")


class _Tempered(pg.Preference):
    """A user's own query type: the fast path and the pool search do not know it."""

    def log_likelihoods(self, utilities, delta=1.0):
        return super().log_likelihoods(0.5 * np.asarray(utilities), delta)


def test_a_query_type_of_ones_own_is_scored_in_log_space_and_never_searched(rng):
    belief = pg.ParticleBelief(3, 16, rng=rng)
    with pytest.raises(ValueError, match="search: .*Tempered"):
        pg.QueryOptimizer(query_type=_Tempered(2), search=True)
    big = pg.TrajectorySet(rng.standard_normal((3200, 3)))  # too many pairs to list
    with pytest.raises(ValueError, match="num_candidates: .*too many to list"):
        pg.QueryOptimizer(query_type=_Tempered(2)).select(belief, big, rng)
    selection = pg.QueryOptimizer(query_type=_Tempered(2), num_candidates=50).select(
        belief, big, rng)
    assert isinstance(selection.queries[0].query_type, _Tempered)


def test_more_random_candidates_than_can_be_drawn_are_refused_up_front(rng):
    import tracemalloc

    from prefgym.envs.query_env import QuerySelectionEnv

    belief = pg.ParticleBelief(3, 16, rng=rng)
    big = pg.TrajectorySet(rng.standard_normal((3200, 3)))  # 5,118,400 pairs
    tracemalloc.start()
    with pytest.raises(ValueError, match=r"^num_candidates: 100,000,000 2-subsets of a pool "
                                         r"of 3200 are too many to draw .*5,000,000"):
        pg.QueryOptimizer(num_candidates=10**8).select(belief, big, rng)
    with pytest.raises(ValueError, match="^num_candidates: 5,118,400 2-subsets"):
        QuerySelectionEnv(big, num_candidates=5_118_400)  # a (C, K) draw of 78 MiB and more
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 8 * 2**20  # the draw of 5,118,400 pairs (more than 300 MiB) is not begun
    # as many as the pool has, or fewer than the bound, are drawn as before
    small = pg.TrajectorySet(rng.standard_normal((30, 3)))
    selection = pg.QueryOptimizer(num_candidates=10**8).select(belief, small, rng)
    assert selection.num_candidates == 435
    assert QuerySelectionEnv(small, num_candidates=10**8).action_space.n == 435


def test_a_belief_asked_on_another_pool_is_named_unless_exclude_is_given(rng):
    big = pg.TrajectorySet(rng.standard_normal((50, 3)))
    small = pg.TrajectorySet(rng.standard_normal((10, 3)))
    belief = pg.ParticleBelief(3, 32, rng=rng)
    belief.update(pg.Query.from_pool(pg.Preference(2), (40, 45), big), 0)
    with pytest.raises(ValueError, match=r"belief: the slates it was asked .*exclude=\[\]"):
        pg.QueryOptimizer().select(belief, small, rng)
    assert pg.QueryOptimizer().select(belief, small, rng, exclude=[]).slates.shape == (1, 2)


@pytest.mark.parametrize("count", [20, 400])
def test_few_candidates_of_a_large_pool_score_as_over_the_whole_pool(count):
    # Only the candidates' rows are evaluated when they touch under half of the pool; the
    # scores equal those computed from the whole pool's utilities (log space, exact).
    rng = np.random.default_rng(0)
    pool = pg.TrajectorySet(rng.standard_normal((5000, 4)))
    belief = pg.ParticleBelief(4, 150, rng=np.random.default_rng(1))
    slates = random_subsets(len(pool), 2, count, rng)
    optimizer = pg.QueryOptimizer(precision="float64")
    expected = acq.block_scores("mutual_information", slates, belief.utilities(pool.features),
                                belief.weights, optimizer.query_type, belief.delta, rng)
    np.testing.assert_allclose(optimizer.scores(belief, pool, slates), expected,
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_no_unasked_candidate_left_selects_none_in_either_precision(precision, rng):
    # float64 took the fast path for any number of candidates, and the midpoints of no
    # utilities raised numpy's "zero-size array to reduction operation maximum"
    pool = pg.TrajectorySet(rng.standard_normal((3, 3)))
    belief = pg.ParticleBelief(3, 50, rng=0)
    optimizer = pg.QueryOptimizer(precision=precision)
    selection = optimizer.select(belief, pool, 0, exclude=[[0, 1], [0, 2], [1, 2]],
                                 allow_fewer=True)
    assert selection.slates.shape == (0, 2) and selection.num_candidates == 0
    assert optimizer.scores(belief, pool, np.empty((0, 2), dtype=int)).shape == (0,)
