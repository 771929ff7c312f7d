"""Acquisition functions against brute-force loops, and the reference's bugs."""

from __future__ import annotations

import math

import numpy as np
import pytest

import prefgym as pg
from prefgym import acquisition as acq


def brute_force_scores(log_probs: np.ndarray, weights: np.ndarray) -> tuple[list, list]:
    """Mutual information (bits) and removed volume with plain Python loops."""
    information, volume = [], []
    for c in range(log_probs.shape[0]):
        marginal = [
            sum(weights[m] * math.exp(log_probs[c, m, r]) for m in range(log_probs.shape[1]))
            for r in range(log_probs.shape[2])
        ]
        total = 0.0
        for m in range(log_probs.shape[1]):
            for r in range(log_probs.shape[2]):
                p = math.exp(log_probs[c, m, r])
                if p > 0:
                    total += weights[m] * p * math.log2(p / marginal[r])
        information.append(total)
        volume.append(1.0 - sum(q * q for q in marginal))
    return information, volume


@pytest.mark.parametrize("kind", [pg.Preference(2), pg.Preference(3), pg.WeakComparison(),
                                  pg.FullRanking(3)], ids=repr)
def test_scores_match_brute_force(kind, rng):
    utilities = 2.0 * rng.standard_normal((6, 5, kind.size))
    log_probs = kind.log_likelihoods(utilities, delta=0.7)
    weights = rng.random(5)
    weights /= weights.sum()
    information, volume = brute_force_scores(log_probs, weights)
    np.testing.assert_allclose(acq.mutual_information(log_probs, weights), information,
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(acq.volume_removal(log_probs, weights), volume, rtol=0, atol=1e-9)


def test_one_weight_vector_per_candidate_is_each_row_alone(rng):
    kind = pg.FullRanking(3)
    log_probs = kind.log_likelihoods(2.0 * rng.standard_normal((5, 7, 3)), delta=0.7)
    weights = rng.random((5, 7))
    weights /= weights.sum(axis=1, keepdims=True)
    for score in (acq.mutual_information, acq.predictive):
        rows = [score(log_probs[c:c + 1], weights[c])[0] for c in range(5)]
        np.testing.assert_array_equal(score(log_probs, weights), rows)
    information, _ = brute_force_scores(log_probs[:1], weights[0])
    np.testing.assert_allclose(acq.mutual_information(log_probs, weights)[0], information[0],
                               rtol=0, atol=1e-9)


def test_mutual_information_hand_case():
    # Two equally likely samples that answer a pair deterministically and oppositely:
    # the answer reveals the sample, exactly 1 bit. Two that agree: 0 bits.
    n = -np.inf
    log_probs = np.array([[[0.0, n], [n, 0.0]], [[0.0, n], [0.0, n]]])
    np.testing.assert_allclose(acq.mutual_information(log_probs, np.array([0.5, 0.5])), [1, 0])


def test_zero_probability_answers_give_no_nan():
    # The reference computes 0·log 0 = NaN; here impossible answers contribute nothing.
    log_probs = np.array([[[0.0, -np.inf, -np.inf], [np.log(0.5), np.log(0.5), -np.inf]]])
    weights = np.array([0.25, 0.75])
    information = acq.mutual_information(log_probs, weights)
    expected, volume = brute_force_scores(log_probs, weights)
    assert np.all(np.isfinite(information))
    np.testing.assert_allclose(information, expected, atol=1e-12)
    np.testing.assert_allclose(acq.volume_removal(log_probs, weights), volume, atol=1e-12)


def test_scores_are_stable_for_huge_utilities():
    kind = pg.Preference(2)
    utilities = np.array([[[1e4, -1e4], [-1e4, 1e4]], [[1e4, 1e4 - 1.0], [0.0, 0.0]]])
    weights = np.array([0.5, 0.5])
    log_probs = kind.log_likelihoods(utilities)
    information = acq.mutual_information(log_probs, weights)
    assert np.all(np.isfinite(information))
    assert information[0] == pytest.approx(1.0)  # the samples disagree with certainty


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("top", [1, 100])  # the fast path, and log space for all four
def test_volume_removal_of_a_certain_answer_is_zero_not_negative(precision, top):
    # δ = 1e8: every sample answers "about equal" with certainty, so no volume is removed;
    # the particle weights sum to 1 + 2⁻⁵², and 1 − p̄² came out −4.9e-15
    belief = pg.ParticleBelief(2, num_samples=300, delta=1e8, rng=0)
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((5, 2)))
    optimizer = pg.QueryOptimizer("volume_removal", query_type="weak", precision=precision,
                                  top_candidates=top)
    scores = optimizer.scores(belief, pool, [[0, 1], [1, 2], [2, 3], [3, 4]])
    np.testing.assert_array_equal(scores, 0.0)


