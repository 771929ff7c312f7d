"""Ranking metrics for any reward: mean utilities, Kendall's τ-b, Spearman's ρ, regret."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from prefgym import metrics
from prefgym.beliefs import ParticleBelief
from prefgym.metrics import (
    kendall_tau,
    kendall_taus,
    mean_utilities,
    normalized_regret,
    regrets,
    spearman_rho,
    spearman_rhos,
    utility_regret,
)
from prefgym.queries import Preference, Query
from prefgym.trajectories import TrajectorySet


def _scipy_taus(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.array([scipy.stats.kendalltau(a, b).statistic for a, b in zip(x, y, strict=True)])


def _scipy_rhos(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.array([scipy.stats.spearmanr(a, b).statistic for a, b in zip(x, y, strict=True)])


class _Wrapped:
    """A belief that is not a linear Belief: utilities and weights of a ParticleBelief."""

    def __init__(self, belief: ParticleBelief) -> None:
        self._belief = belief
        self.dim, self.num_samples, self.delta = belief.dim, belief.num_samples, belief.delta
        self.history = belief.history
        self.calls: list[tuple[int, ...]] = []

    weights = property(lambda self: self._belief.weights)
    effective_sample_size = property(lambda self: self._belief.effective_sample_size)
    num_answers = property(lambda self: self._belief.num_answers)

    def utilities(self, features: np.ndarray) -> np.ndarray:
        self.calls.append(features.shape)
        return self._belief.utilities(features)

    def log_density(self) -> np.ndarray:
        return self._belief.log_density()

    def update(self, query, answer) -> None:
        self._belief.update(query, answer)


@pytest.fixture
def belief() -> ParticleBelief:
    belief = ParticleBelief(3, 500, rng=1, learn_beta=True)
    rng = np.random.default_rng(2)
    for _ in range(5):
        belief.update(Query(Preference(2), rng.standard_normal((2, 3))), int(rng.integers(2)))
    return belief


# ------------------------------------------------------------------------- τ-b and ρ vs scipy


def test_tau_and_rho_equal_scipy_with_ties_on_stacked_rows() -> None:
    rng = np.random.default_rng(0)
    x = rng.integers(0, 4, (6, 40)).astype(float)  # many ties in both
    y = rng.integers(0, 3, (6, 40)).astype(float) + 0.1 * x
    y[0] = rng.standard_normal(40)  # no ties in one of them
    np.testing.assert_allclose(kendall_taus(x, y), _scipy_taus(x, y), rtol=0, atol=1e-12)
    np.testing.assert_allclose(spearman_rhos(x, y), _scipy_rhos(x, y), rtol=0, atol=1e-12)
    free = rng.standard_normal((3, 100))
    other = free + rng.standard_normal((3, 100))
    np.testing.assert_allclose(kendall_taus(free, other), _scipy_taus(free, other), atol=1e-12)
    np.testing.assert_allclose(spearman_rhos(free, other), _scipy_rhos(free, other), atol=1e-12)


def test_tau_hand_computed() -> None:
    # Pairs of (1, 2, 3, 3) vs (1, 3, 2, 4): concordant 4, discordant 1, one tie in x.
    tau = kendall_taus([[1.0, 2.0, 3.0, 3.0]], [[1.0, 3.0, 2.0, 4.0]])[0]
    assert tau == pytest.approx(3.0 / np.sqrt(5.0 * 6.0), abs=1e-15)
    assert kendall_taus([[1.0, 2.0, 3.0]], [[3.0, 2.0, 1.0]])[0] == -1.0
    assert np.isnan(kendall_taus([[1.0, 1.0, 1.0]], [[3.0, 2.0, 1.0]])[0])
    assert np.isnan(spearman_rhos([[1.0, 1.0, 1.0]], [[3.0, 2.0, 1.0]])[0])


def test_chunked_pairs_and_large_n_agree_with_scipy(monkeypatch) -> None:
    rng = np.random.default_rng(4)
    x = np.round(rng.standard_normal((2, 300)), 1)  # ties
    y = np.round(x + rng.standard_normal((2, 300)), 1)
    expected = _scipy_taus(x, y)
    monkeypatch.setattr(metrics, "_MAX_ELEMENTS", 1000)  # chunks of 3 rows of the pair grid
    np.testing.assert_allclose(kendall_taus(x, y), expected, rtol=0, atol=1e-12)
    monkeypatch.setattr(metrics, "KENDALL_PAIRS_MAX_N", 100)  # the scipy-per-row path
    np.testing.assert_allclose(kendall_taus(x, y), expected, rtol=0, atol=1e-12)
    monkeypatch.undo()
    big = np.round(rng.standard_normal((1, 2500)), 2)
    other = np.round(big + rng.standard_normal((1, 2500)), 2)
    np.testing.assert_allclose(kendall_taus(big, other), _scipy_taus(big, other), atol=1e-12)
    np.testing.assert_allclose(spearman_rhos(big, other), _scipy_rhos(big, other), atol=1e-12)


def test_ranking_argument_errors() -> None:
    with pytest.raises(ValueError, match="truths: expected the shape"):
        kendall_taus(np.ones((2, 5)), np.ones((2, 4)))
    with pytest.raises(ValueError, match="estimates: expected at least N = 2"):
        spearman_rhos(np.ones((2, 1)), np.ones((2, 1)))
    with pytest.raises(ValueError, match="estimates: contains NaN"):
        kendall_taus([[1.0, np.nan]], [[1.0, 2.0]])


@pytest.mark.parametrize("measure", [metrics.answer_accuracy, metrics.answer_log_likelihood])
def test_held_out_answer_measures_check_their_queries(measure) -> None:
    pool = TrajectorySet(np.random.default_rng(0).standard_normal((6, 3)))
    query = Query.from_pool(Preference(2), (0, 1), pool)
    with pytest.raises(ValueError, match="queries: features have d = 3, the belief d = 4"):
        measure(ParticleBelief(4, 10, rng=0), [query], [0])
    with pytest.raises(TypeError, match="queries: expected prefgym Query objects"):
        measure(ParticleBelief(3, 10, rng=0), [(0, 1)], [0])


@pytest.mark.parametrize("measure", [metrics.answer_accuracy, metrics.answer_log_likelihood])
@pytest.mark.parametrize("queries, error, message", [
    ([], ValueError, "^queries: expected at least one held-out query"),
    (np.empty(0), ValueError, "^queries: expected at least one held-out query"),
    (np.ones((2, 3)), TypeError, "^queries: expected prefgym Query objects, got ndarray")])
def test_held_out_answer_measures_name_bad_queries_before_counting_answers(
        measure, queries, error, message) -> None:
    # these were "answers: expected one answer per query (0)" (or (2)), for one answer
    with pytest.raises(error, match=message):
        measure(ParticleBelief(3, 10, rng=0), queries, [0])


@pytest.mark.parametrize("measure", [metrics.answer_accuracy, metrics.answer_log_likelihood])
@pytest.mark.parametrize("name, bad", [("queries", None), ("queries", 3), ("answers", None),
                                       ("answers", 0), ("answers", {0: 0})])
def test_held_out_answer_measures_name_a_non_sequence(measure, name, bad) -> None:
    # len() of None was "object of type 'NoneType' has no len()"; a dict a KeyError
    pool = TrajectorySet(np.random.default_rng(0).standard_normal((6, 3)))
    arguments = {"queries": [Query.from_pool(Preference(2), (0, 1), pool)], "answers": [0]}
    arguments[name] = bad
    with pytest.raises(TypeError, match=f"^{name}: expected a sequence"):
        measure(ParticleBelief(3, 10, rng=0), **arguments)
    arguments[name] = (np.array([0]) if name == "answers"
                       else (Query.from_pool(Preference(2), (0, 1), pool),))
    measure(ParticleBelief(3, 10, rng=0), **arguments)  # an array, a tuple: as before


# ------------------------------------------------------------------------- mean utilities


def test_mean_utilities_closed_form_equals_the_generic_path(belief, monkeypatch) -> None:
    features = np.random.default_rng(5).standard_normal((50, 3))
    direct = belief.utilities(features) @ belief.weights
    np.testing.assert_allclose(mean_utilities(belief, features), direct, rtol=1e-12,
                               atol=1e-12)
    wrapped = _Wrapped(belief)
    np.testing.assert_allclose(mean_utilities(wrapped, features), direct, rtol=1e-12,
                               atol=1e-12)
    assert wrapped.calls == [(50, 3)]
    monkeypatch.setattr(metrics, "_MAX_ELEMENTS", 500 * 8)  # 8 rows of M = 500 at a time
    wrapped.calls.clear()
    np.testing.assert_allclose(mean_utilities(wrapped, features), direct, rtol=1e-12,
                               atol=1e-12)
    assert wrapped.calls == [(8, 3)] * 6 + [(2, 3)]
    with pytest.raises(ValueError, match="features: expected d = 3"):
        mean_utilities(belief, np.ones((4, 2)))
    with pytest.raises(TypeError, match="belief"):
        mean_utilities(np.ones(3), features)


def test_tau_rho_of_a_belief_use_its_mean_utilities(belief) -> None:
    pool = TrajectorySet(np.random.default_rng(6).standard_normal((40, 3)))
    truth = np.sin(pool.features[:, 0]) + pool.features[:, 1] ** 2
    means = mean_utilities(belief, pool.features)
    assert kendall_tau(belief, pool, truth) == pytest.approx(
        scipy.stats.kendalltau(means, truth).statistic, abs=1e-12)
    assert spearman_rho(belief, pool, truth) == pytest.approx(
        scipy.stats.spearmanr(means, truth).statistic, abs=1e-12)
    with pytest.raises(ValueError, match=r"true_rewards: expected shape \(40,\)"):
        kendall_tau(belief, pool, truth[:-1])
    # a pool of another d was named "features", an argument none of them has
    for measure in (kendall_tau, spearman_rho, utility_regret):
        with pytest.raises(ValueError, match="^pool: features have d = 2, the belief d = 3$"):
            measure(belief, TrajectorySet(np.ones((40, 2))), truth)
    with pytest.raises(ValueError, match="true_rewards: contains NaN"):
        spearman_rho(belief, pool, np.full(40, np.inf))
    with pytest.raises(ValueError, match="pool: expected at least 2"):
        kendall_tau(belief, TrajectorySet(np.ones((1, 3))), [1.0])
    with pytest.raises(TypeError, match="pool"):
        utility_regret(belief, pool.features, truth)


# ------------------------------------------------------------------------- regret


def test_utility_regret_hand_computed(belief) -> None:
    # The belief's mean utility is m·φ with m = (π·β) @ samples; a pool along m, its
    # negation and a zero row: the belief ranks row 0 best.
    m = (belief.weights * belief.betas) @ belief.samples
    pool = TrajectorySet(np.stack([m, -m, np.zeros(3)]))
    assert int(np.argmax(mean_utilities(belief, pool.features))) == 0
    assert utility_regret(belief, pool, [2.0, 10.0, 0.0]) == pytest.approx(0.8)  # (10−2)/10
    assert utility_regret(belief, pool, [7.0, 1.0, 3.0]) == 0.0
    assert utility_regret(belief, pool, [4.0, 4.0, 4.0]) == 0.0
    np.testing.assert_allclose(regrets([[1.0, 3.0, 2.0], [0.0, 0.0, 1.0]],
                                       [[5.0, 1.0, 3.0], [2.0, 2.0, 2.0]]), [1.0, 0.0])


def test_normalized_regret_unchanged() -> None:
    rng = np.random.default_rng(8)
    pool = TrajectorySet(rng.standard_normal((30, 4)))
    for _ in range(5):
        estimate, truth = rng.standard_normal(4), rng.standard_normal(4)
        e, t = estimate / np.linalg.norm(estimate), truth / np.linalg.norm(truth)
        rewards = pool.features @ t
        expected = (rewards.max() - rewards[np.argmax(pool.features @ e)]) / np.ptp(rewards)
        assert normalized_regret(estimate, truth, pool) == expected
    assert normalized_regret([1, 0], [0, 1], TrajectorySet(np.ones((3, 2)))) == 0.0
    assert normalized_regret([1, 0], [-1, 0], TrajectorySet([[0.0, 0.0], [1.0, 0.0]])) == 1.0


@pytest.mark.parametrize("num", [2, 30, 256, 400])
def test_true_rankings_give_kendall_taus_exactly(num):
    from prefgym.metrics import TrueRankings

    rng = np.random.default_rng(num)
    truths = np.round(rng.normal(size=(3, num)), 1)  # ties on both sides
    rankings = TrueRankings(truths)
    for _ in range(3):
        estimates = np.round(truths + rng.normal(size=truths.shape), 1)
        expected = [scipy.stats.kendalltau(x, y).statistic
                    for x, y in zip(estimates, truths, strict=True)]
        np.testing.assert_allclose(rankings.kendall_taus(estimates), expected, atol=1e-12)
        np.testing.assert_array_equal(rankings.kendall_taus(estimates[[2, 0]], np.array([2, 0])),
                                      rankings.kendall_taus(estimates)[[2, 0]])
    fresh = np.round(rng.normal(size=(1, num)), 1)
    rankings.reset(np.array([1]), fresh)
    estimate = fresh + rng.normal(size=fresh.shape)
    assert rankings.kendall_taus(estimate, np.array([1]))[0] == kendall_taus(estimate, fresh)[0]
    with pytest.raises(ValueError, match="truths"):
        TrueRankings([[1.0]])


def test_answer_log_likelihood_stays_finite_where_the_probability_underflows():
    # the log of the predictive probability was −inf (a divide-by-zero warning) at |u| ~ 1000
    from prefgym import Preference, Query

    belief = ParticleBelief(2, 200, beta=100.0, rng=0,
                            log_prior=lambda s: np.where(s[:, 0] > 0.5, 0.0, -np.inf))
    query = Query(Preference(2), [[10.0, 0.0], [-10.0, 0.0]])
    utilities = belief.utilities(query.features)  # (K, M)
    with np.errstate(divide="ignore"):
        terms = np.log(belief.weights) - np.logaddexp(0.0, utilities[0] - utilities[1])
    value = metrics.answer_log_likelihood(belief, [query], [1])
    assert np.isfinite(value) and value < -500
    assert value == pytest.approx(np.logaddexp.reduce(terms))
