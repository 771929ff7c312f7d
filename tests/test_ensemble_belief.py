"""EnsembleBelief: a bootstrap ensemble of reward networks with randomized priors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import kendalltau

import prefgym as pg
from prefgym.beliefs import UtilityBelief
from prefgym.ensemble_belief import EnsembleBelief, _Networks


def nonlinear_reward(features: np.ndarray) -> np.ndarray:
    """A reward no linear function ranks well: (..., d ≥ 3) → (...)."""
    return -(features[..., 0] - 0.5) ** 2 + features[..., 1] * features[..., 2]


def answer(query: pg.Query, reward, rng: np.random.Generator, beta: float = 1.0):
    """A softmax person's answer to ``query`` under ``reward``."""
    log_p = query.query_type.log_likelihoods(beta * reward(query.features), 1.0)
    return query.query_type.answer(int(rng.choice(len(log_p), p=np.exp(log_p))))


def random_answers(pool: np.ndarray, kind: pg.QueryType, count: int, reward, seed: int,
                   beta: float = 1.0) -> list[tuple[pg.Query, object]]:
    rng = np.random.default_rng(seed)
    answers = []
    for _ in range(count):
        slate = rng.choice(len(pool), kind.size, replace=False)
        query = pg.Query(kind, pool[slate], tuple(int(i) for i in slate))
        answers.append((query, answer(query, reward, rng, beta)))
    return answers


def answers_log_likelihood(belief: EnsembleBelief, answers) -> np.ndarray:
    """Each member's log-likelihood of ``answers`` from its utilities, shape (M,)."""
    total = np.zeros(belief.num_samples)
    for query, given in answers:
        log_p = query.query_type.log_likelihoods(belief.utilities(query.features).T,
                                                 belief.delta)
        total += log_p[:, query.query_type.response_index(given)]
    return total


@pytest.fixture
def pool() -> np.ndarray:
    return np.random.default_rng(7).standard_normal((300, 4))


def test_keeps_the_contract(pool):
    belief = EnsembleBelief(4, 8, rng=0)
    assert isinstance(belief, UtilityBelief)
    np.testing.assert_array_equal(belief.weights, np.full(8, 1 / 8))
    assert belief.effective_sample_size == 8.0
    assert belief.num_answers == 0 and belief.history == []
    assert belief.log_density().shape == (8,)
    assert "EnsembleBelief(dim=4, num_samples=8" in repr(belief)
    query = pg.Query(pg.Preference(3), pool[:3])
    probabilities = belief.response_probabilities(query)
    assert probabilities.shape == (3,)
    assert probabilities.sum() == pytest.approx(1.0)


def test_members_disagree_before_any_answer(pool):
    values = EnsembleBelief(4, 8, rng=0).utilities(pool)
    assert np.all(values.std(axis=1) > 0.05)
    no_prior = EnsembleBelief(4, 8, prior_scale=0.0, rng=0).utilities(pool)
    np.testing.assert_array_equal(no_prior, 0.0)  # g_m starts at exactly 0


def test_deterministic_for_a_seed(pool):
    answers = random_answers(pool, pg.Preference(2), 8, nonlinear_reward, seed=1)
    beliefs = [EnsembleBelief(4, 6, rng=seed) for seed in (3, 3, 4)]
    for belief in beliefs:
        for query, given in answers:
            belief.update(query, given)
    first = beliefs[0].utilities(pool)
    np.testing.assert_array_equal(first, beliefs[1].utilities(pool))
    np.testing.assert_array_equal(first, beliefs[0].utilities(pool))  # stable between updates
    assert first.dtype == np.float64
    assert not np.allclose(first, beliefs[2].utilities(pool))
    np.testing.assert_array_equal(beliefs[0].log_density(), beliefs[1].log_density())


def test_utilities_shapes_and_rows(pool):
    belief = EnsembleBelief(4, 5, beta=2.0, rng=0)
    for query, given in random_answers(pool, pg.Preference(2), 3, nonlinear_reward, seed=2):
        belief.update(query, given)
    flat = belief.utilities(pool[:12])
    assert flat.shape == (12, 5)
    slates = belief.utilities(pool[:12].reshape(4, 3, 4))
    assert slates.shape == (4, 3, 5)
    np.testing.assert_allclose(slates.reshape(12, 5), flat, rtol=1e-12, atol=1e-12)
    rows = np.stack([belief.utilities(row) for row in pool[:12]])
    np.testing.assert_allclose(rows, flat, rtol=1e-12, atol=1e-12)
    half = EnsembleBelief(4, 5, beta=1.0, rng=0)
    for query, given in belief.history:
        half.update(query, given)
    assert not np.allclose(half.utilities(pool[:12]), flat)  # β enters the training too