def test_volume_removal_prefers_uncertain_queries():
    # The reference maximised Σ p̄², choosing the most predictable query; removed volume
    # must rank a 50/50 query above a 99/1 one.
    certain = np.log(np.array([[0.99, 0.01]]))
    uncertain = np.log(np.array([[0.5, 0.5]]))
    log_probs = np.stack([certain, uncertain])
    scores = acq.volume_removal(log_probs, np.array([1.0]))
    np.testing.assert_allclose(scores, [1 - 0.99**2 - 0.01**2, 0.5])
    assert np.argmax(scores) == 1


def plan_input(samples, log_density, pool, weights=None, size=2, batch_size=1, rng=None):
    """A planner's input for a linear belief with β = 1: utilities U = Φ·Wᵀ."""
    weights = np.full(len(samples), 1 / len(samples)) if weights is None else weights
    return acq.PlanInput(np.asarray(pool) @ np.asarray(samples).T, weights,
                         np.asarray(log_density, dtype=float), size, batch_size,
                         np.empty(0, dtype=np.int64), np.random.default_rng(rng))


def brute_force_ranking_gain(probs: np.ndarray, weights: np.ndarray,
                             orders: np.ndarray) -> list[float]:
    """Expected gain in ordered-right target pairs with plain loops: for each answer, the
    posterior chance that each pair's first is better, and the majority's accuracy."""
    gains = []
    num_samples, num_pairs = orders.shape
    for c in range(len(probs)):
        before = after = 0.0
        for t in range(num_pairs):
            first = sum(weights[m] * orders[m, t] for m in range(num_samples))
            before += max(first, 1.0 - first)
            for r in range(probs.shape[2]):
                answer = sum(weights[m] * probs[c, m, r] for m in range(num_samples))
                both = sum(weights[m] * probs[c, m, r] * orders[m, t]
                           for m in range(num_samples))
                after += answer * max(both / answer, 1.0 - both / answer) if answer else 0.0
        gains.append((after - before) / num_pairs)
    return gains


def test_ranking_error_reduction_hand_cases():
    # Two equally likely samples that order the one target pair oppositely.
    probs = np.array([[[1.0, 0.0], [0.0, 1.0]],   # the answer tells the samples apart
                      [[0.5, 0.5], [0.5, 0.5]],   # it tells nothing
                      [[0.8, 0.2], [0.2, 0.8]]])  # it leans: right with 0.8, not 0.5
    with np.errstate(divide="ignore"):
        log_probs = np.log(probs)
    scores = acq.ranking_error_reduction(log_probs, np.array([0.5, 0.5]),
                                         np.array([[1.0], [0.0]]))
    np.testing.assert_allclose(scores, [0.5, 0.0, 0.3], atol=1e-15)
    # Samples that agree on every target pair leave nothing to gain, whatever the answer.
    agreed = acq.ranking_error_reduction(log_probs, np.array([0.5, 0.5]),
                                         np.array([[1.0, 0.0], [1.0, 0.0]]))
    np.testing.assert_allclose(agreed, 0.0, atol=1e-15)


@pytest.mark.parametrize("kind", [pg.Preference(2), pg.WeakComparison(), pg.FullRanking(3)],
                         ids=repr)
def test_ranking_error_reduction_matches_brute_force(kind, rng):
    utilities = 1.5 * rng.standard_normal((5, 7, kind.size))
    log_probs = kind.log_likelihoods(utilities, delta=0.5)
    weights = rng.random(7)
    weights /= weights.sum()
    orders = (rng.random((7, 9)) < 0.5).astype(float)
    np.testing.assert_allclose(acq.ranking_error_reduction(log_probs, weights, orders),
                               brute_force_ranking_gain(np.exp(log_probs), weights, orders),
                               atol=1e-14)


