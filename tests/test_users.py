"""Simulated people: SoftmaxUser probabilities and draws, NoisyTeacher irrationalities."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from prefgym import (
    EQUAL,
    Demonstration,
    FullRanking,
    NoisyTeacher,
    ParticleBelief,
    Preference,
    Query,
    SoftmaxUser,
    TrajectorySet,
    WeakComparison,
    metrics,
)
from prefgym.users import RecordedUser

DRAWS = 4000


def _frequencies(user, query: Query, seed: int, draws: int = DRAWS) -> Counter:
    rng = np.random.default_rng(seed)
    return Counter(user.respond(query, rng) for _ in range(draws))


def _assert_within_three_se(counts: Counter, expected: dict, draws: int = DRAWS) -> None:
    """Every answer's empirical frequency is within 3 standard errors of its probability."""
    assert set(counts) <= set(expected), f"unexpected answers {set(counts) - set(expected)}"
    for answer, p in expected.items():
        se = math.sqrt(p * (1.0 - p) / draws)
        freq = counts.get(answer, 0) / draws
        assert abs(freq - p) <= 3 * se + 1e-12, f"answer {answer!r}: {freq:.4f} vs {p:.4f}"


def _pair(a, b) -> Query:
    return Query(Preference(2), np.array([a, b], dtype=float))


# --------------------------------------------------------------------------- SoftmaxUser


def test_weights_rescaled_to_unit_length() -> None:
    user = SoftmaxUser([3.0, 4.0])
    np.testing.assert_allclose(user.weights, [0.6, 0.8], rtol=1e-15)
    assert user.dim == 2
    np.testing.assert_allclose(SoftmaxUser([0.0, -2.0, 0.0]).weights, [0.0, -1.0, 0.0])


def test_weights_far_from_unit_scale_keep_their_direction() -> None:
    # their squares overflow (the norm was inf and w* came out 0, a person who answers 50/50)
    # or underflow (a non-zero vector was refused as zero)
    for scale in (1e200, 1e-170, 1e-320):
        np.testing.assert_allclose(SoftmaxUser([3 * scale, 4 * scale]).weights, [0.6, 0.8],
                                   rtol=1e-3 if scale == 1e-320 else 1e-15)
    assert metrics.alignment(ParticleBelief(2, 10, rng=0), [1e200, 0.0]) == pytest.approx(
        metrics.alignment(ParticleBelief(2, 10, rng=0), [1.0, 0.0]), rel=1e-15)


def test_pair_probabilities_hand_computed() -> None:
    # w = (0.6, 0.8), β = 2: rewards 0.6 and 0.8, utilities 1.2 and 1.6.
    user = SoftmaxUser([3.0, 4.0], beta=2.0)
    query = _pair([1.0, 0.0], [0.0, 1.0])
    np.testing.assert_allclose(user.rewards(query), [0.6, 0.8], rtol=1e-15)
    first = math.exp(1.2) / (math.exp(1.2) + math.exp(1.6))
    np.testing.assert_allclose(user.response_probabilities(query), [first, 1 - first], rtol=1e-12)
    assert first == pytest.approx(1.0 / (1.0 + math.exp(0.4)), rel=1e-12)


def test_triple_probabilities_hand_computed() -> None:
    # w = (1, 0), β = 1, slate rewards (0.5, −0.2, 1.3).
    user = SoftmaxUser([2.0, 0.0])
    query = Query(Preference(3), np.array([[0.5, 9.0], [-0.2, -3.0], [1.3, 0.0]]))
    total = math.exp(0.5) + math.exp(-0.2) + math.exp(1.3)
    expected = [math.exp(0.5) / total, math.exp(-0.2) / total, math.exp(1.3) / total]
    np.testing.assert_allclose(user.response_probabilities(query), expected, rtol=1e-12)


def test_weak_probabilities_use_user_delta() -> None:
    user = SoftmaxUser([1.0, 0.0], beta=1.0, delta=0.5)
    query = Query(WeakComparison(), np.array([[1.0, 0.0], [0.0, 0.0]]))
    first = 1.0 / (1.0 + math.exp(0.5 + 0.0 - 1.0))
    second = 1.0 / (1.0 + math.exp(0.5 + 1.0 - 0.0))
    equal = (math.exp(1.0) - 1.0) * first * second
    np.testing.assert_allclose(user.response_probabilities(query), [first, second, equal])


