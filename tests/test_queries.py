"""Query types: likelihoods against hand-computed values, stability, responses, validation."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

import prefgym
from prefgym import EQUAL, FullRanking, Preference, Query, TrajectorySet, WeakComparison
from prefgym.queries import make_query_type


def _probabilities(query_type, utilities, delta: float = 1.0) -> np.ndarray:
    return np.exp(query_type.log_likelihoods(np.asarray(utilities, dtype=float), delta))


# --------------------------------------------------------------------------- Preference


def test_preference_pair_hand_computed() -> None:
    # u = (1, 0): P(first) = e^1 / (e^1 + e^0), P(second) = 1 / (e + 1).
    log_p = Preference(2).log_likelihoods(np.array([1.0, 0.0]))
    assert log_p.shape == (2,)
    first = math.exp(1.0) / (math.exp(1.0) + math.exp(0.0))
    second = math.exp(0.0) / (math.exp(1.0) + math.exp(0.0))
    assert first == pytest.approx(0.7310585786300049, rel=1e-12)
    np.testing.assert_allclose(np.exp(log_p), [first, second], rtol=1e-12)
    np.testing.assert_allclose(log_p, [math.log(first), math.log(second)], rtol=1e-12)


def test_preference_pair_is_shift_invariant_and_antisymmetric() -> None:
    kind = Preference(2)
    np.testing.assert_allclose(
        kind.log_likelihoods(np.array([3.0, 2.0])), kind.log_likelihoods(np.array([1.0, 0.0]))
    )
    swapped = kind.log_likelihoods(np.array([0.0, 1.0]))
    np.testing.assert_allclose(swapped, kind.log_likelihoods(np.array([1.0, 0.0]))[::-1])


def test_preference_triple_hand_computed() -> None:
    u = (0.5, -0.2, 1.3)
    total = math.exp(0.5) + math.exp(-0.2) + math.exp(1.3)
    expected = [math.exp(0.5) / total, math.exp(-0.2) / total, math.exp(1.3) / total]
    log_p = Preference(3).log_likelihoods(np.array(u))
    np.testing.assert_allclose(np.exp(log_p), expected, rtol=1e-12)
    # log P(r) = u_r − log Σ e^u
    np.testing.assert_allclose(log_p, [x - math.log(total) for x in u], rtol=1e-12)
    assert expected[2] == pytest.approx(0.5979, abs=1e-4)


def test_preference_batch_matches_elementwise() -> None:
    rng = np.random.default_rng(3)
    u = rng.normal(size=(4, 6, 2))
    batched = Preference(2).log_likelihoods(u)
    for i, j in itertools.product(range(4), range(6)):
        a, b = u[i, j]
        lse = math.log(math.exp(a) + math.exp(b))
        np.testing.assert_allclose(batched[i, j], [a - lse, b - lse], rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------- WeakComparison


def test_weak_comparison_hand_computed() -> None:
    delta = 0.5
    u0, u1 = 1.0, 0.0
    # P(first) = 1 / (1 + e^{δ + u1 − u0}), P(second) = 1 / (1 + e^{δ + u0 − u1}),
    # P(equal) = (e^{2δ} − 1)·P(first)·P(second).
    first = 1.0 / (1.0 + math.exp(delta + u1 - u0))
    second = 1.0 / (1.0 + math.exp(delta + u0 - u1))
    equal = (math.exp(2 * delta) - 1.0) * first * second
    assert first == pytest.approx(0.6224593312018546, rel=1e-12)
    assert second == pytest.approx(0.18242552380635635, rel=1e-12)
    assert first + second + equal == pytest.approx(1.0, rel=1e-12)
    p = _probabilities(WeakComparison(), [u0, u1], delta=delta)
    assert p.shape == (3,)
    np.testing.assert_allclose(p, [first, second, equal], rtol=1e-12)


def test_weak_comparison_equal_utilities() -> None:
    delta = 0.5
    # u0 = u1: P(first) = P(second) = 1 / (1 + e^δ), the rest is "equal".
    side = 1.0 / (1.0 + math.exp(delta))
    equal = (math.exp(2 * delta) - 1.0) * side * side
    p = _probabilities(WeakComparison(), [0.3, 0.3], delta=delta)
    np.testing.assert_allclose(p, [side, side, equal], rtol=1e-12)
    np.testing.assert_allclose(equal, 1.0 - 2 * side, rtol=1e-12)


def test_weak_comparison_uses_delta_default_one() -> None:
    first = 1.0 / (1.0 + math.exp(1.0 + 0.0 - 1.0))
    second = 1.0 / (1.0 + math.exp(1.0 + 1.0 - 0.0))
    p = _probabilities(WeakComparison(), [1.0, 0.0])
    np.testing.assert_allclose(p[:2], [first, second], rtol=1e-12)


@pytest.mark.parametrize("delta", [0.0, -0.5, math.nan, math.inf])
def test_weak_comparison_rejects_bad_delta(delta: float) -> None:
    with pytest.raises(ValueError, match="delta"):
        WeakComparison().log_likelihoods(np.array([1.0, 0.0]), delta)


# --------------------------------------------------------------------------- FullRanking


def test_full_ranking_responses_are_all_permutations() -> None:
    kind = FullRanking(3)
    assert kind.num_responses == 6
    assert kind.responses == list(itertools.permutations(range(3)))
    assert len(set(kind.responses)) == 6
    assert FullRanking(4).num_responses == 24


def test_full_ranking_hand_computed() -> None:
    u = (0.5, -0.2, 1.3)
    e0, e1, e2 = math.exp(0.5), math.exp(-0.2), math.exp(1.3)
    kind = FullRanking(3)
    log_p = kind.log_likelihoods(np.array(u))
    assert log_p.shape == (6,)
    # σ = (2, 0, 1): first 2 out of {0, 1, 2}, then 0 out of {0, 1}, then 1 out of {1}.
    p_201 = e2 / (e0 + e1 + e2) * e0 / (e0 + e1) * 1.0
    assert p_201 == pytest.approx(0.3995, abs=1e-4)
    assert np.exp(log_p[kind.response_index((2, 0, 1))]) == pytest.approx(p_201, rel=1e-12)
    # σ = (1, 2, 0): 1 out of {0, 1, 2}, then 2 out of {0, 2}.
    p_120 = e1 / (e0 + e1 + e2) * e2 / (e0 + e2)
    assert np.exp(log_p[kind.response_index([1, 2, 0])]) == pytest.approx(p_120, rel=1e-12)
    # Every ordering, by the same recipe.
    for order, value in zip(kind.responses, log_p, strict=True):
        remaining = list(order)
        expected = 0.0
        while remaining:
            expected += math.log(math.exp(u[remaining[0]]) / sum(math.exp(u[i]) for i in remaining))
            remaining.pop(0)
        assert value == pytest.approx(expected, rel=1e-12)


def test_full_ranking_of_two_equals_preference() -> None:
    u = np.array([1.0, 0.0])
    ranking = FullRanking(2).log_likelihoods(u)
    np.testing.assert_allclose(ranking, Preference(2).log_likelihoods(u), rtol=1e-12)
    assert FullRanking(2).responses == [(0, 1), (1, 0)]


# --------------------------------------------------------------------------- normalisation


@pytest.mark.parametrize(
    "kind",
    [Preference(2), Preference(3), Preference(5), WeakComparison(), FullRanking(3), FullRanking(4)],
    ids=repr,
)
def test_probabilities_sum_to_one_in_batches(kind) -> None:
    rng = np.random.default_rng(11)
    u = 3.0 * rng.normal(size=(5, 7, kind.size))
    log_p = kind.log_likelihoods(u, 0.7)
    assert log_p.shape == (5, 7, kind.num_responses)
    assert np.all(log_p <= 0.0)
    np.testing.assert_allclose(np.exp(log_p).sum(axis=-1), 1.0, rtol=1e-12)


@pytest.mark.parametrize("kind", [Preference(2), Preference(3), WeakComparison(), FullRanking(3)],
                         ids=repr)
def test_chosen_log_likelihoods_pick_each_slates_response(kind) -> None:
    rng = np.random.default_rng(12)
    u = rng.normal(size=(4, 6, kind.size))  # (M, n, K)
    responses = rng.integers(kind.num_responses, size=6)  # one per slate, shared by samples
    chosen = kind.chosen_log_likelihoods(u, responses, 0.7)
    log_p = kind.log_likelihoods(u, 0.7)
    assert chosen.shape == (4, 6)
    for m, n in itertools.product(range(4), range(6)):
        assert chosen[m, n] == log_p[m, n, responses[n]]


# --------------------------------------------------------------------------- stability


@pytest.mark.parametrize(
    ("kind", "utilities", "favoured", "delta"),
    [
        (Preference(2), [1e4, -1e4], 0, 1.0),
        (Preference(2), [-1e4, 1e4], 1, 1.0),
        (Preference(2), [1e4, 1e4 - 50.0], 0, 1.0),
        (Preference(3), [-1e4, 1e4, 0.0], 1, 1.0),
        (Preference(3), [1e4, 1e4 - 100.0, -1e4], 0, 1.0),
        (WeakComparison(), [1e4, -1e4], 0, 0.5),
        (WeakComparison(), [-1e4, 1e4], 1, 0.5),
        (WeakComparison(), [1e4, 1e4], EQUAL, 1e4),  # huge δ: "equal" is certain
        (FullRanking(3), [1e4, -1e4, 0.0], (0, 2, 1), 1.0),
        (FullRanking(3), [-1e4, -1e4 + 100.0, 1e4], (2, 1, 0), 1.0),
    ],
)
def test_stable_for_huge_utilities(kind, utilities, favoured, delta) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            log_p = kind.log_likelihoods(np.array(utilities), delta)
    assert not np.any(np.isnan(log_p))
    assert np.all(log_p <= 0.0)
    p = np.exp(log_p)
    assert np.all(np.isfinite(p))
    best = kind.response_index(favoured)
    assert p[best] == pytest.approx(1.0, abs=1e-12)
    assert p.sum() == pytest.approx(1.0, abs=1e-12)


def test_large_utilities_keep_their_differences() -> None:
    # Shift invariance at |u| = 1e4: (1e4, 1e4 + 1) is exactly (0, 1).
    with np.errstate(over="raise", invalid="raise"):
        pair = np.exp(Preference(2).log_likelihoods(np.array([1e4, 1e4 + 1.0])))
        triple = np.exp(Preference(3).log_likelihoods(np.array([1e4 + 0.5, 1e4 - 0.2, 1e4 + 1.3])))
        weak = np.exp(WeakComparison().log_likelihoods(np.array([-1e4 + 1.0, -1e4]), 0.5))
    np.testing.assert_allclose(pair, [1 / (1 + math.e), math.e / (1 + math.e)], rtol=1e-9)
    np.testing.assert_allclose(triple, _probabilities(Preference(3), [0.5, -0.2, 1.3]), rtol=1e-9)
    np.testing.assert_allclose(weak, _probabilities(WeakComparison(), [1.0, 0.0], 0.5), rtol=1e-9)


@pytest.mark.parametrize("gap", [700.0, 712.0, 740.0, 800.0])
def test_rankings_with_members_far_below_the_best_are_exact(gap) -> None:
    # A subset 708–745 below the slate's best has a subnormal sum of exponentials (a few
    # bits): the shift per subset must take over before the sum reaches 0.
    kind = FullRanking(3)
    u = np.array([0.0, -gap, -gap - 1.3])
    np.testing.assert_allclose(kind.log_likelihoods(u), kind._exact_log_likelihoods(u),
                               rtol=1e-14, atol=1e-12)


def test_vanishing_probabilities_have_finite_logs() -> None:
    # P(second) = σ(−2e4): far below the smallest double, but its log is exactly −2e4.
    log_p = Preference(2).log_likelihoods(np.array([1e4, -1e4]))
    assert log_p[1] == pytest.approx(-2e4, rel=1e-12)
    log_p = WeakComparison().log_likelihoods(np.array([1e4, -1e4]), 0.5)
    assert log_p[1] == pytest.approx(-(0.5 + 2e4), rel=1e-12)


# --------------------------------------------------------------------------- responses


@pytest.mark.parametrize("size", [2, 3, 4])
def test_preference_responses(size: int) -> None:
    kind = Preference(size)
    assert kind.responses == list(range(size))
    for r in range(size):
        assert kind.response_index(r) == r
        assert kind.response_index(np.int64(r)) == r
        assert kind.response_index(np.int32(r)) == r
        assert kind.answer(r) == r


@pytest.mark.parametrize("answer", [-1, 3, 1.0, True, False, "0", None, np.float64(1.0)])
def test_preference_rejects_bad_answers(answer) -> None:
    with pytest.raises(ValueError, match="answer"):
        Preference(3).response_index(answer)


def test_weak_comparison_responses() -> None:
    kind = WeakComparison()
    assert EQUAL == "equal"
    assert prefgym.EQUAL is EQUAL
    assert kind.responses == [0, 1, EQUAL]
    assert kind.response_index(0) == 0
    assert kind.response_index(1) == 1
    assert kind.response_index(np.int64(1)) == 1
    assert kind.response_index(EQUAL) == 2
    assert kind.response_index("equal") == 2
    assert [kind.answer(i) for i in range(3)] == [0, 1, "equal"]


@pytest.mark.parametrize("answer", [2, -1, "EQUAL", "eq", True, 0.0, None, "0"])
def test_weak_comparison_rejects_bad_answers(answer) -> None:
    with pytest.raises(ValueError, match="answer"):
        WeakComparison().response_index(answer)


def test_full_ranking_response_indices() -> None:
    kind = FullRanking(3)
    for i, order in enumerate(itertools.permutations(range(3))):
        assert kind.response_index(order) == i
        assert kind.response_index(list(order)) == i
        assert kind.response_index(np.array(order)) == i
        assert kind.answer(i) == order


@pytest.mark.parametrize(
    "answer",
    [
        # The reference APReL accepted [0, 0, 0] (it never checked that a ranking is a
        # permutation); prefgym must reject it.
        [0, 0, 0],
        [0, 1],
        [0, 1, 3],
        [0, 1, 2, 3],
        [0.0, 1.0, 2.0],
        [True, False, 2],
        "012",
        b"012",
        0,
        None,
    ],
)
def test_full_ranking_rejects_bad_answers(answer) -> None:
    with pytest.raises(ValueError, match="answer"):
        FullRanking(3).response_index(answer)


@pytest.mark.parametrize("kind", [Preference(2), WeakComparison(), FullRanking(3)], ids=repr)
def test_answers_round_trip_and_bad_indices_are_refused(kind) -> None:
    for index in range(kind.num_responses):
        assert kind.response_index(kind.answer(index)) == index
        assert kind.answer(np.intp(index)) == kind.answer(index)
    for bad in (-1, kind.num_responses, True, 1.0, "0"):  # −1 read as the last answer
        with pytest.raises(ValueError, match=f"^index: expected a response index in "
                                             f"0..{kind.num_responses - 1}"):
            kind.answer(bad)


def test_a_demonstrations_index_is_checked() -> None:
    from prefgym.queries import Demonstration

    assert Demonstration(np.ones(2), 3).index == 3 and Demonstration(np.ones(2)).index is None
    for bad, error in ((-3, ValueError), ("a", TypeError), (1.5, TypeError), (True, TypeError)):
        with pytest.raises(error, match="^index: expected the trajectory's index"):
            Demonstration(np.ones(2), bad)  # a wrong type was a ValueError, as -3 is


# --------------------------------------------------------------------------- construction


@pytest.mark.parametrize(
    ("name", "size", "cls"),
    [("preference", 3, Preference), ("weak", 2, WeakComparison), ("ranking", 4, FullRanking)],
)
def test_make_query_type(name: str, size: int, cls) -> None:
    kind = make_query_type(name, size)
    assert type(kind) is cls
    assert kind.size == size
    assert kind.name == name
    assert make_query_type(kind) is kind


def test_make_query_type_unknown_name_lists_valid_ones() -> None:
    with pytest.raises(ValueError, match="query_type") as caught:
        make_query_type("pairwise", 2)
    message = str(caught.value)
    for valid in ("preference", "weak", "ranking"):
        assert valid in message


def test_query_type_equality() -> None:
    assert Preference(2) == Preference(2)
    assert Preference(2) != Preference(3)
    assert Preference(2) != FullRanking(2)
    assert hash(Preference(3)) == hash(Preference(3))


@pytest.mark.parametrize(
    ("factory", "size"),
    [(WeakComparison, 3), (WeakComparison, 1), (Preference, 1), (Preference, 0),
     (FullRanking, 7), (FullRanking, 1)],
)
def test_bad_sizes(factory, size: int) -> None:
    with pytest.raises(ValueError, match="size"):
        factory(size)


def test_size_must_be_an_integer() -> None:
    with pytest.raises(TypeError, match="size"):
        Preference(2.0)


# --------------------------------------------------------------------------- Query


@pytest.fixture
def pool() -> TrajectorySet:
    features = np.arange(15, dtype=float).reshape(5, 3)
    steps = np.stack([features / 2, features / 2], axis=1)
    return TrajectorySet(features, step_features=steps)


def test_query_from_pool(pool: TrajectorySet) -> None:
    query = Query.from_pool(Preference(3), [4, 0, 2], pool)
    assert query.slate == (4, 0, 2)
    assert all(type(i) is int for i in query.slate)
    np.testing.assert_array_equal(query.features, pool.features[[4, 0, 2]])
    np.testing.assert_array_equal(query.step_features, pool.step_features[[4, 0, 2]])
    with pytest.raises(ValueError, match="read-only"):
        query.features[0, 0] = 1.0


def test_query_from_pool_numpy_indices(pool: TrajectorySet) -> None:
    query = Query.from_pool(WeakComparison(), np.array([3, 1]), pool)
    assert query.slate == (3, 1)


@pytest.mark.parametrize("slate", [[1, 1], [2, 2, 0]])
def test_query_rejects_duplicate_slate(pool: TrajectorySet, slate) -> None:
    # A query must never show one trajectory twice.
    with pytest.raises(ValueError, match="slate"):
        Query.from_pool(Preference(len(slate)), slate, pool)


@pytest.mark.parametrize("slate", [[0, 5], [-1, 2], [0, 100]])
def test_query_rejects_out_of_range(pool: TrajectorySet, slate) -> None:
    with pytest.raises(ValueError, match="slate"):
        Query.from_pool(Preference(2), slate, pool)


@pytest.mark.parametrize("slate", [[0], [0, 1, 2], [[0, 1]], [0.0, 1.0], [True, False]])
def test_query_rejects_wrong_count_or_kind(pool: TrajectorySet, slate) -> None:
    with pytest.raises(ValueError, match="slate"):
        Query.from_pool(Preference(2), slate, pool)


def test_query_rejects_slate_larger_than_pool() -> None:
    small = TrajectorySet(np.eye(2))
    with pytest.raises(ValueError, match="slate"):
        Query.from_pool(Preference(3), [0, 1, 2], small)


@pytest.mark.parametrize("size, error", [
    (3, ValueError), (1, ValueError), (None, TypeError), ("2", TypeError), (True, TypeError),
    (np.array([2, 2]), TypeError), (np.ones((2, 3)), TypeError),  # wrong types: ValueErrors
])
def test_weak_comparison_names_a_bad_size(size, error) -> None:
    # an array was "The truth value of an array with more than one element is ambiguous"
    with pytest.raises(error, match="^size: a weak comparison compares exactly 2"):
        WeakComparison(size)
    assert WeakComparison(np.int64(2)).size == 2


@pytest.mark.parametrize("slate", [3, 2.5, True, "x", "01", b"\x00\x01", [0, "1"], [0.0, 1.0],
                                   [True, 2], np.ones((2, 3)), [np.array([0, 1]), 1]])
def test_query_names_a_slate_that_is_not_indices(slate) -> None:
    # an int was "'int' object is not iterable", an array "unhashable type: 'numpy.ndarray'";
    # then a ValueError for a wrong type, and bytes were taken as indices
    with pytest.raises(TypeError, match="^slate: expected 2 distinct pool indices ≥ 0, one per "
                                        r"row of features \(integers\), got "):
        Query(Preference(2), np.ones((2, 3)), slate)
    assert Query(Preference(2), np.ones((2, 3)), np.array([3, 1])).slate == (3, 1)


def test_query_from_pool_needs_a_pool() -> None:
    with pytest.raises(TypeError, match="pool"):
        Query.from_pool(Preference(2), [0, 1], np.eye(3))


@pytest.mark.parametrize("rows", [1, 3])
def test_query_rejects_wrong_number_of_rows(rows: int) -> None:
    with pytest.raises(ValueError, match="features"):
        Query(Preference(2), np.ones((rows, 3)))


def test_query_rejects_non_finite_features() -> None:
    with pytest.raises(ValueError, match="features"):
        Query(Preference(2), np.array([[0.0, np.nan], [1.0, 2.0]]))


def test_query_rejects_non_query_type() -> None:
    with pytest.raises(TypeError, match="query_type"):
        Query("preference", np.ones((2, 3)))


def test_query_likelihood_via_features() -> None:
    # u = β·w·φ with w = (1, 0), β = 1 reproduces the hand-computed pair above.
    query = Query(Preference(2), np.array([[1.0, 5.0], [0.0, -5.0]]))
    u = query.features @ np.array([1.0, 0.0])
    p = _probabilities(query.query_type, u)
    assert p[0] == pytest.approx(math.e / (math.e + 1.0), rel=1e-12)


def test_query_from_pool_rejects_non_query_type(pool: TrajectorySet) -> None:
    with pytest.raises(TypeError, match="query_type"):
        Query.from_pool("preference", [0, 1], pool)


def test_a_query_checks_the_slate_it_names():
    # the optimizer leaves a belief's asked slates out by them: (5, 5, 9) for a pair was kept
    with pytest.raises(ValueError, match="slate: expected 2 distinct pool indices"):
        Query(Preference(2), np.eye(2), slate=(5, 5, 9))
    with pytest.raises(ValueError, match="slate: "):
        Query(Preference(2), np.eye(2), slate=(3, 3))
    assert Query(Preference(2), np.eye(2), slate=(np.int64(4), 1)).slate == (4, 1)
    with pytest.raises(ValueError, match="features: contains NaN"):
        prefgym.SoftmaxUser(np.ones(2)).reward([[np.nan, 1.0]])


@pytest.mark.parametrize("kind, utilities", [
    (Preference(3), np.array([[0.0, 1.0, 2.0], [5.0, 0.0, 0.0]])),
    (Preference(2), np.array([[0.0, 3.0], [1.0, 0.0]])),
    (WeakComparison(), np.array([[0.0, 3.0], [1.0, 0.0]])),
    (FullRanking(3), np.array([[0.0, 1.0, 2.0], [5.0, 0.0, 0.0]]))])
def test_response_indices_out_of_range_are_refused(kind, utilities):
    # Preference(3) read slate 1's entry for response 3 of slate 0; −1 meant the last answer;
    # WeakComparison took any other index as "equal"
    for bad in (np.array([kind.num_responses, 0]), np.array([-1, 0]), np.array([0.5, 0.0])):
        with pytest.raises(ValueError, match="responses: expected response indices"):
            kind.chosen_log_likelihoods(utilities, bad)
        with pytest.raises(ValueError, match="responses: expected response indices"):
            kind.log_likelihood_derivatives(utilities, bad)
