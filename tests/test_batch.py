"""Batch methods: query distances and the diverse-batch selectors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.special import xlogy

import prefgym.batch as batch
from prefgym.acquisition import mutual_information
from prefgym.batch import (
    BATCH_METHODS,
    BatchCandidates,
    boundary_medoids,
    dpp,
    greedy,
    joint_information,
    medoids,
    query_distances,
    successive_elimination,
    top_indices,
)
from prefgym.beliefs import ParticleBelief
from prefgym.queries import Preference, WeakComparison


def _candidates(scores: np.ndarray, slates: np.ndarray, seed: int = 0) -> BatchCandidates:
    """The candidates as a batch method sees them, under a particle belief over their d."""
    belief = ParticleBelief(slates.shape[2], 50, rng=seed)
    return BatchCandidates(scores, slates, belief, Preference(slates.shape[1]))


def _pairs_from_psi(psi: np.ndarray, seed: int = 0) -> np.ndarray:
    """Pair slates (B, 2, d) with φ_a − φ_b = ψ (φ_b random: distances must not depend on it)."""
    base = np.random.default_rng(seed).normal(size=psi.shape)
    return np.stack([base + psi, base], axis=1)


# --------------------------------------------------------------------------- query_distances


def test_top_indices_break_ties_by_index() -> None:
    # argpartition took any members of the tie at the cut ([268, 279, 280] here)
    np.testing.assert_array_equal(top_indices(np.array([1.0] * 5 + [0.0] * 3 + [1.0] * 400), 3),
                                  [0, 1, 2])
    rng = np.random.default_rng(0)
    for _ in range(300):
        scores = rng.integers(0, 4, size=int(rng.integers(2, 60))).astype(float)
        scores[rng.random(scores.size) < 0.1] = -np.inf
        count = int(rng.integers(1, scores.size + 1))
        np.testing.assert_array_equal(top_indices(scores, count),
                                      np.argsort(-scores, kind="stable")[:count])


def test_swapped_pair_is_at_distance_zero() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=3), rng.normal(size=3)
    slates = np.stack([np.stack([a, b]), np.stack([b, a])])
    distances = query_distances(slates)
    assert distances.shape == (2, 2)
    np.testing.assert_allclose(distances, 0.0, atol=1e-12)


def test_pair_distance_formula_against_loop() -> None:
    rng = np.random.default_rng(1)
    slates = rng.normal(size=(12, 2, 4))
    distances = query_distances(slates)
    psi = slates[:, 0] - slates[:, 1]
    for i, j in itertools.product(range(12), repeat=2):
        expected = min(np.linalg.norm(psi[i] - psi[j]), np.linalg.norm(psi[i] + psi[j]))
        assert distances[i, j] == pytest.approx(expected / math.sqrt(2.0), abs=1e-12)


def test_pair_distance_hand_computed() -> None:
    # ψ_0 = (1, 0), ψ_1 = (0, 2): ‖ψ0 − ψ1‖ = ‖ψ0 + ψ1‖ = √5 → distance √5/√2.
    # ψ_2 = (−3, 0) ≅ (3, 0): distance to ψ_0 is ‖(1,0) + (−3,0)‖/√2 = 2/√2.
    slates = np.array(
        [
            [[1.0, 0.0], [0.0, 0.0]],
            [[5.0, 5.0], [5.0, 3.0]],
            [[-1.0, 1.0], [2.0, 1.0]],
        ]
    )
    distances = query_distances(slates)
    assert distances[0, 1] == pytest.approx(math.sqrt(5.0 / 2.0), rel=1e-12)
    assert distances[0, 2] == pytest.approx(2.0 / math.sqrt(2.0), rel=1e-12)
    assert distances[1, 2] == pytest.approx(math.sqrt(13.0) / math.sqrt(2.0), rel=1e-12)


@pytest.mark.parametrize("size", [2, 3])
def test_distances_symmetric_zero_diagonal(size: int) -> None:
    slates = np.random.default_rng(2).normal(size=(15, size, 3))
    distances = query_distances(slates)
    assert distances.shape == (15, 15)
    np.testing.assert_array_equal(np.diag(distances), 0.0)
    np.testing.assert_allclose(distances, distances.T, atol=1e-12)
    off = distances[~np.eye(15, dtype=bool)]
    assert np.all(off > 0.0)


def test_triple_permutations_at_distance_zero() -> None:
    slate = np.random.default_rng(3).normal(size=(3, 3))
    slates = np.stack([slate[list(order)] for order in itertools.permutations(range(3))])
    np.testing.assert_allclose(query_distances(slates), 0.0, atol=1e-12)


def test_triple_distance_against_brute_force() -> None:
    slates = np.random.default_rng(4).normal(size=(8, 3, 2))
    centred = slates - slates.mean(axis=1, keepdims=True)
    distances = query_distances(slates)
    for i, j in itertools.product(range(8), repeat=2):
        expected = min(
            np.linalg.norm(centred[i] - centred[j][list(order)])
            for order in itertools.permutations(range(3))
        )
        assert distances[i, j] == pytest.approx(expected, abs=1e-9)


def test_distance_ignores_a_common_shift() -> None:
    slates = np.random.default_rng(5).normal(size=(2, 3, 2))
    shifted = slates.copy()
    shifted[1] += np.array([7.0, -3.0])  # the same vector added to every member
    both = np.stack([slates[1], shifted[1]])
    np.testing.assert_allclose(query_distances(both), 0.0, atol=1e-12)


@pytest.mark.parametrize("exponent", [-600, 600])
def test_distances_of_features_far_from_unit_scale(exponent: int) -> None:
    # ~1e±180: the squared differences overflowed to inf (every distance inf) or underflowed
    # to 0; scaled by a power of two, the distances are the unscaled ones, scaled, bit for bit
    slates = np.random.default_rng(6).normal(size=(8, 2, 3))
    np.testing.assert_array_equal(query_distances(np.ldexp(slates, exponent)),
                                  np.ldexp(query_distances(slates), exponent))


@pytest.mark.parametrize("name", ["medoids", "successive_elimination", "dpp"])
def test_diversity_methods_do_not_depend_on_the_feature_scale(name: str) -> None:
    # at 1e160 successive elimination kept all 12 (every distance inf), medoids raised
    # "argmin of an empty sequence" and dpp's kernel was NaN
    rng = np.random.default_rng(7)
    scores, slates = rng.random(12), rng.normal(size=(12, 2, 3))
    chosen = BATCH_METHODS[name](_candidates(scores, slates), 3)
    assert len(chosen) == 3
    for scale in (1e-170, 1e160):
        np.testing.assert_array_equal(BATCH_METHODS[name](_candidates(scores, slates * scale), 3),
                                      chosen)


def test_dpp_does_not_depend_on_the_score_scale() -> None:
    # regret's scores grow with the utilities: at 1e160 the kernel s_i·s_j overflowed
    rng = np.random.default_rng(8)
    scores, slates = rng.random(12), rng.normal(size=(12, 2, 3))
    chosen = dpp(scores, slates, 4)
    np.testing.assert_array_equal(dpp(scores * 2.0**540, slates, 4), chosen)


# --------------------------------------------------------------------------- every method


@pytest.mark.parametrize("name", sorted(BATCH_METHODS))
@pytest.mark.parametrize("slate_size", [2, 3])
@pytest.mark.parametrize("size", [1, 5, 12])
def test_methods_return_distinct_valid_indices(name: str, slate_size: int, size: int) -> None:
    rng = np.random.default_rng(10 + slate_size)
    scores = rng.random(40)
    slates = rng.normal(size=(40, slate_size, 3))
    candidates = _candidates(scores, slates)
    chosen = np.asarray(BATCH_METHODS[name](candidates, size))
    assert chosen.shape == (size,)
    assert np.issubdtype(chosen.dtype, np.integer)
    assert len(set(chosen.tolist())) == size
    assert np.all((chosen >= 0) & (chosen < 40))
    # Deterministic: the same input gives the same batch.
    np.testing.assert_array_equal(BATCH_METHODS[name](candidates, size), chosen)


def test_batch_methods_registry() -> None:
    assert set(BATCH_METHODS) == {
        "greedy", "medoids", "boundary_medoids", "successive_elimination", "dpp",
        "joint_information"}


@pytest.mark.parametrize("name", ["medoids", "boundary_medoids"])
def test_medoids_with_duplicate_queries(name: str) -> None:
    # Six candidates but only two distinct queries (ψ = (1, 0, 0) and ψ = (0, 1, 0)).
    psi = np.array([[1.0, 0.0, 0.0]] * 3 + [[0.0, 1.0, 0.0]] * 3)
    slates = _pairs_from_psi(psi)
    chosen = BATCH_METHODS[name](_candidates(np.arange(6.0), slates), 3)
    assert len(set(np.asarray(chosen).tolist())) == 3
    # Both distinct queries are represented.
    assert {int(i) // 3 for i in chosen} == {0, 1}


# --------------------------------------------------------------------------- greedy


def test_greedy_top_scores_descending() -> None:
    rng = np.random.default_rng(20)
    scores = rng.random(50)
    slates = rng.normal(size=(50, 2, 3))
    chosen = greedy(scores, slates, 7)
    np.testing.assert_array_equal(chosen, np.argsort(-scores)[:7])
    assert np.all(np.diff(scores[chosen]) < 0)
    assert set(scores[chosen]) == set(np.sort(scores)[-7:])


def test_greedy_hand_made_and_ties() -> None:
    scores = np.array([0.1, 0.9, 0.5, 0.9, 0.7])
    slates = np.zeros((5, 2, 1))
    np.testing.assert_array_equal(greedy(scores, slates, 3), [1, 3, 4])
    np.testing.assert_array_equal(greedy(scores, slates, 5), [1, 3, 4, 2, 0])


# --------------------------------------------------------------------------- successive elimination


def test_successive_elimination_hand_made() -> None:
    # 1-D-like embeddings ψ = (x, 0): x = 0, 0.05, 3, 7, 7.5 (ψ and −ψ are the same query,
    # and all x ≥ 0, so the query distance is |x_i − x_j|/√2).
    x = np.array([0.0, 0.05, 3.0, 7.0, 7.5])
    psi = np.stack([x, np.zeros(5)], axis=1)
    slates = _pairs_from_psi(psi, seed=21)
    scores = np.array([0.9, 0.8, 0.1, 0.6, 0.7])
    # Closest pair (0, 1) → drop 1 (0.8 < 0.9); then (3, 4) → drop 3 (0.6 < 0.7).
    np.testing.assert_array_equal(successive_elimination(scores, slates, 3), [0, 2, 4])
    # One more step: closest remaining is (0, 2) at 3 (vs (2, 4) at 4.5) → drop 2.
    np.testing.assert_array_equal(successive_elimination(scores, slates, 2), [0, 4])
    # Greedy would keep the near-duplicate pair 0 and 1.
    np.testing.assert_array_equal(np.sort(greedy(scores, slates, 3)), [0, 1, 4])


def test_successive_elimination_drops_lower_of_reversed_pair() -> None:
    rng = np.random.default_rng(22)
    slates = rng.normal(size=(6, 2, 3))
    slates[5] = slates[2][::-1]  # (b, a) duplicates (a, b) exactly
    scores = np.array([0.5, 0.4, 0.3, 0.6, 0.2, 0.35])
    chosen = successive_elimination(scores, slates, 5)
    np.testing.assert_array_equal(chosen, [0, 1, 3, 4, 5])  # 2 scored lower than 5


def test_successive_elimination_keeps_everything_when_size_is_large() -> None:
    slates = np.random.default_rng(23).normal(size=(4, 2, 2))
    np.testing.assert_array_equal(successive_elimination(np.ones(4), slates, 4), [0, 1, 2, 3])


# --------------------------------------------------------------------------- medoids


def _three_clusters(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    centres = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]])
    labels = np.repeat(np.arange(3), [8, 10, 12])
    psi = centres[labels] + 0.3 * rng.normal(size=(30, 3))
    order = rng.permutation(30)
    return _pairs_from_psi(psi[order], seed=seed), labels[order]


def test_medoids_one_per_cluster() -> None:
    slates, labels = _three_clusters(30)
    scores = np.random.default_rng(31).random(30)
    chosen = medoids(scores, slates, 3)
    assert sorted(labels[chosen].tolist()) == [0, 1, 2]
    # Each is the medoid of its cluster: it minimises the summed distance within the cluster.
    distances = query_distances(slates)
    for index in chosen:
        members = np.flatnonzero(labels == labels[index])
        within = distances[np.ix_(members, members)].sum(axis=1)
        assert index == members[np.argmin(within)]


def test_medoids_one_per_cluster_with_flipped_pairs() -> None:
    # Half the queries of every cluster are shown as (b, a): ψ → −ψ, still the same cluster.
    slates, labels = _three_clusters(32)
    slates[::2] = slates[::2, ::-1]
    chosen = medoids(np.ones(30), slates, 3)
    assert sorted(labels[chosen].tolist()) == [0, 1, 2]


# --------------------------------------------------------------------------- dpp


def test_dpp_prefers_diversity() -> None:
    psi = np.array([[1.0, 0.0], [1.0, 1e-3], [0.0, 1.0]])  # 0 ≈ 1; 2 is distinct
    slates = _pairs_from_psi(psi, seed=40)
    scores = np.array([1.0, 0.99, 0.9])
    chosen = dpp(scores, slates, 2)
    assert chosen[0] == 0  # the best query first
    assert sorted(chosen.tolist()) == [0, 2]
    assert sorted(greedy(scores, slates, 2).tolist()) == [0, 1]


def test_dpp_first_pick_is_the_best_score() -> None:
    rng = np.random.default_rng(41)
    scores = rng.random(30)
    slates = rng.normal(size=(30, 2, 3))
    assert dpp(scores, slates, 4)[0] == int(np.argmax(scores))


def test_dpp_fills_up_when_the_kernel_is_exhausted() -> None:
    # Three copies of one query: after the first pick nothing diverse remains, the rest go
    # to the best-scoring unchosen candidates.
    slates = _pairs_from_psi(np.array([[1.0, 2.0]] * 3), seed=42)
    chosen = dpp(np.array([0.2, 0.5, 0.4]), slates, 3)
    np.testing.assert_array_equal(chosen, [1, 2, 0])


# --------------------------------------------------------------------------- joint information


def _joint_answers(log_probs: np.ndarray, batch: list[int]) -> np.ndarray:
    """P(joint answer | sample) of every joint answer of the batch, by listing them: (M, R^b)."""
    probs = np.exp(log_probs[batch])  # (b, M, R)
    joint = np.ones((probs.shape[1], 1))
    for slot in probs:
        joint = (joint[:, :, None] * slot[:, None, :]).reshape(len(joint), -1)
    return joint


def _joint_entropy(log_probs: np.ndarray, weights: np.ndarray, batch: list[int]) -> float:
    """H(y_batch) in nats."""
    marginal = weights @ _joint_answers(log_probs, batch)
    return float(-xlogy(marginal, marginal).sum())


def _joint_information(log_probs: np.ndarray, weights: np.ndarray, batch: list[int]) -> float:
    """I(w; y_batch) in nats."""
    joint = _joint_answers(log_probs, batch)
    return _joint_entropy(log_probs, weights, batch) + float(weights @ xlogy(joint, joint).sum(1))


def _random_answers(seed: int, count: int = 30, samples: int = 40, responses: int = 2):
    rng = np.random.default_rng(seed)
    log_probs = np.log(rng.dirichlet(np.full(responses, 0.7), size=(count, samples)))
    return log_probs, rng.dirichlet(np.ones(samples))


def test_joint_information_takes_each_slot_by_the_exact_joint_information() -> None:
    log_probs, weights = _random_answers(1)
    chosen = joint_information(log_probs, weights, 4).tolist()
    assert chosen[0] == int(np.argmax(mutual_information(log_probs, weights)))
    for slot in range(1, 4):
        gains = [_joint_information(log_probs, weights, chosen[:slot] + [c])
                 if c not in chosen[:slot] else -np.inf for c in range(len(log_probs))]
        assert chosen[slot] == int(np.argmax(gains))
    # it avoids a copy of its first pick, which adds nothing the first answer did not tell
    doubled = np.concatenate([log_probs, log_probs[chosen[:1]]])
    assert len(log_probs) not in joint_information(doubled, weights, 4).tolist()


def _prefix_entropies(log_probs, weights, prefix):
    """H(y_prefix, y_c) of every candidate c, through joint_information's own steps."""
    probs = np.exp(log_probs)
    by_sample = np.ascontiguousarray(probs.transpose(1, 0, 2))
    likelihoods, shares = np.ones((1, probs.shape[1])), np.ones(1)
    for pick in prefix:
        _, conditionals = batch._joint_entropies(likelihoods, shares, weights, by_sample)
        likelihoods, shares = batch._extended(likelihoods, shares, probs[pick],
                                              conditionals[:, pick])
    return batch._joint_entropies(likelihoods, shares, weights, by_sample)[0], len(shares)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_joint_information_estimates_beyond_the_kept_answers(monkeypatch, seed) -> None:
    # Three answers, six slots: 729 joint answers, exact; kept to 256 by systematic
    # resampling, each candidate's joint entropy is off by a common amount (the slots'
    # own entropy, which no choice changes) and, around it, by at most 10 % of the
    # candidates' spread (6–7 % on these seeds, 3–16 % on 20; keeping the 256 largest
    # shares instead: 8–27 % here, 12 % and 27 % on the first two).
    log_probs, weights = _random_answers(seed, responses=3)
    prefix = list(range(6))
    exact, kept = _prefix_entropies(log_probs, weights, prefix)
    assert kept == 729
    for c in (6, 17):  # every ŷ kept: the listed joint distribution's entropies
        assert exact[c] == pytest.approx(_joint_entropy(log_probs, weights, prefix + [c]),
                                         rel=1e-12)
    monkeypatch.setattr(batch, "JOINT_CONFIGURATIONS", 256)
    estimated, kept = _prefix_entropies(log_probs, weights, prefix)
    assert kept == 256
    error = (estimated - estimated.mean()) - (exact - exact.mean())
    spread = np.ptp(exact[6:])
    assert np.abs(error[6:]).max() <= 0.10 * spread


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_information_beyond_the_kept_answers_ignores_the_order_within_slates(
        monkeypatch, seed) -> None:
    # Weak comparisons, b = 8: 3^8 joint answers, 64 kept. Swapping A and B renames the
    # answers 0 and 1 of a slate; the kept answers must not depend on their names (16 of
    # 20 seeds gave another batch before the shares were sorted).
    monkeypatch.setattr(batch, "JOINT_CONFIGURATIONS", 64)
    rng = np.random.default_rng(seed)
    slates, scores = rng.normal(size=(60, 2, 3)), rng.random(60)
    belief = ParticleBelief(3, 50, rng=seed)
    method = BATCH_METHODS["joint_information"]
    chosen = method(BatchCandidates(scores, slates, belief, WeakComparison()), 8)
    flipped = method(BatchCandidates(scores, slates[:, ::-1], belief, WeakComparison()), 8)
    np.testing.assert_array_equal(np.sort(flipped), np.sort(chosen))