def test_ranking_probabilities() -> None:
    user = SoftmaxUser([1.0, 0.0], beta=1.5)
    query = Query(FullRanking(3), np.array([[1.0, 0.0], [0.0, 0.0], [-1.0, 0.0]]))
    e = [math.exp(1.5), math.exp(0.0), math.exp(-1.5)]
    p = user.response_probabilities(query)
    assert p[FullRanking(3).response_index((0, 1, 2))] == pytest.approx(
        e[0] / sum(e) * e[1] / (e[1] + e[2]), rel=1e-12
    )
    assert p.sum() == pytest.approx(1.0, rel=1e-12)


def test_respond_preference_frequencies() -> None:
    user = SoftmaxUser([1.0, 0.0])
    query = Query(Preference(3), np.array([[0.5, 0.0], [-0.2, 0.0], [1.3, 0.0]]))
    p = user.response_probabilities(query)
    counts = _frequencies(user, query, seed=0)
    assert sum(counts.values()) == DRAWS
    _assert_within_three_se(counts, {0: p[0], 1: p[1], 2: p[2]})


def test_respond_weak_frequencies() -> None:
    user = SoftmaxUser([1.0, 0.0], delta=0.5)
    query = Query(WeakComparison(), np.array([[1.0, 0.0], [0.0, 0.0]]))
    p = user.response_probabilities(query)
    counts = _frequencies(user, query, seed=1)
    _assert_within_three_se(counts, {0: p[0], 1: p[1], EQUAL: p[2]})


def test_respond_ranking_frequencies() -> None:
    user = SoftmaxUser([1.0, 0.0])
    query = Query(FullRanking(3), np.array([[0.5, 0.0], [-0.2, 0.0], [1.3, 0.0]]))
    p = user.response_probabilities(query)
    counts = _frequencies(user, query, seed=2)
    _assert_within_three_se(counts, dict(zip(FullRanking(3).responses, p, strict=True)))
    assert all(isinstance(answer, tuple) for answer in counts)


def test_same_seed_same_answers() -> None:
    user = SoftmaxUser([1.0, -0.5])
    query = _pair([0.2, 0.1], [0.0, 0.3])
    first = [user.respond(query, np.random.default_rng(7)) for _ in range(5)]
    assert len(set(first)) == 1
    rng_a, rng_b = np.random.default_rng(99), np.random.default_rng(99)
    a = [user.respond(query, rng_a) for _ in range(200)]
    b = [user.respond(query, rng_b) for _ in range(200)]
    assert a == b
    assert 0 < sum(a) < 200  # both answers occur: the draws are really random
    c = [user.respond(query, np.random.default_rng(100 + i)) for i in range(200)]
    assert c != a


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"beta": 0.0}, "beta"),
        ({"beta": -1.0}, "beta"),
        ({"beta": math.nan}, "beta"),
        ({"delta": 0.0}, "delta"),
        ({"delta": -0.3}, "delta"),
        ({"beta_demo": 0.0}, "beta_demo"),
        ({"beta_demo": -2.0}, "beta_demo"),
    ],
)
def test_bad_rationality(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        SoftmaxUser([1.0, 0.0], **kwargs)
    with pytest.raises(ValueError, match=name):
        NoisyTeacher([1.0, 0.0], **kwargs)


@pytest.mark.parametrize(
    "weights", [[0.0, 0.0], [math.nan, 1.0], [math.inf, 0.0], [[1.0, 0.0]]],
    ids=["zero", "nan", "inf", "2-D"],
)
def test_bad_weights(weights) -> None:
    with pytest.raises(ValueError, match="weights"):
        SoftmaxUser(weights)


def test_query_of_wrong_dimension() -> None:
    user = SoftmaxUser([1.0, 0.0])
    query = Query(Preference(2), np.ones((2, 3)))
    with pytest.raises(ValueError, match="query"):
        user.response_probabilities(query)
    with pytest.raises(ValueError, match="query"):
        user.respond(query, np.random.default_rng(0))
    with pytest.raises(ValueError, match="query"):
        NoisyTeacher([1.0, 0.0]).respond(query, np.random.default_rng(0))


def test_respond_needs_a_query() -> None:
    with pytest.raises(TypeError, match="query"):
        SoftmaxUser([1.0, 0.0]).respond(np.ones((2, 2)), np.random.default_rng(0))


# --------------------------------------------------------------------------- demonstrations


def test_demonstration_frequencies() -> None:
    features = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.5], [0.5, 0.5]])
    pool = TrajectorySet(features)
    user = SoftmaxUser([1.0, 1.0], beta_demo=2.0)
    w = np.array([1.0, 1.0]) / math.sqrt(2.0)
    logits = [2.0 * float(w @ phi) for phi in features]
    total = sum(math.exp(x) for x in logits)
    expected = {i: math.exp(x) / total for i, x in enumerate(logits)}
    # rewards 0.707, 0.707, −0.354, 0.707 → the three tied ones share almost all the mass
    assert expected[2] == pytest.approx(math.exp(-3 / math.sqrt(2)) / (3 + math.exp(-3 / 2**0.5)))
    demos = user.demonstrate(pool, np.random.default_rng(5), num=DRAWS)
    assert len(demos) == DRAWS
    assert all(isinstance(d, Demonstration) for d in demos)
    for demo in demos[:50]:
        np.testing.assert_array_equal(demo.features, features[demo.index])
    _assert_within_three_se(Counter(d.index for d in demos), expected)