def test_ranking_targets_are_shared_by_every_chunk(rng):
    pool_utilities = rng.standard_normal((100, 12))  # 4950 pairs: 1024 are drawn
    slates = pg.candidates.all_subsets(30, 2)  # 435 candidates
    weights = np.full(12, 1.0 / 12)
    whole = acq.block_scores("ranking_error_reduction", slates, pool_utilities, weights,
                             pg.Preference(2), 0.0, np.random.default_rng(3))
    chunked = acq.block_scores("ranking_error_reduction", slates, pool_utilities, weights,
                               pg.Preference(2), 0.0, np.random.default_rng(3),
                               chunk_elements=240)  # 10 candidates a chunk
    pairs = pg.candidates.random_subsets(100, 2, acq.RANKING_PAIRS, np.random.default_rng(3))
    block = acq.CandidateBlock(slates, pool_utilities, weights, pg.Preference(2), 0.0, rng)
    expected = acq.ranking_error_reduction(block.log_probs, weights,
                                           acq.pair_orders(pool_utilities, pairs))
    np.testing.assert_allclose(chunked, expected, atol=1e-15)
    np.testing.assert_allclose(whole, expected, atol=1e-15)
    other = pg.candidates.random_subsets(100, 2, acq.RANKING_PAIRS, np.random.default_rng(4))
    assert not np.allclose(acq.ranking_error_reduction(
        block.log_probs, weights, acq.pair_orders(pool_utilities, other)), expected)


def test_disagreement_hand_case():
    pool = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    samples = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    log_density = np.log(np.array([0.5, 1.0, 0.25]))
    slates, scores = acq.disagreement(plan_input(samples, log_density, pool), lam=0.01)
    # Best trajectories: sample 0 → 0, sample 1 → 2, sample 2 → 2 (0.8 > 0.6).
    # Pairs (0, 1) and (0, 2) both plan slate (0, 2); (1, 2) plan the same trajectory.
    # The diversity term is the RMS utility difference over the 3 trajectories:
    # u_0 = (1, 0, 0), u_1 = (0, 0, 1), u_2 = (0.6, 0, 0.8).
    a01 = 0.5 * 1.0 + 0.01 * np.sqrt((1 + 1) / 3)
    a02 = 0.5 * 0.25 + 0.01 * np.sqrt((0.4**2 + 0.8**2) / 3)
    np.testing.assert_array_equal(slates, [[0, 2]])
    np.testing.assert_allclose(scores, [max(a01, a02)])


def test_disagreement_of_utilities_far_from_unit_scale():
    # the hand case with every utility ×1e160: the Gram matrix overflowed (every score inf,
    # a RuntimeWarning); now the diversity term, which dominates there, is the same RMS ×1e160
    pool = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]) * 1e160
    samples = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    log_density = np.log(np.array([0.5, 1.0, 0.25]))
    slates, scores = acq.disagreement(plan_input(samples, log_density, pool), lam=0.01)
    np.testing.assert_array_equal(slates, [[0, 2]])
    np.testing.assert_allclose(scores, [0.01 * np.sqrt(2 / 3) * 1e160], rtol=1e-15)


def test_disagreement_distance_is_the_weight_distance_on_standardised_features(rng):
    # On many standardised, uncorrelated features the RMS utility difference is ‖w_a − w_b‖.
    pool = rng.standard_normal((200_000, 3))
    samples = pg.sample_unit_sphere(2, 3, rng)
    utilities = pool @ samples.T
    rms = np.sqrt(np.mean((utilities[:, 0] - utilities[:, 1]) ** 2))
    assert rms == pytest.approx(np.linalg.norm(samples[0] - samples[1]), rel=0.01)


def test_planners_copy_no_pool_utilities(rng):
    import tracemalloc

    pool = np.round(rng.standard_normal((20_000, 3)), 1)  # ties: the first best is kept
    samples = pg.sample_unit_sphere(200, 3, rng)
    plan = plan_input(samples, rng.standard_normal(200), pool, rng=0)
    expected = [planner(plan_input(samples, plan.log_density, pool, rng=0))
                for planner in (acq.disagreement, acq.regret, acq.thompson)]
    tracemalloc.start()
    found = [planner(plan) for planner in (acq.disagreement, acq.regret, acq.thompson)]
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 8 * 2**20  # the (20,000, 200) utilities, 31 MiB, were copied (and |U|)
    np.testing.assert_array_equal(plan.best, np.argmax(plan.pool_utilities, axis=0))
    for (slates, scores), (want_slates, want_scores) in zip(found, expected, strict=True):
        np.testing.assert_array_equal(slates, want_slates)
        np.testing.assert_array_equal(scores, want_scores)
    utilities = plan.pool_utilities.copy()
    utilities[[5000, 9000], 3] = np.nan  # np.argmax takes the first NaN, in a later chunk too
    best = acq.PlanInput(utilities, plan.weights, plan.log_density, 2, 1, plan.asked, rng).best
    np.testing.assert_array_equal(best, np.argmax(utilities, axis=0))
    assert best[3] == 5000


