"""End-to-end data efficiency on synthetic pools (the issue's acceptance figure)."""

from __future__ import annotations

import numpy as np
import pytest

import prefgym as pg
from prefgym.bench import efficiency
from prefgym.benchmark import CompareConfig, compare


def test_mutual_information_learns_and_beats_random():
    # N = 200, d = 4, β = 1 softmax person, w* uniform on the sphere, 20 seeds, 30 pairs.
    records = {r["acquisition"]: r for r in efficiency(("mutual_information", "random"),
                                                        seeds=20, num_queries=30, workers=2)}
    information = records["mutual_information"]["alignment@30"]
    assert information >= 0.90
    assert information >= records["random"]["alignment@30"] + 0.05
    assert records["mutual_information"]["ci95@30"] < 0.05


def test_every_policy_meets_the_same_people_and_pools():
    config = CompareConfig(envs=("prefgym/Synthetic-v0",), policies=("mutual_information",
                           "random"), seeds=3, budget=2, num_candidates=None,
                           env_options={"resample_pool": True, "pool_size": 30})
    episodes = compare(config, progress=False)
    first = {(e["policy"], e["seed"]): e["alignment"][0] for e in episodes}
    for seed in range(3):  # before any query: the same person, pool and prior particles
        assert first["mutual_information", seed] == first["random", seed]
    assert len({first["random", seed] for seed in range(3)}) == 3


def test_simulate_records_a_full_curve(rng):
    pool = pg.TrajectorySet(rng.standard_normal((50, 3)))
    user = pg.NoisyTeacher(rng.standard_normal(3), skip_below=-0.5)
    belief = pg.ParticleBelief(3, 100, rng=rng)
    curve = pg.simulate(pool, user, pg.QueryOptimizer("random", batch_size=4), belief, 10, rng)
    assert curve.alignment.shape == (11,) and curve.mean_cosine.shape == (11,)
    assert curve.seconds.shape == (10,) and len(curve.queries) == len(curve.answers) == 10
    answered = sum(a is not None for a in curve.answers)
    assert belief.num_answers == answered
    assert curve.alignment[-1] == pytest.approx(pg.alignment(belief, user.weights))
    assert curve.mean_cosine[-1] == pytest.approx(pg.mean_cosine(belief, user.weights))


def test_simulate_asks_a_last_batch_that_only_fewer_slates_fill(rng):
    # 3 pairs, batches of 2, 3 queries: the last batch needs 1 of the 1 left (it raised)
    pool = pg.TrajectorySet(rng.standard_normal((3, 2)))
    user = pg.SoftmaxUser([1.0, 0.0])
    optimizer = pg.QueryOptimizer("random", batch_size=2)
    curve = pg.simulate(pool, user, optimizer, pg.ParticleBelief(2, 20, rng=rng), 3, rng)
    assert sorted(q.slate for q in curve.queries) == [(0, 1), (0, 2), (1, 2)]
    with pytest.raises(ValueError, match="^num_queries: the pool has only 3 distinct"):
        pg.simulate(pool, user, pg.QueryOptimizer("random", batch_size=4),
                    pg.ParticleBelief(2, 20, rng=rng), 5, rng)


def test_simulate_refuses_more_queries_than_the_pool_has_before_asking_any(rng):
    # it asked all 3 pairs, updating the belief three times, and then raised
    pool = pg.TrajectorySet(rng.standard_normal((3, 2)))
    belief = pg.ParticleBelief(2, 20, rng=rng)
    samples = belief.samples.copy()
    with pytest.raises(ValueError, match="^num_queries: the pool has only 3 distinct queries "
                                         "to ask, not 4$"):
        pg.simulate(pool, pg.SoftmaxUser([1.0, 0.0]), pg.QueryOptimizer(), belief, 4, rng)
    assert belief.num_answers == 0 and belief.history == []
    np.testing.assert_array_equal(belief.samples, samples)


def test_simulate_rejects_mismatched_pieces(rng):
    pool = pg.TrajectorySet(rng.standard_normal((20, 3)))
    belief = pg.ParticleBelief(3, 50, rng=rng)
    with pytest.raises(ValueError, match="pool: feature dimension 3"):
        pg.simulate(pool, pg.SoftmaxUser([1.0, 0.0]), pg.QueryOptimizer(), belief, 5, rng)
    with pytest.raises(TypeError, match="optimizer"):
        pg.simulate(pool, pg.SoftmaxUser([1.0, 0.0, 0.0]), "mi", belief, 5, rng)
    assert belief.num_answers == 0


class _Rewarded:
    """A person of one's own: answers the first trajectory, rewards by ``reward``."""

    def __init__(self, reward):
        self.reward = reward

    def respond(self, query, rng):
        return 0