def test_demonstration_uses_beta_demo_not_beta() -> None:
    pool = TrajectorySet(np.array([[1.0], [0.0]]))
    # β_D = 0.5: P(index 0) = e^0.5 / (e^0.5 + 1) whatever β is.
    user = SoftmaxUser([1.0], beta=50.0, beta_demo=0.5)
    demos = user.demonstrate(pool, np.random.default_rng(8), num=DRAWS)
    p0 = math.exp(0.5) / (math.exp(0.5) + 1.0)
    _assert_within_three_se(Counter(d.index for d in demos), {0: p0, 1: 1 - p0})


def test_demonstrate_is_seeded_and_checks_pool() -> None:
    pool = TrajectorySet(np.eye(3))
    user = SoftmaxUser([1.0, 0.0, 0.0])
    a = [d.index for d in user.demonstrate(pool, np.random.default_rng(3), num=20)]
    b = [d.index for d in user.demonstrate(pool, np.random.default_rng(3), num=20)]
    assert a == b
    assert user.demonstrate(pool, np.random.default_rng(3), num=0) == []
    with pytest.raises(ValueError, match="pool"):
        user.demonstrate(TrajectorySet(np.eye(2)), np.random.default_rng(0))
    with pytest.raises(TypeError, match="pool"):
        user.demonstrate(np.eye(3), np.random.default_rng(0))


# --------------------------------------------------------------------------- NoisyTeacher


def test_default_teacher_answers_like_softmax_user() -> None:
    query = Query(Preference(3), np.array([[0.5, 0.0], [-0.2, 0.0], [1.3, 0.0]]))
    user = SoftmaxUser([1.0, 0.0])
    teacher = NoisyTeacher([1.0, 0.0])
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    assert [user.respond(query, rng_a) for _ in range(300)] == [
        teacher.respond(query, rng_b) for _ in range(300)
    ]


def test_mistake_rate_pair() -> None:
    # β = 1000 makes the softmax answer certain (P(wrong) = σ(−1000)); 20% are mistakes.
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3, mistake_rate=0.2)
    query = _pair([1.0, 0.0], [0.0, 0.0])
    _assert_within_three_se(_frequencies(teacher, query, seed=10), {0: 0.8, 1: 0.2})


def test_mistake_rate_spreads_over_the_other_answers() -> None:
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3, mistake_rate=0.3)
    query = Query(Preference(3), np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]))
    _assert_within_three_se(_frequencies(teacher, query, seed=11), {0: 0.15, 1: 0.7, 2: 0.15})


def test_a_teachers_probabilities_are_those_of_its_answers() -> None:
    # they were the mistake-free softmax's ([0.881, 0.119] here; respond gave 0.652)
    teacher = NoisyTeacher([1.0, 0.0], beta=2.0, mistake_rate=0.3)
    query = _pair([1.0, 0.0], [0.0, 0.0])
    softmax = 1 / (1 + math.exp(-2.0))
    expected = [0.7 * softmax + 0.3 * (1 - softmax), 0.7 * (1 - softmax) + 0.3 * softmax]
    np.testing.assert_allclose(teacher.response_probabilities(query), expected, rtol=1e-12)
    _assert_within_three_se(_frequencies(teacher, query, seed=14),
                            dict(enumerate(expected)))
    tired = NoisyTeacher([1.0, 0.0], beta=1e3, mistake_rate=0.1, fatigue=0.1)
    tired.questions = 2  # mistakes at 0.3, spread over the two other answers
    three = Query(Preference(3), np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]))
    np.testing.assert_allclose(tired.response_probabilities(three), [0.15, 0.7, 0.15],
                               atol=1e-12)
    skipping = NoisyTeacher([1.0, 0.0], skip_ties=2.0, equal_threshold=0.5)
    assert not skipping.response_probabilities(query).any()  # a near-tie: None
    equal = NoisyTeacher([1.0, 0.0], equal_threshold=2.0)
    np.testing.assert_array_equal(equal.response_probabilities(query), [0.5, 0.5])
    weak = Query(WeakComparison(), query.features)
    np.testing.assert_array_equal(equal.response_probabilities(weak), [0.0, 0.0, 1.0])