def test_utilities_of_a_large_pool_need_no_member_by_row_by_unit_array(pool):
    import tracemalloc

    belief = EnsembleBelief(4, 16, rng=0)
    for query, given in random_answers(pool, pg.Preference(2), 3, nonlinear_reward, seed=2):
        belief.update(query, given)
    rows = np.random.default_rng(3).standard_normal((30_000, 4))
    tracemalloc.start()
    utilities = belief.utilities(rows)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 64 * 2**20  # the hidden units (16, 30,000, 32) of every row: a 242 MiB peak
    net = belief._combined
    assert np.array_equal(utilities, net.outputs(rows, net.hidden_units(rows)).T * belief.beta)


@pytest.mark.parametrize("kind", [pg.Preference(2), pg.Preference(3), pg.WeakComparison(),
                                  pg.FullRanking(3)], ids=repr)
def test_every_query_type_trains(kind, pool):
    answers = random_answers(pool, kind, 12, lambda f: 2 * f[..., 0] - f[..., 1], seed=5,
                             beta=2.0)
    untrained = EnsembleBelief(4, 8, rng=11)
    before = answers_log_likelihood(untrained, answers)
    belief = EnsembleBelief(4, 8, rng=11)
    for query, given in answers:
        belief.update(query, given)
    after = answers_log_likelihood(belief, answers)
    assert belief.num_answers == 12
    assert after.mean() > before.mean() + 0.2 * len(answers)
    assert np.sum(after > before) >= 6
    # log_density is the (unweighted) log-likelihood minus the weight-decay penalty
    params = belief._net.params
    penalty = 0.5 * belief.weight_decay * np.sum(params * params, axis=1)
    np.testing.assert_allclose(belief.log_density(), after - penalty, rtol=1e-9, atol=1e-9)


def test_mixed_query_types_share_one_training_set(pool):
    belief = EnsembleBelief(4, 4, rng=0)
    for kind in (pg.Preference(2), pg.WeakComparison(), pg.FullRanking(3)):
        for query, given in random_answers(pool, kind, 2, nonlinear_reward, seed=3):
            belief.update(query, given)
    assert belief.num_answers == 6
    assert len(belief._answers.groups) == 3
    assert belief._answers.points.shape == (2 * 2 + 2 * 2 + 2 * 3, 4)


def test_backpropagated_gradient_matches_finite_differences(pool):
    belief = EnsembleBelief(3, 3, hidden=4, weight_decay=0.3, beta=1.7, delta=0.8,
                            train_steps=2, rng=0)
    features = pool[:, :3]
    for kind in (pg.Preference(3), pg.WeakComparison(), pg.FullRanking(3)):
        for query, given in random_answers(features, kind, 3, nonlinear_reward, seed=9):
            belief.update(query, given)
    counts = np.concatenate([group[5] for group in belief._answers.groups], axis=1)
    assert counts.min() == 0 and counts.max() >= 2  # the bootstrap counts really vary
    params = belief._net.params.copy()
    params += 0.3 * np.random.default_rng(1).standard_normal(params.shape)  # off the optimum
    loss, gradient = belief._loss_and_gradient(params)
    assert gradient.shape == params.shape == (3, _Networks.size(3, 4))
    step = 1e-6
    numeric = np.empty_like(params)
    for index in np.ndindex(*params.shape[1:]):  # every member's parameter at once
        up, down = params.copy(), params.copy()
        up[(slice(None), *index)] += step
        down[(slice(None), *index)] -= step
        numeric[(slice(None), *index)] = (belief._loss_and_gradient(up)[0]
                                          - belief._loss_and_gradient(down)[0]) / (2 * step)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-6)
    assert np.abs(gradient).max() > 0.1
    # and the loss is what the docstring says: bootstrap-weighted NLL + λ/2‖θ‖²
    net = _Networks(params, 3, 4)
    total = 0.5 * 0.3 * np.sum(params * params, axis=1)
    for kind, _, _, _, responses, weights in belief._answers.groups:
        slates = [q.features for q, _ in belief.history if q.query_type == kind]
        for i, slate in enumerate(slates):
            f = net.outputs(slate, net.hidden_units(slate)) + belief.prior_scale * \
                belief._prior.outputs(slate, belief._prior.hidden_units(slate))
            log_p = kind.log_likelihoods(1.7 * f, 0.8)[:, responses[i]]
            total -= weights[:, i] * log_p
    np.testing.assert_allclose(loss, total, rtol=1e-10)