def test_regret_hand_case():
    pool = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    samples = np.array([[1.0, 0.0], [0.0, 1.0]])
    slates, scores = acq.regret(plan_input(samples, np.zeros(2), pool))
    # Each loses 1 by following the other's plan: (1 − 0) + (1 − 0).
    np.testing.assert_array_equal(slates, [[0, 1]])
    np.testing.assert_allclose(scores, [2.0])


def test_planners_never_repeat_a_trajectory(rng):
    pool = rng.standard_normal((40, 3))
    samples = pg.sample_unit_sphere(200, 3, rng)
    density = rng.standard_normal(200)
    for planner in (acq.disagreement, acq.regret):
        slates, scores = planner(plan_input(samples, density, pool))
        assert len(slates) > 0 and slates.shape[1] == 2
        assert np.all(slates[:, 0] != slates[:, 1])
        assert len({tuple(s) for s in slates.tolist()}) == len(slates)
    for size in (2, 3, 4):
        plan = plan_input(samples, density, pool, size=size, batch_size=5, rng=size)
        for _ in range(20):
            slate, mass = acq.thompson_slate(plan)
            assert len(set(slate.tolist())) == size
            assert 0.0 <= mass <= 1.0
        slates, masses = acq.thompson(plan)
        assert slates.shape == (5, size) and len({tuple(sorted(s)) for s in slates}) == 5


def test_thompson_fills_when_the_belief_is_certain(rng):
    pool = rng.standard_normal((10, 2))
    samples = np.tile([[1.0, 0.0]], (50, 1))  # every sample plans the same trajectory
    slate, mass = acq.thompson_slate(plan_input(samples, np.zeros(50), pool, size=3, rng=1))
    assert len(set(slate.tolist())) == 3
    assert np.argmax(pool[:, 0]) in slate
    assert mass == pytest.approx(1.0)


def test_registries_hold_every_acquisition_once():
    assert acq.ACQUISITIONS == ("mutual_information", "volume_removal", "random",
                                "ranking_error_reduction", "disagreement", "regret",
                                "thompson")
    assert set(acq.SCORES).isdisjoint(acq.PLANNERS)


def test_block_scores_names_a_bad_acquisition_or_margin():
    from prefgym.acquisition import block_scores

    utilities = np.random.default_rng(0).standard_normal((4, 5))
    arguments = (np.array([[0, 1]]), utilities, np.full(5, 0.2), pg.Preference(2), 1.0, None)
    for name in ("foo", "thompson"):  # a KeyError
        with pytest.raises(ValueError, match="^name: unknown value"):
            block_scores(name, *arguments)
    with pytest.raises(ValueError, match="^skip_within: "):  # accepted
        block_scores("mutual_information", *arguments, skip_within=-1.0)


def test_ranking_error_reduction_aims_at_the_pools_pairs_however_many_candidates():
    # with the candidates' rows only (under half the pool), the target pairs were drawn
    # among the candidates' trajectories: two candidates scored 0.0097, 0.2025 alone and
    # 0.0107, 0.1291 among 25
    rng = np.random.default_rng(0)
    pool = pg.TrajectorySet(rng.normal(size=(50, 3)))
    belief = pg.ParticleBelief(3, 200, rng=0)
    optimizer = pg.QueryOptimizer("ranking_error_reduction")
    few = np.array([[0, 1], [2, 3]])
    many = np.concatenate([few, pg.candidates.all_subsets(50, 2)[100:123]])
    np.testing.assert_allclose(optimizer.scores(belief, pool, few, 0),
                               optimizer.scores(belief, pool, many, 0)[:2], rtol=1e-12)