def test_a_rationality_that_overflows_the_rewards_is_refused() -> None:
    # β·r = inf gave NaN probabilities, and every answer was then 0
    user = SoftmaxUser([1.0, 0.0], beta=1e308)
    query = _pair([2.0, 0.0], [3.0, 0.0])
    with pytest.raises(ValueError, match="^beta: β·reward overflows"):
        user.respond(query, np.random.default_rng(0))


def test_drawn_answers_check_their_arguments() -> None:
    # a pair's 'answer 2', a (K, d) slate read as two slates, an int rng: all went through
    user = SoftmaxUser([1.0, 0.0])
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"^features: expected slates of shape \(n, 2, d\)"):
        user.draw_responses(Preference(2), np.zeros((6, 3, 2)), rng)
    with pytest.raises(ValueError, match="^features: expected slates"):
        user.draw_responses(Preference(2), np.array([[1.0, 0.0], [0.0, 0.0]]), rng)
    with pytest.raises(TypeError, match="^query_type: expected a QueryType"):
        user.draw_responses("preference", np.zeros((3, 2, 2)), rng)
    assert user.draw_responses(Preference(2), np.zeros((3, 2, 2)), 0).shape == (3,)
    with pytest.raises(TypeError, match="^features: expected real numbers"):
        user.reward([[1 + 5j, 0.0]])  # kept the real part


def test_recorded_answers_name_a_bad_slate_or_query() -> None:
    recorded = RecordedUser()
    for bad in ("ab", 5, [0.5, 1]):
        with pytest.raises(TypeError, match="^slate: expected"):
            recorded.add(bad, 0)
    recorded.add(np.array([0, 1]), 1)
    with pytest.raises(TypeError, match="^query: expected a Query"):
        recorded.respond("q")
    assert recorded.respond(Query(Preference(2), np.eye(2), slate=(0, 1))) == 1


@pytest.mark.parametrize("answers", [None, 3, "ab", {(0, 1): 0}, [((0, 1), 0), 5],
                                     [((0, 1), 0, 1)], [[1.0] * 7]])
def test_recorded_answers_that_are_not_pairs_are_named(answers) -> None:
    # None was "'NoneType' object is not iterable", a triple "too many values to unpack"
    with pytest.raises(TypeError, match="^answers: expected .slate, answer. pairs"):
        RecordedUser(answers)
    assert RecordedUser(zip([(0, 1), [2, 3]], [0, 1], strict=True)).pending == 2


def test_no_mistakes_when_rate_is_zero() -> None:
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3)
    query = _pair([0.0, 0.0], [1.0, 0.0])
    assert set(_frequencies(teacher, query, seed=12, draws=500)) == {1}


def test_skip_below() -> None:
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3, skip_below=0.5)
    rng = np.random.default_rng(13)
    low = _pair([0.2, 5.0], [0.3, -5.0])  # rewards 0.2, 0.3: both below 0.5
    assert [teacher.respond(low, rng) for _ in range(50)] == [None] * 50
    mixed = _pair([0.2, 0.0], [0.8, 0.0])  # one reward above the threshold
    assert [teacher.respond(mixed, rng) for _ in range(50)] == [1] * 50
    # A reward exactly at the threshold is not below it.
    edge = _pair([0.5, 0.0], [0.1, 0.0])
    assert teacher.respond(edge, rng) == 0


def test_skip_below_applies_to_larger_slates() -> None:
    teacher = NoisyTeacher([1.0], beta=1e3, skip_below=0.0)
    query = Query(Preference(3), np.array([[-1.0], [-0.5], [-2.0]]))
    assert teacher.respond(query, np.random.default_rng(0)) is None
    query = Query(Preference(3), np.array([[-1.0], [0.5], [-2.0]]))
    assert teacher.respond(query, np.random.default_rng(0)) == 1


def test_equal_threshold_weak_comparison() -> None:
    teacher = NoisyTeacher([1.0, 0.0], beta=1.0, equal_threshold=0.1)
    close = Query(WeakComparison(), np.array([[1.0, 0.0], [1.02, 0.0]]))
    assert set(_frequencies(teacher, close, seed=14, draws=300)) == {EQUAL}
    far = Query(WeakComparison(), np.array([[1.0, 0.0], [0.0, 0.0]]))
    strict = NoisyTeacher([1.0, 0.0], beta=1e3, delta=0.5, equal_threshold=0.1)
    assert set(_frequencies(strict, far, seed=15, draws=300)) == {0}


