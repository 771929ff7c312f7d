"""The utilities contract: a toy belief over non-linear rewards plugs in with no change
downstream (optimizer, every acquisition and batch method, the loop core, the env's
candidate statistics, held-out metrics)."""

from __future__ import annotations

import numpy as np
import pytest

import prefgym as pg
from prefgym import acquisition as acq
from prefgym.batch import BATCH_METHODS
from prefgym.beliefs import UtilityBelief, predictive_probabilities
from prefgym.envs.observation import member_statistics


class QuadraticEnsemble:
    """M random quadratic rewards u_m(φ) = a_m·φ + c_m·φ², reweighted by each answer's
    likelihood: nothing about it is linear in φ, and it has no weight vectors."""

    def __init__(self, dim: int, num_samples: int = 300, delta: float = 1.0, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.dim, self.num_samples, self.delta = dim, num_samples, delta
        self._linear = rng.standard_normal((num_samples, dim))
        self._square = rng.standard_normal((num_samples, dim))
        self._log_weights = np.zeros(num_samples)
        self.history: list = []

    @property
    def weights(self) -> np.ndarray:
        weights = np.exp(self._log_weights - self._log_weights.max())
        return weights / weights.sum()

    @property
    def effective_sample_size(self) -> float:
        return float(1.0 / np.sum(self.weights**2))

    @property
    def num_answers(self) -> int:
        return len(self.history)

    def utilities(self, features: np.ndarray) -> np.ndarray:
        return features @ self._linear.T + np.square(features) @ self._square.T

    def log_density(self) -> np.ndarray:
        return self._log_weights.copy()

    def update(self, query: pg.Query, answer) -> None:
        log_p = query.query_type.log_likelihoods(self.utilities(query.features).T, self.delta)
        self._log_weights = self._log_weights + log_p[:, query.query_type.response_index(answer)]
        self.history.append((query, answer))


class QuadraticPerson:
    """Answers by the softmax model of one quadratic reward; has no weight vector."""

    def __init__(self, belief: QuadraticEnsemble, sample: int = 7):
        self._reward = lambda features: belief.utilities(features)[..., sample]

    def respond(self, query: pg.Query, rng: np.random.Generator):
        log_p = query.query_type.log_likelihoods(self._reward(query.features), 1.0)
        return query.query_type.answer(int(rng.choice(len(log_p), p=np.exp(log_p))))


@pytest.fixture
def pool():
    return pg.TrajectorySet(np.random.default_rng(3).standard_normal((25, 3)))


def test_the_toy_belief_keeps_the_contract():
    belief = QuadraticEnsemble(3)
    assert isinstance(belief, UtilityBelief)
    assert not isinstance(object(), UtilityBelief)


@pytest.mark.parametrize("kind", [pg.Preference(2), pg.WeakComparison(), pg.FullRanking(3)],
                         ids=repr)
@pytest.mark.parametrize("name", list(acq.SCORES))
def test_score_acquisitions_use_the_belief_utilities(kind, name, pool):
    belief = QuadraticEnsemble(3)
    slates = pg.candidates.all_subsets(len(pool), kind.size)
    optimizer = pg.QueryOptimizer(name, query_type=kind, chunk_elements=700, precision="float64")
    scores = optimizer.scores(belief, pool, slates, rng=0)
    utilities = belief.utilities(pool.features[slates]).transpose(0, 2, 1)  # (C, M, K)
    log_probs = kind.log_likelihoods(utilities, belief.delta)
    if name == "random":
        np.testing.assert_allclose(scores, np.random.default_rng(0).random(len(slates)))
    elif name == "ranking_error_reduction":  # pairs of the pool, drawn once for all chunks
        pairs = pg.candidates.random_subsets(len(pool), 2, acq.RANKING_PAIRS,
                                             np.random.default_rng(0))
        orders = acq.pair_orders(belief.utilities(pool.features), pairs)
        np.testing.assert_allclose(
            scores, acq.ranking_error_reduction(log_probs, belief.weights, orders), atol=1e-12)
    else:
        function = getattr(acq, name)
        np.testing.assert_allclose(scores, function(log_probs, belief.weights), atol=1e-12)


@pytest.mark.parametrize("name", acq.ACQUISITIONS)
@pytest.mark.parametrize("batch_method", list(BATCH_METHODS))
def test_every_acquisition_and_batch_method_selects_with_it(name, batch_method, pool):
    belief = QuadraticEnsemble(3)
    optimizer = pg.QueryOptimizer(name, batch_method, batch_size=3, top_candidates=20)
    selection = optimizer.select(belief, pool, rng=1)
    keys = {tuple(sorted(slate)) for slate in selection.slates.tolist()}
    assert selection.slates.shape == (3, 2) and len(keys) == 3
    assert all(len(set(slate)) == 2 for slate in selection.slates.tolist())


def test_the_loop_core_asks_updates_and_measures_it(pool):
    belief = QuadraticEnsemble(3)
    person = QuadraticPerson(belief)
    query = pg.Query.from_pool(pg.Preference(2), [4, 9], pool)
    log_probs = query.query_type.log_likelihoods(belief.utilities(query.features).T)
    expected = acq.mutual_information(log_probs[None], belief.weights)[0]
    loop = pg.LearningLoop(pool, person, belief, pg.Preference(2), pg.Streams.spawn(0))
    (record,) = loop.ask([[4, 9]])
    assert record.expected_bits == pytest.approx(expected) and belief.num_answers == 1
    assert np.isnan(record.alignment)  # no weight vectors on either side: nothing to compare
    curve = pg.simulate(pool, person, pg.QueryOptimizer("mutual_information"), belief, 5, 0)
    assert belief.num_answers == 6 and curve.alignment.shape == (6,)
    held_out = [pg.Query.from_pool(pg.Preference(2), [i, i + 1], pool) for i in range(5)]
    answers = [person.respond(q, np.random.default_rng(i)) for i, q in enumerate(held_out)]
    assert 0.0 <= pg.answer_accuracy(belief, held_out, answers) <= 1.0
    probabilities = predictive_probabilities(belief, held_out[0])
    assert probabilities.shape == (2,) and probabilities.sum() == pytest.approx(1.0)


def test_candidate_statistics_of_a_policy_come_from_its_utilities(pool):
    belief = QuadraticEnsemble(3)
    belief.update(pg.Query.from_pool(pg.Preference(2), [0, 1], pool), 0)
    slates = pg.candidates.all_subsets(len(pool), 3)[:40]
    u = belief.utilities(pool.features[slates])  # (C, K, M)
    advantage = u - u.mean(axis=1, keepdims=True)
    mean = advantage @ belief.weights
    sd = np.sqrt(np.square(advantage - mean[..., None]) @ belief.weights)
    statistics = member_statistics(belief, pool, slates)
    np.testing.assert_allclose(statistics[..., 0], mean, atol=1e-10)
    np.testing.assert_allclose(statistics[..., 1], sd, atol=1e-10)
