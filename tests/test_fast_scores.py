"""The exponentiated-utility fast path against the log-space scores it replaces."""

from __future__ import annotations

import numpy as np
import pytest

import prefgym as pg
from prefgym import acquisition as acq
from prefgym import fast_scores
from prefgym.candidates import all_subsets

KINDS = (pg.Preference(2), pg.Preference(3), pg.WeakComparison(), pg.FullRanking(3))
LOG_SPACE = {"mutual_information": acq.mutual_information,
             "volume_removal": acq.volume_removal}


def _utilities(rng, pool_size, num_samples, spread):
    """Utilities of a linear belief with β up to 10 over a heavy-tailed pool: (N, M)."""
    features = rng.standard_t(4, (pool_size, 3))
    weights = rng.standard_normal((num_samples, 3))
    weights /= np.linalg.norm(weights, axis=1, keepdims=True)
    betas = np.exp(rng.uniform(np.log(0.1), np.log(10.0), num_samples))
    utilities = features @ (weights * betas[:, None]).T
    return utilities * spread / np.ptp(utilities, axis=0).max()  # widest sample spans `spread`


def _reference(name, kind, utilities, weights, slates, delta):
    log_probs = kind.log_likelihoods(utilities[slates].transpose(0, 2, 1), delta)
    return LOG_SPACE[name](log_probs, weights)


@pytest.mark.parametrize("kind", KINDS, ids=repr)
@pytest.mark.parametrize("name", LOG_SPACE)
@pytest.mark.parametrize("spread", [1.0, 30.0, 79.0, 690.0])
def test_fast_scores_match_the_log_space_scores(kind, name, spread, rng):
    utilities = _utilities(rng, 14, 40, spread)
    weights = rng.dirichlet(np.ones(40))
    slates = all_subsets(14, kind.size)
    delta = 0.7
    expected = _reference(name, kind, utilities, weights, slates, delta)
    exact = fast_scores.exp_utilities(utilities, weights, np.float64)
    np.testing.assert_allclose(fast_scores.scores(name, kind, exact, slates, delta), expected,
                               rtol=0, atol=1e-12)
    single = fast_scores.exp_utilities(utilities, weights, np.float32)
    if spread > 80:  # beyond float32's range: refused (see the next test)
        assert single is None
        return
    bound = fast_scores.float32_error_bound(single.half_range + fast_scores.reach(kind, delta),
                                            kind.size, kind.num_responses)
    error = np.abs(fast_scores.scores(name, kind, single, slates, delta) - expected).max()
    assert error <= bound
    assert bound < 1e-3  # a bound that says something even at the widest range


@pytest.mark.parametrize("delta", [1e-9, 1e-7, 0.7, 20.0])
@pytest.mark.parametrize("spread", [2.0, 30.0])
def test_weak_comparisons_keep_the_bound_for_any_margin(delta, spread, rng):
    # P(equal) = (e^{2δ} − 1)·P0·P1, not 1 − P0 − P1: that difference lost 45× the bound
    # to cancellation at δ = 1e-9 (P(equal) ≈ 2δ, weighed by log(e^{2δ} − 1) ≈ −20).
    kind = pg.WeakComparison()
    utilities = _utilities(rng, 12, 20, spread)
    weights = rng.dirichlet(np.ones(20))
    slates = all_subsets(12, 2)
    single = fast_scores.exp_utilities(utilities, weights, np.float32,
                                       reach=fast_scores.reach(kind, delta))
    bound = fast_scores.float32_error_bound(single.half_range + delta, 2, kind.num_responses)
    for name in LOG_SPACE:
        expected = _reference(name, kind, utilities, weights, slates, delta)
        error = np.abs(fast_scores.scores(name, kind, single, slates, delta) - expected).max()
        assert error <= bound, (name, error, bound)


def test_rankings_of_six_keep_the_bound(rng):
    kind = pg.FullRanking(6)  # 720 answers: the entropy weighs each log-probability's error
    utilities = _utilities(rng, 8, 64, 0.02)
    weights = rng.dirichlet(np.ones(64))
    slates = all_subsets(8, 6)
    single = fast_scores.exp_utilities(utilities, weights, np.float32)
    bound = fast_scores.float32_error_bound(single.half_range, 6, kind.num_responses)
    expected = _reference("mutual_information", kind, utilities, weights, slates, 0.7)
    error = np.abs(fast_scores.scores("mutual_information", kind, single, slates, 0.7)
                   - expected).max()
    assert error <= bound