def test_equal_threshold_strict_preference_is_a_coin_flip() -> None:
    # β = 1000 would otherwise always pick the (slightly) better second trajectory.
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3, equal_threshold=0.1)
    query = _pair([1.0, 0.0], [1.02, 0.0])
    counts = _frequencies(teacher, query, seed=16)
    _assert_within_three_se(counts, {0: 0.5, 1: 0.5})
    assert SoftmaxUser([1.0, 0.0], beta=1e3).response_probabilities(query)[1] > 0.999


def test_equal_threshold_ranking_of_two_gives_a_ranking() -> None:
    teacher = NoisyTeacher([1.0, 0.0], equal_threshold=0.1)
    kind = FullRanking(2)
    query = Query(kind, np.array([[1.0, 0.0], [1.02, 0.0]]))
    rng = np.random.default_rng(17)
    answers = {teacher.respond(query, rng) for _ in range(50)}
    assert answers == {(0, 1), (1, 0)}
    for answer in answers:
        kind.response_index(answer)


def test_myopic_discount() -> None:
    # w = (1, 0). Per-step rewards: A = (1, 1, 1, 0), total 3; B = (0, 0, 0, 2), total 2.
    steps = np.zeros((2, 4, 2))
    steps[0, :3, 0] = 1.0
    steps[1, 3, 0] = 2.0
    steps[:, :, 1] = 0.25  # an irrelevant feature
    pool = TrajectorySet(steps.sum(axis=1), step_features=steps)
    query = Query.from_pool(Preference(2), [0, 1], pool)

    myopic = NoisyTeacher([1.0, 0.0], beta=1e3, myopic_discount=0.1)
    # Step t of T = 4 is weighed by 0.1^(3 − t): (0.001, 0.01, 0.1, 1).
    np.testing.assert_allclose(myopic.rewards(query), [0.111, 2.0], rtol=1e-12)
    assert set(_frequencies(myopic, query, seed=18, draws=200)) == {1}

    patient = NoisyTeacher([1.0, 0.0], beta=1e3, myopic_discount=1.0)
    np.testing.assert_allclose(patient.rewards(query), [3.0, 2.0], rtol=1e-12)
    assert set(_frequencies(patient, query, seed=19, draws=200)) == {0}


def test_myopic_discount_probabilities() -> None:
    steps = np.array([[[1.0], [0.0]], [[0.0], [1.0]]])  # A early, B late; T = 2
    pool = TrajectorySet(steps.sum(axis=1), step_features=steps)
    query = Query.from_pool(Preference(2), [0, 1], pool)
    teacher = NoisyTeacher([1.0], beta=2.0, myopic_discount=0.5)
    # Discounted rewards: A = 0.5·1, B = 1·1; utilities 1.0 and 2.0.
    first = math.exp(1.0) / (math.exp(1.0) + math.exp(2.0))
    np.testing.assert_allclose(teacher.response_probabilities(query), [first, 1 - first])
    _assert_within_three_se(_frequencies(teacher, query, seed=20), {0: first, 1: 1 - first})


def test_myopic_discount_without_step_features_uses_totals() -> None:
    teacher = NoisyTeacher([1.0, 0.0], beta=2.0, myopic_discount=0.1)
    query = _pair([1.0, 0.0], [0.5, 0.0])
    np.testing.assert_allclose(teacher.rewards(query), [1.0, 0.5])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"mistake_rate": 1.0}, "mistake_rate"),
        ({"mistake_rate": -0.1}, "mistake_rate"),
        ({"mistake_rate": 1.5}, "mistake_rate"),
        ({"myopic_discount": 0.0}, "myopic_discount"),
        ({"myopic_discount": 0}, "myopic_discount"),
        ({"myopic_discount": 1.2}, "myopic_discount"),
        ({"myopic_discount": -0.5}, "myopic_discount"),
        ({"equal_threshold": -1.0}, "equal_threshold"),
        ({"equal_threshold": math.inf}, "equal_threshold"),
        ({"skip_below": math.nan}, "skip_below"),
    ],
)
def test_bad_teacher_options(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        NoisyTeacher([1.0, 0.0], **kwargs)


@pytest.mark.parametrize(("skip_below", "error"), [
    ("a", TypeError), (True, TypeError), ([0.5], TypeError),  # were ValueErrors, as inf is
    (math.inf, ValueError), (math.nan, ValueError),
])
def test_a_bad_skip_below_is_a_type_or_value_error(skip_below, error) -> None:
    with pytest.raises(error, match="^skip_below: "):
        NoisyTeacher([1.0, 0.0], skip_below=skip_below)