# --------------------------------------------------------------------------- boundary medoids


def _cloud_with_shell(seed: int, dim: int) -> np.ndarray:
    """ψ: a tight interior cloud (30 points) plus 10 points far out (the hull)."""
    rng = np.random.default_rng(seed)
    inner = 0.1 * rng.normal(size=(30, dim))
    outer = rng.normal(size=(10, dim))
    outer *= 5.0 / np.linalg.norm(outer, axis=1, keepdims=True)
    return np.concatenate([inner, outer])[rng.permutation(40)]


@pytest.mark.parametrize("dim", [2, 3])
def test_boundary_medoids_returns_hull_vertices(dim: int) -> None:
    psi = _cloud_with_shell(50 + dim, dim)
    slates = _pairs_from_psi(psi, seed=dim)
    scores = np.random.default_rng(60).random(40)
    vertices = set(ConvexHull(psi).vertices.tolist())
    chosen = boundary_medoids(scores, slates, 4)
    assert len(set(chosen.tolist())) == 4
    assert set(chosen.tolist()) <= vertices
    # Plain medoids picks interior points here, so the check above can tell them apart.
    assert not set(medoids(scores, slates, 4).tolist()) <= vertices


def test_boundary_medoids_collinear_falls_back_to_medoids() -> None:
    x = np.linspace(0.5, 4.0, 20)
    psi = np.stack([x, 2 * x, -x], axis=1)  # every ψ on one line: the hull is flat
    slates = _pairs_from_psi(psi, seed=70)
    scores = np.random.default_rng(71).random(20)
    chosen = boundary_medoids(scores, slates, 3)
    np.testing.assert_array_equal(chosen, medoids(scores, slates, 3))
    assert len(set(chosen.tolist())) == 3