@pytest.mark.parametrize("kind", KINDS, ids=repr)
def test_many_equally_weighted_samples_keep_the_bound(kind):
    # M = 1,000 (the particle and MCMC beliefs' default) of equal weight over a near-tie pool:
    # float32 sums of every sample's entropy (BLAS adds them in float32) lost 2.6× the bound
    utilities = _utilities(np.random.default_rng(3), 7, 1000, 0.05)
    weights = np.full(1000, 1 / 1000)
    slates = all_subsets(7, kind.size)
    single = fast_scores.exp_utilities(utilities, weights, np.float32,
                                       reach=fast_scores.reach(kind, 1e-3))
    bound = fast_scores.float32_error_bound(single.half_range + fast_scores.reach(kind, 1e-3),
                                            kind.size, kind.num_responses)
    for name in LOG_SPACE:
        expected = _reference(name, kind, utilities, weights, slates, 1e-3)
        error = np.abs(fast_scores.scores(name, kind, single, slates, 1e-3) - expected).max()
        assert error <= bound, (name, error / bound)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_weak_comparisons_with_a_wide_margin_fall_back_instead_of_overflowing(precision):
    # e^δ·E overflows once u + δ passes the exponent range: such pools go to log space.
    pool = pg.TrajectorySet(np.random.default_rng(0).uniform(-1, 1, size=(40, 3)))
    slates = all_subsets(40, 2)
    for delta in (55.0, 80.0, 500.0):
        belief = pg.ParticleBelief(3, 50, beta=30.0, delta=delta, rng=1)
        optimizer = pg.QueryOptimizer(query_type="weak", precision=precision, top_candidates=10)
        utilities = belief.utilities(pool.features)
        expected = _reference("mutual_information", pg.WeakComparison(), utilities,
                              belief.weights, slates, delta)
        scores = optimizer.scores(belief, pool, slates)
        assert np.isfinite(scores).all()
        np.testing.assert_allclose(scores, expected, rtol=0, atol=1e-9)
        assert optimizer.select(belief, pool, rng=0).scores[0] == pytest.approx(expected.max())


def test_utilities_beyond_the_exponent_range_are_refused_by_the_fast_path(rng):
    utilities = _utilities(rng, 10, 8, 81.0)
    weights = np.full(8, 1 / 8)
    assert fast_scores.exp_utilities(utilities, weights, np.float32) is None
    assert fast_scores.exp_utilities(utilities, weights, np.float64) is not None
    assert fast_scores.exp_utilities(utilities * 9, weights, np.float64) is None


def test_the_optimizer_falls_back_to_log_space_beyond_float64(rng):
    # Utilities spanning ~3000 per sample: neither float has the range, log space still works.
    pool = pg.TrajectorySet(300 * rng.standard_normal((9, 3)))
    belief = pg.ParticleBelief(3, 30, beta=10.0, rng=rng)
    slates = all_subsets(9, 2)
    utilities = belief.utilities(pool.features)
    assert fast_scores.exp_utilities(utilities, belief.weights, np.float64) is None
    expected = _reference("mutual_information", pg.Preference(2), utilities, belief.weights,
                          slates, belief.delta)
    scores = pg.QueryOptimizer().scores(belief, pool, slates)
    np.testing.assert_allclose(scores, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS, ids=repr)
def test_float32_selection_is_the_float64_selection_with_exact_scores(kind):
    # Top candidates are re-scored exactly, so float32 picks the same batch as float64
    # (unless two candidates tie within the bound) and reports exact scores.
    for seed in range(12):
        rng = np.random.default_rng(seed)
        pool = pg.TrajectorySet(rng.standard_normal((40, 4)))
        belief = pg.ParticleBelief(4, 50, rng=rng)
        user = pg.SoftmaxUser(rng.standard_normal(4))
        for _ in range(seed):
            query = pg.Query.from_pool(kind, rng.choice(40, kind.size, replace=False), pool)
            belief.update(query, user.respond(query, rng))
        chosen = {}
        for precision in ("float32", "float64"):
            optimizer = pg.QueryOptimizer(query_type=kind, batch_size=3, top_candidates=20,
                                          precision=precision)
            chosen[precision] = optimizer.select(belief, pool, rng=0)
        np.testing.assert_array_equal(chosen["float32"].slates, chosen["float64"].slates)
        np.testing.assert_allclose(chosen["float32"].scores, chosen["float64"].scores,
                                   rtol=0, atol=1e-12)


def test_a_collapsed_belief_reports_exact_scores():
    # one sample: every MI is exactly 0 and float32 gives noise of ~1e-7; candidates beyond
    # the re-scored B came out above them and were chosen, with their noise as the score
    pool = pg.TrajectorySet(np.random.default_rng(5).normal(size=(1500, 4)))
    belief = pg.ParticleBelief(4, 1, rng=0)
    optimizer = pg.QueryOptimizer(batch_size=3)
    chosen = optimizer.select(belief, pool, rng=0)
    exact = acq.block_scores("mutual_information", chosen.slates,
                             belief.utilities(pool.features), belief.weights, pg.Preference(2),
                             belief.delta, None)
    np.testing.assert_array_equal(chosen.scores, exact)
    assert np.all(np.abs(chosen.scores) < 1e-12)  # not the ~1e-7 float32 noise


def test_precision_is_checked():
    with pytest.raises(ValueError, match="precision"):
        pg.QueryOptimizer(precision="half")