def test_training_lowers_the_loss(pool):
    belief = EnsembleBelief(4, 6, rng=2, train_steps=1)
    for query, given in random_answers(pool, pg.Preference(2), 10, nonlinear_reward, seed=4):
        belief.update(query, given)
    start = belief._net.params.copy()
    before, _ = belief._loss_and_gradient(start)
    belief.train_steps = 60
    belief._train()
    after, _ = belief._loss_and_gradient(belief._net.params)
    assert np.all(after < before)


def test_learns_a_nonlinear_reward():
    # measured with these seeds: prior τ = 0.11, after 40 answers τ = 0.41 (0.43 with the
    # earlier prior_scale 1), a linear ParticleBelief 0.14 on the same answers (over 10
    # seeds, prior_scale 1: 0.35 ± 0.07 against 0.20)
    pool = np.random.default_rng(0).standard_normal((1000, 4))
    truth = nonlinear_reward(pool)
    belief = EnsembleBelief(4, rng=10)
    prior_tau = kendalltau(belief.utilities(pool) @ belief.weights, truth)[0]
    linear = pg.ParticleBelief(4, 1000, rng=10)
    for query, given in random_answers(pool, pg.Preference(2), 40, nonlinear_reward, seed=11):
        belief.update(query, given)
        linear.update(query, given)
    tau = kendalltau(belief.utilities(pool) @ belief.weights, truth)[0]
    linear_tau = kendalltau(linear.utilities(pool) @ linear.weights, truth)[0]
    assert tau > 0.3
    assert tau > prior_tau + 0.2
    assert tau > linear_tau + 0.15


def test_works_with_the_optimizer_and_simulate():
    rng = np.random.default_rng(0)
    pool = pg.TrajectorySet(rng.standard_normal((80, 4)))
    belief = EnsembleBelief(4, 8, train_steps=20, rng=0)
    optimizer = pg.QueryOptimizer("mutual_information", query_type="preference",
                                  query_size=2, num_candidates=200)
    selection = optimizer.select(belief, pool, rng)
    assert len(selection.queries) == 1 and selection.scores[0] > 0

    class Person:
        def respond(self, query, generator):
            return answer(query, nonlinear_reward, generator)

    curve = pg.simulate(pool, Person(), optimizer, belief, 5, rng=1)
    assert belief.num_answers == 5 and len(curve.queries) == 5
    assert np.all(np.isnan(curve.alignment))  # no weight vectors to align
    assert len({query.slate for query in curve.queries}) == 5


@pytest.mark.parametrize(("options", "error", "name"), [
    ({"num_samples": 1}, ValueError, "num_samples"),
    ({"num_samples": 0}, ValueError, "num_samples"),
    ({"num_samples": 2.5}, TypeError, "num_samples"),
    ({"dim": 0}, ValueError, "dim"),
    ({"hidden": 0}, ValueError, "hidden"),
    ({"beta": 0.0}, ValueError, "beta"),
    ({"delta": -1.0}, ValueError, "delta"),
    ({"learning_rate": 0.0}, ValueError, "learning_rate"),
    ({"weight_decay": -0.1}, ValueError, "weight_decay"),
    ({"prior_scale": -1.0}, ValueError, "prior_scale"),
    ({"train_steps": 0}, ValueError, "train_steps"),
    ({"rng": "seed"}, TypeError, "rng"),
])
def test_bad_arguments(options, error, name):
    arguments = {"dim": 3, **options}
    with pytest.raises(error, match=name):
        EnsembleBelief(**arguments)


def test_one_member_is_refused_with_a_reason():
    with pytest.raises(ValueError, match="no disagreement"):
        EnsembleBelief(3, 1)