def test_boundary_medoids_high_dimension_falls_back_to_medoids() -> None:
    rng = np.random.default_rng(80)
    slates = rng.normal(size=(40, 2, 12))
    scores = rng.random(40)
    chosen = boundary_medoids(scores, slates, 5)
    np.testing.assert_array_equal(chosen, medoids(scores, slates, 5))
    assert len(set(chosen.tolist())) == 5


def test_boundary_medoids_too_few_points_or_vertices() -> None:
    # 3 points in d = 3: no hull can be built (needs d + 2) — falls back.
    slates = np.random.default_rng(81).normal(size=(3, 2, 3))
    np.testing.assert_array_equal(
        boundary_medoids(np.ones(3), slates, 2), medoids(np.ones(3), slates, 2)
    )
    # A square (4 hull vertices) with interior points, asked for 6: falls back as well.
    psi = np.array([[2.0, 2.0], [2.0, -2.0], [-2.0, 2.0], [-2.0, -2.0]]
                   + [[0.1 * i, 0.05 * i] for i in range(1, 7)])
    pairs = _pairs_from_psi(psi, seed=82)
    np.testing.assert_array_equal(
        boundary_medoids(np.ones(10), pairs, 6), medoids(np.ones(10), pairs, 6)
    )


def test_boundary_medoids_uses_the_hull_for_triples() -> None:
    # K = 3, d = 2: the centred slates live in a 4-dimensional space. The slates of the
    # outer shell are far from every centre, the inner ones close: only outer ones are picked.
    rng = np.random.default_rng(90)
    coords = _cloud_with_shell(91, 4).reshape(40, 2, 2)
    slates = np.concatenate([coords, -coords.sum(axis=1, keepdims=True)], axis=1)
    slates += rng.normal(size=(40, 1, 2))  # a common shift per slate changes nothing
    outer = set(np.flatnonzero(np.linalg.norm(coords.reshape(40, 4), axis=1) > 1).tolist())
    scores = rng.random(40)
    chosen = boundary_medoids(scores, slates, 4)
    assert len(set(chosen.tolist())) == 4 and set(chosen.tolist()) <= outer
    assert not set(medoids(scores, slates, 4).tolist()) <= outer