def test_the_loop_checks_its_parts_and_asks_no_slate_of_a_bad_list():
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((10, 3)))
    person = pg.SoftmaxUser(np.ones(3))
    parts = (pool, person, pg.ParticleBelief(3, 16, rng=0), pg.Preference(2), pg.Streams.spawn(0))
    loop = pg.LearningLoop(*parts)
    with pytest.raises(ValueError, match="twice"):
        loop.ask([[0, 1], [2, 2]])  # (0, 1) was asked and answered before the refusal
    assert loop.asked_slates == [] and not loop.belief.history
    for place, bad, error, name in ((0, pool.features, TypeError, "pool"),
                                    (2, None, TypeError, "belief"),
                                    (4, 0, TypeError, "streams"),
                                    (2, pg.ParticleBelief(4, 8), ValueError, "belief: .*d = 4"),
                                    # a reward of another length broke the first measurement
                                    (1, _Rewarded(lambda f: f[:5, 0]), ValueError,
                                     "user: reward.* 10 finite numbers, got shape .5,."),
                                    (1, _Rewarded(lambda f: f[:, 0] * np.nan), ValueError,
                                     "user: .* with NaN")):
        wrong = list(parts)
        wrong[place] = bad
        with pytest.raises(error, match=f"^{name}"):
            pg.LearningLoop(*wrong)


def test_the_loop_refuses_a_query_larger_than_the_pool_before_asking():
    # it was taken, and the first ask failed: "slate: indices must lie in 0..2"
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((3, 3)))
    with pytest.raises(ValueError, match=r"^query_type: K = 4 is larger than the pool \(N = 3\)"):
        pg.LearningLoop(pool, pg.SoftmaxUser(np.ones(3)), pg.ParticleBelief(3, 16, rng=0),
                        pg.FullRanking(4), pg.Streams.spawn(0))


@pytest.mark.parametrize("count, error", [(-1, ValueError), (0, ValueError), (True, TypeError),
                                          (2.0, TypeError)])
def test_held_out_questions_name_a_count_that_is_not_positive(count, error):
    # -1 and 0 drew no question (accuracy NaN), True one
    from prefgym.loop import HeldOut

    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((10, 3)))
    with pytest.raises(error, match=r"^count: expected an integer"):
        HeldOut.draw(pool, pg.SoftmaxUser(np.ones(3)), pg.Preference(2),
                     np.random.default_rng(0), count)


def test_streams_spawn_names_a_seed_that_is_not_an_int_seed():
    # True was seed 1 and [] no seed (fresh entropy), silently; -1 and 1.5 were numpy's
    # "expected non-negative integer" and "SeedSequence expects int", naming nothing
    for bad, error in ((True, TypeError), ([], TypeError), (1.5, TypeError), ("x", TypeError),
                       (-1, ValueError)):
        with pytest.raises(error, match=r"^seed: expected an int ≥ 0 or None"):
            pg.Streams.spawn(bad)
    same = pg.Streams.spawn(np.int64(3)).person.random(), pg.Streams.spawn(3).person.random()
    assert same[0] == same[1]


def test_the_loop_asks_slates_from_any_iterable_and_names_slates_that_are_none():
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((10, 3)))
    loop = pg.LearningLoop(pool, pg.SoftmaxUser(np.ones(3)), pg.ParticleBelief(3, 16, rng=0),
                           pg.Preference(2), pg.Streams.spawn(0))
    # a generator was consumed by the checks, then "zip() argument 2 is longer than argument 1"
    records = loop.ask(slate for slate in [(0, 1), (2, 3)])
    assert [record.slate for record in records] == [(0, 1), (2, 3)]
    for bad in (5, None, "01"):  # "'int' object is not iterable", naming nothing
        with pytest.raises(TypeError, match=r"^slates: expected a sequence of slates"):
            loop.ask(bad)
    for bad in ((4, 5), np.array([4, 5])):  # one slate: "slate: expected 2 ..., got 4"
        with pytest.raises(ValueError, match=r"^slates: .*got one slate \(4, 5\)"):
            loop.ask(bad)
    assert loop.asked_slates == [(0, 1), (2, 3)]


def test_the_loop_names_a_ranking_flag_that_is_not_a_bool():
    # "no" was read as true: the person's reward was measured after every answer
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((10, 3)))
    with pytest.raises(TypeError, match=r"^ranking: expected True or False, got str"):
        pg.LearningLoop(pool, pg.SoftmaxUser(np.ones(3)), pg.ParticleBelief(3, 16, rng=0),
                        pg.Preference(2), pg.Streams.spawn(0), ranking="no")