def test_rejected_updates_change_nothing(pool):
    belief = EnsembleBelief(4, 4, rng=0)
    for query, given in random_answers(pool, pg.Preference(2), 3, nonlinear_reward, seed=6):
        belief.update(query, given)
    before = belief.utilities(pool), belief.log_density(), list(belief.history)
    state = belief.rng.bit_generator.state
    bad = [
        ("not a query", 0, TypeError, "query"),
        (pg.Query(pg.Preference(2), pool[:2, :3]), 0, ValueError, "query"),
        (pg.Query(pg.Preference(2), pool[:2]), 2, ValueError, "answer"),
        (pg.Query(pg.WeakComparison(), pool[:2]), "same", ValueError, "answer"),
        (pg.Query(pg.FullRanking(3), pool[:3]), (0, 0, 1), ValueError, "answer"),
    ]
    for query, given, error, name in bad:
        with pytest.raises(error, match=name):
            belief.update(query, given)
    assert belief.num_answers == 3 and belief.history == before[2]
    np.testing.assert_array_equal(belief.utilities(pool), before[0])
    np.testing.assert_array_equal(belief.log_density(), before[1])
    assert belief.rng.bit_generator.state == state
    assert belief._answers.points.shape == (6, 4)
    # and it still learns from a good answer afterwards
    query, given = random_answers(pool, pg.Preference(2), 1, nonlinear_reward, seed=8)[0]
    belief.update(query, given)
    assert belief.num_answers == 4


def test_bad_features_for_utilities():
    belief = EnsembleBelief(3, 2, rng=0)
    with pytest.raises(ValueError, match="features"):
        belief.utilities(np.zeros((4, 2)))
    with pytest.raises(TypeError, match="features"):
        belief.utilities([["a", "b", "c"]])
    with pytest.raises(TypeError, match="query"):
        belief.response_probabilities("not a query")


def test_defaults_are_the_documented_ones():
    from prefgym.ensemble_belief import LEARNING_RATE, PRIOR_SCALE, TRAIN_STEPS, WEIGHT_DECAY

    belief = EnsembleBelief(4, rng=0)
    assert (belief.num_samples, belief.hidden) == (16, 32)
    assert (PRIOR_SCALE, WEIGHT_DECAY, TRAIN_STEPS, LEARNING_RATE) == (2.0, 0.1, 60, 0.03)
    assert (belief.prior_scale, belief.weight_decay, belief.train_steps,
            belief.learning_rate) == (PRIOR_SCALE, WEIGHT_DECAY, TRAIN_STEPS, LEARNING_RATE)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_ensemble_goes_on_learning_like_the_original(how):
    # the copy's network views were separate arrays: it trained params, its utilities
    # stayed those of the moment of the copy (8.3 apart after one more answer)
    import copy
    import pickle

    features = np.random.default_rng(0).standard_normal((20, 3))
    original = EnsembleBelief(3, rng=1)
    original.update(pg.Query(pg.Preference(2), features[:2]), 0)
    twin = (copy.deepcopy(original) if how == "deepcopy"
            else pickle.loads(pickle.dumps(original)))
    query = pg.Query(pg.Preference(2), features[2:4])
    original.update(query, 1)
    twin.update(query, 1)
    np.testing.assert_array_equal(twin.utilities(features), original.utilities(features))


def test_an_interrupted_update_leaves_the_ensemble_as_it_was(pool, monkeypatch):
    # an interrupt mid-training kept the answer (num_answers, history) and the half-trained
    # parameters behind the old utilities; the next answer then trained from those
    import pickle

    answers = random_answers(pool, pg.Preference(2), 3, nonlinear_reward, seed=6)
    belief, twin = EnsembleBelief(4, 4, rng=0), EnsembleBelief(4, 4, rng=0)
    for query, given in answers[:2]:
        belief.update(query, given)
        twin.update(query, given)
    before = pickle.dumps(belief)
    gradient, calls = _Networks.gradient, []

    def interrupted(self, *args):
        calls.append(1)
        if len(calls) == 10:  # after nine Adam steps
            raise KeyboardInterrupt
        return gradient(self, *args)

    monkeypatch.setattr(_Networks, "gradient", interrupted)
    with pytest.raises(KeyboardInterrupt):
        belief.update(*answers[2])
    monkeypatch.undo()
    assert belief.num_answers == 2 and len(belief.history) == 2
    assert pickle.dumps(belief) == before
    belief.update(*answers[2])
    twin.update(*answers[2])
    np.testing.assert_array_equal(belief.utilities(pool), twin.utilities(pool))
    np.testing.assert_array_equal(belief.log_density(), twin.log_density())