@pytest.mark.parametrize("name", sorted(BATCH_METHODS))
@pytest.mark.parametrize("slate_size, dim", [(2, 3), (2, 5), (3, 2)])
def test_every_method_ignores_the_order_within_slates(name: str, slate_size: int,
                                                      dim: int) -> None:
    # Seed 11, 100 random pairs in d = 3, b = 5 once gave [12, 50, 58, 59, 86] for
    # boundary_medoids and [1, 21, 38, 58, 59] after flipping half of the pairs.
    rng = np.random.default_rng(11)
    slates = rng.normal(size=(100, slate_size, dim))
    scores = rng.random(100)
    reordered = np.stack([slate[rng.permutation(slate_size)] for slate in slates])
    assert not np.array_equal(reordered, slates)
    method = BATCH_METHODS[name]
    np.testing.assert_array_equal(np.sort(method(_candidates(scores, reordered), 5)),
                                  np.sort(method(_candidates(scores, slates), 5)))


@pytest.mark.parametrize("name", sorted(BATCH_METHODS))
@pytest.mark.parametrize("seed", range(8))
def test_every_method_ignores_the_order_within_slates_of_repeated_queries(name: str,
                                                                          seed: int) -> None:
    # A pool with duplicate trajectories holds equal queries: ‖x‖² + ‖y‖² − 2⟨x, y⟩ put
    # them ~1e-8 apart, rounding that changed with the order within slates, and with it the
    # medoids (boundary medoids chose other queries 154 times in 40 seeds)
    rng = np.random.default_rng(seed)
    pool = rng.normal(size=(12, 3))
    pool[11], pool[10] = pool[0], pool[3]
    pairs = np.array(list(itertools.combinations(range(12), 2)))
    slates, scores = pool[pairs], rng.random(len(pairs))
    flipped = slates[:, ::-1]
    distances = query_distances(slates)
    np.testing.assert_array_equal(query_distances(flipped), distances)
    same = [i for i, (a, b) in enumerate(pairs.tolist()) if (a, b) in ((0, 3), (3, 11), (10, 11))]
    assert np.all(distances[np.ix_(same, same)] == 0.0)  # one query, three ways
    method = BATCH_METHODS[name]
    np.testing.assert_array_equal(np.sort(method(_candidates(scores, flipped), 10)),
                                  np.sort(method(_candidates(scores, slates), 10)))


@pytest.mark.parametrize("seed", [1, 9])
def test_boundary_medoids_ignores_the_order_within_slates_that_share_members(seed: int) -> None:
    # Every triple of 8 trajectories in d = 3: slates sharing members put many orbit points
    # nearly on one facet, and Qhull's merges there followed the order of its input points
    # (seed 1 chose [3, 15, 16, 28], and [2, 5, 37, 51] with the slates reordered)
    rng = np.random.default_rng(seed)
    pool = rng.normal(size=(8, 3))
    slates = pool[np.array(list(itertools.combinations(range(8), 3)))]
    scores = rng.random(len(slates))
    reordered = np.stack([slate[rng.permutation(3)] for slate in slates])
    chosen = np.sort(boundary_medoids(scores, slates, 4))
    np.testing.assert_array_equal(np.sort(boundary_medoids(scores, reordered, 4)), chosen)
    rows = rng.permutation(len(slates))  # and in another order of the candidates
    np.testing.assert_array_equal(np.sort(rows[boundary_medoids(scores[rows], slates[rows], 4)]),
                                  chosen)
