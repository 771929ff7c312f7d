"""How well a belief has learned the person's reward.

- :func:`alignment` — Σ_m π_m cos(w_m, w*), the reference's metric (1 is perfect).
- :func:`mean_cosine` — cosine between the belief's mean estimate and w*.
- :func:`answer_log_likelihood`, :func:`answer_accuracy` — how well the belief predicts
  held-out answers.
- :func:`normalized_regret` — reward lost by the trajectory the estimate would pick.

Metrics for any reward, linear or not (a :class:`~prefgym.users.FunctionUser`'s, whose true
rewards ``R*`` of the pool are ``user.reward(pool.features)``), and any
:class:`~prefgym.beliefs.UtilityBelief`:

- :func:`mean_utilities` — the belief's mean utility Σ_m π_m u_m(φ) of each trajectory.
- :func:`kendall_tau`, :func:`spearman_rho` — how well the belief's mean utility ranks the
  pool as ``R*`` does (Kendall's τ-b, Spearman's ρ; 1 is the same order); the stacked
  :func:`kendall_taus`, :func:`spearman_rhos` compute them for E rows at once.
- :func:`utility_regret` — reward lost by the trajectory the belief's mean utility ranks best,
  normalised like :func:`normalized_regret`; :func:`regrets` for E rows of estimates at once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.special import logsumexp
from scipy.stats import kendalltau, rankdata

from prefgym._validation import as_feature_matrix, as_unit_vector, as_vector
from prefgym.acquisition import predictive
from prefgym.beliefs import (
    Belief,
    UtilityBelief,
    mean_directions,
    row_dots,
    sample_log_likelihoods,
)
from prefgym.queries import Query, QueryType
from prefgym.trajectories import TrajectorySet


def _check_belief(belief: Any) -> Belief:
    if not isinstance(belief, Belief):
        raise TypeError("belief: expected a belief over reward weights (ParticleBelief, "
                        "MCMCBelief): alignment compares weight samples with w*")
    return belief


def _check_utility_belief(belief: Any) -> UtilityBelief:
    if not isinstance(belief, UtilityBelief):
        raise TypeError("belief: expected a prefgym belief (utilities, weights, update, ...)")
    return belief


def alignments(samples: np.ndarray, weights: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """:func:`alignment` of each of E beliefs with its unit ``truths`` (E, d):
    Σ π_m cos(w_m, w*), shape (E,)."""
    cosines = np.matmul(samples, truths[..., None])  # (E, M, 1)
    return np.matmul(weights[:, None, :], cosines)[:, 0, 0]


def mean_cosines(samples: np.ndarray, weights: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """:func:`mean_cosine` of each of E beliefs (samples (E, M, d), weights (E, M)), shape (E,)."""
    return row_dots(mean_directions(samples, weights), truths)


def alignment(belief: Belief, true_weights: Any) -> float:
    """Weighted mean cosine similarity of the samples with ``true_weights`` (d,)."""
    belief = _check_belief(belief)
    truth = as_unit_vector(true_weights, "true_weights", belief.dim)
    return float(alignments(belief.samples[None], belief.weights[None], truth[None])[0])


def mean_cosine(belief: Belief, true_weights: Any) -> float:
    """Cosine similarity of the belief's mean direction with ``true_weights`` (d,)."""
    belief = _check_belief(belief)
    truth = as_unit_vector(true_weights, "true_weights", belief.dim)
    return float(mean_cosines(belief.samples[None], belief.weights[None], truth[None])[0])


def _check_answers(belief: UtilityBelief, queries: Sequence[Query],
                   answers: Sequence[Any]) -> None:
    for name, values in (("queries", queries), ("answers", answers)):
        if (isinstance(values, str | bytes | Mapping) or not hasattr(values, "__len__")
                or not hasattr(values, "__getitem__")):  # len() or answers[i] failed
            raise TypeError(f"{name}: expected a sequence (a list), got "
                            f"{type(values).__name__}")
    # the queries first: none, or an array of numbers, was "answers: expected one answer
    # per query (0)" for one answer
    if len(queries) == 0:
        raise ValueError("queries: expected at least one held-out query")
    for query in queries:
        if not isinstance(query, Query):
            raise TypeError(f"queries: expected prefgym Query objects, got "
                            f"{type(query).__name__}")
        dim = getattr(belief, "dim", query.features.shape[1])  # a duck-typed belief: unchecked
        if query.features.shape[1] != dim:
            raise ValueError(f"queries: features have d = {query.features.shape[1]}, the "
                             f"belief d = {dim}")
    if len(queries) != len(answers):
        raise ValueError(f"answers: expected one answer per query ({len(queries)}), "
                         f"got {len(answers)}")


def answer_log_likelihood(
    belief: Belief, queries: Sequence[Query], answers: Sequence[Any]
) -> float:
    """Mean log predictive probability (nats) of held-out ``answers`` to ``queries``."""
    belief = _check_utility_belief(belief)
    _check_answers(belief, queries, answers)
    total = 0.0
    with np.errstate(divide="ignore"):  # a zero weight is log 0 = −inf: no term
        log_weights = np.log(belief.weights)
    for query, answer in zip(queries, answers, strict=True):
        response = query.query_type.response_index(answer)
        log_probs = sample_log_likelihoods(belief, query)[:, response]
        # in log space: the predictive probability itself underflows for |u| in the hundreds
        total += float(logsumexp(log_weights + log_probs))
    return total / len(queries)


def predicted_hits(belief: Any, query_type: QueryType, features: np.ndarray,
                   responses: np.ndarray) -> np.ndarray:
    """Whether the belief's most probable answer is the given one, for n slates of one
    query type at once: features (n, K, d), responses (n,) → booleans (n,). The belief is
    anything with ``utilities``, ``weights`` and ``delta``."""
    utilities = np.moveaxis(belief.utilities(features), -1, 1)  # (n, M, K)
    log_probs = query_type.log_likelihoods(utilities, belief.delta)
    return np.argmax(predictive(log_probs, belief.weights), axis=1) == responses


def answer_accuracy(belief: Belief, queries: Sequence[Query], answers: Sequence[Any]) -> float:
    """Fraction of held-out ``answers`` that equal the belief's most probable answer (any
    object with ``utilities``, ``weights`` and ``delta`` will do as the belief)."""
    if not all(hasattr(belief, name) for name in ("utilities", "weights", "delta")):
        raise TypeError("belief: expected a prefgym belief (utilities, weights, delta, ...)")
    _check_answers(belief, queries, answers)
    hits = 0
    for kind in dict.fromkeys(q.query_type for q in queries):
        mine = [i for i, q in enumerate(queries) if q.query_type == kind]
        responses = np.array([kind.response_index(answers[i]) for i in mine])
        features = np.stack([queries[i].features for i in mine])
        hits += int(predicted_hits(belief, kind, features, responses).sum())
    return hits / len(queries)


def _regrets(estimates: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """``(max R − R[k]) / (max R − min R)`` per row, k = argmax of the estimate row (the
    first on a tie), R the truth row: (E, N), (E, N) → (E,); 0 where R is constant."""
    tops = truths.max(axis=1)
    spreads = tops - truths.min(axis=1)
    chosen = np.take_along_axis(truths, np.argmax(estimates, axis=1)[:, None], axis=1)[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(spreads > 0, (tops - chosen) / spreads, 0.0)


def regrets(estimates: Any, truths: Any) -> np.ndarray:
    """Normalised regret of each of E estimates: the true reward lost by the trajectory
    each row of ``estimates`` (E, N) ranks best, under the same row of ``truths`` (E, N),
    as a fraction of that row's range, in [0, 1], shape (E,) — the formula of
    :func:`normalized_regret` and :func:`utility_regret`; 0 for a constant truth row."""
    estimates, truths = _check_rows(estimates, truths, minimum=1)
    return _regrets(estimates, truths)


def normalized_regret(estimate: Any, true_weights: Any, pool: TrajectorySet) -> float:
    """Reward lost by the pool trajectory that ``estimate`` ranks best, in [0, 1].

    ``(max_j R*(ξ_j) − R*(ξ_est)) / (max_j R*(ξ_j) − min_j R*(ξ_j))`` with ``R* = w*·φ``;
    0 when every trajectory has the same true reward.
    """
    if not isinstance(pool, TrajectorySet):
        raise TypeError("pool: expected a TrajectorySet")
    estimate = as_unit_vector(estimate, "estimate", pool.dim)
    truth = as_unit_vector(true_weights, "true_weights", pool.dim)
    return float(_regrets((pool.features @ estimate)[None], (pool.features @ truth)[None])[0])


_MAX_ELEMENTS = 2**22
"""The most array elements the ranking metrics and the generic mean utility make at once."""

KENDALL_PAIRS_MAX_N = 256
"""Up to this N, :func:`kendall_taus` counts concordant pairs over all pairs; above, it calls
``scipy.stats.kendalltau`` per row (O(N log N)). Measured here: 0.29 against 0.42 ms at
N = 200, 0.53 against 0.39 ms at N = 300, 8.0 against 0.52 ms at N = 1000."""


def linear_mean_utilities(samples: np.ndarray, betas: np.ndarray, weights: np.ndarray,
                          features: np.ndarray) -> np.ndarray:
    """:func:`mean_utilities` of E linear beliefs at the same rows, ``φ @ ((π·β) @ W)`` per
    belief: samples (E, M, d), betas and weights (E, M), features (N, d) → (E, N)."""
    return np.stack([features @ ((w * b) @ s) for s, b, w in zip(samples, betas, weights,
                                                                   strict=True)])


def pool_mean_utilities(belief: UtilityBelief, pool: TrajectorySet) -> np.ndarray:
    """:func:`mean_utilities` of a pool's trajectories, (N,): the pool's features were
    checked when it was made, so only the dimensions are (what the loop measures with after
    every answer)."""
    if pool.dim != belief.dim:
        raise ValueError(f"pool: features have d = {pool.dim}, the belief d = {belief.dim}")
    return _mean_utilities(belief, pool.features)


def _mean_utilities(belief: UtilityBelief, features: np.ndarray) -> np.ndarray:
    if isinstance(belief, Belief):
        return linear_mean_utilities(belief.samples[None], belief.betas[None],
                                     belief.weights[None], features)[0]
    weights = belief.weights
    rows = max(1, _MAX_ELEMENTS // max(1, len(weights)))
    return np.concatenate([belief.utilities(features[start:start + rows]) @ weights
                           for start in range(0, len(features), rows)])


def mean_utilities(belief: UtilityBelief, features: Any) -> np.ndarray:
    """The belief's mean utility ``Σ_m π_m u_m(φ)`` of each feature row, (N, d) → (N,).

    For a linear :class:`~prefgym.beliefs.Belief` in closed form,
    ``features @ ((π·β) @ samples)``; for any other belief
    ``belief.utilities(rows) @ belief.weights``, in chunks of rows that keep each
    utilities array under about 2²² elements.
    """
    belief = _check_utility_belief(belief)
    features = as_feature_matrix(features, "features")
    if features.shape[1] != belief.dim:
        raise ValueError(f"features: expected d = {belief.dim} columns (the belief's), "
                         f"got {features.shape[1]}")
    return _mean_utilities(belief, features)


def _check_rows(estimates: Any, truths: Any,
                minimum: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Two finite float arrays of the same shape (E, N), N ≥ ``minimum``."""
    estimates = as_feature_matrix(estimates, "estimates")
    truths = as_feature_matrix(truths, "truths")
    if truths.shape != estimates.shape:
        raise ValueError(f"truths: expected the shape of estimates {estimates.shape}, "
                         f"got {truths.shape}")
    if estimates.shape[1] < minimum:
        raise ValueError(f"estimates: expected at least N = {minimum} values per row, "
                         f"got {estimates.shape[1]}")
    return estimates, truths


def _normalised(products: np.ndarray, left_norms: np.ndarray,
                right_norms: np.ndarray) -> np.ndarray:
    """``products / sqrt(left_norms · right_norms)`` per row; NaN where a norm is 0 (a
    constant row: the correlation is undefined, as in scipy)."""
    denominator = np.sqrt(left_norms * right_norms)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denominator > 0, products / denominator, np.nan)


def kendall_taus(estimates: Any, truths: Any) -> np.ndarray:
    """Kendall's τ-b between each row of ``estimates`` and of ``truths`` (E, N) → (E,).

    ``τ_b = Σ_{i<j} s_x s_y / sqrt(Σ_{i<j} s_x² · Σ_{i<j} s_y²)`` with
    ``s_x = sign(x_i − x_j)``: ties count in neither the numerator nor their own factor of
    the denominator — exactly ``scipy.stats.kendalltau(x, y).statistic``, NaN for a
    constant row. Up to N = :data:`KENDALL_PAIRS_MAX_N` the sign products of all pairs are
    counted exactly, in integers (:class:`TrueRankings`, rows in chunks of about 2²²
    pairs); above, scipy is called per row (O(N log N) each).
    """
    estimates, truths = _check_rows(estimates, truths)
    rows = max(1, _MAX_ELEMENTS // estimates.shape[1] ** 2)  # each chunk's N² booleans
    return np.concatenate([TrueRankings(truths[start:start + rows]).kendall_taus(
        estimates[start:start + rows]) for start in range(0, len(truths), rows)])


class TrueRankings:
    """E rows of true rewards (E, N), prepared once — an episode's person over its pool,
    one row per env — so that Kendall's τ of estimates against them costs a few passes
    over N² booleans per row, and their regrets no checks of the truths.

    The one τ-b count of the library (:func:`kendall_taus` prepares its truths here too):
    up to N = :data:`KENDALL_PAIRS_MAX_N` each truth's pairwise order is kept and the
    estimate's ordered pairs are counted against it in integers; above, scipy is called
    per row.
    """

    def __init__(self, truths: Any) -> None:
        truths = as_feature_matrix(truths, "truths")
        if truths.shape[1] < 2:
            raise ValueError(f"truths: expected at least N = 2 values per row, got "
                             f"{truths.shape[1]}")
        self.truths = truths.copy()
        count, num = truths.shape
        self._pairwise = num <= KENDALL_PAIRS_MAX_N
        if self._pairwise:
            self._above = np.zeros((count, num, num), dtype=bool)
            self._below = np.zeros((count, num, num), dtype=bool)
            self._pairs = np.zeros(count)
        self.reset(np.arange(count), truths)

    def reset(self, rows: np.ndarray, truths: np.ndarray) -> None:
        """New true rewards (r, N) for ``rows`` (r,)."""
        self.truths[rows] = truths
        if self._pairwise:
            self._above[rows] = truths[:, :, None] > truths[:, None, :]
            self._below[rows] = truths[:, :, None] < truths[:, None, :]
            self._pairs[rows] = np.count_nonzero(self._above[rows], axis=(1, 2))

    def kendall_taus(self, estimates: np.ndarray, rows: np.ndarray | None = None
                     ) -> np.ndarray:
        """Kendall's τ-b of each estimate row (r, N) with the true rewards of ``rows``
        (default: all), shape (r,) — counted over the ordered pairs the estimate puts one
        above the other, as :func:`kendall_taus` counts."""
        rows = np.arange(len(self.truths)) if rows is None else rows
        if not self._pairwise:
            return np.array([kendalltau(x, y).statistic
                             for x, y in zip(estimates, self.truths[rows], strict=True)])
        counts = np.zeros((2, len(rows)))  # Σ s_x s_y, Σ s_x² of each row
        for place, (row, estimate) in enumerate(zip(rows.tolist(), estimates, strict=True)):
            # row by row: count_nonzero of a whole boolean array is a popcount, with an
            # axis it is a sum (6× slower here)
            mine = estimate[:, None] > estimate[None, :]
            counts[0, place] = (np.count_nonzero(mine & self._above[row])
                                - np.count_nonzero(mine & self._below[row]))
            counts[1, place] = np.count_nonzero(mine)
        return _normalised(counts[0], counts[1], self._pairs[rows])

    def regrets(self, estimates: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """:func:`regrets` of each estimate row (r, N) under the true rewards of ``rows``
        (default: all), shape (r,), without checking the estimates again."""
        rows = np.arange(len(self.truths)) if rows is None else rows
        return _regrets(estimates, self.truths[rows])


def spearman_rhos(estimates: Any, truths: Any) -> np.ndarray:
    """Spearman's ρ between each row of ``estimates`` and of ``truths`` (E, N) → (E,):
    the Pearson correlation of their ranks (tied values get their average rank) —
    ``scipy.stats.spearmanr(x, y).statistic``, NaN for a constant row."""
    estimates, truths = _check_rows(estimates, truths)
    ranks_x = rankdata(estimates, axis=1)
    ranks_y = rankdata(truths, axis=1)
    ranks_x -= ranks_x.mean(axis=1, keepdims=True)
    ranks_y -= ranks_y.mean(axis=1, keepdims=True)
    return _normalised(row_dots(ranks_x, ranks_y), row_dots(ranks_x, ranks_x),
                       row_dots(ranks_y, ranks_y))


def _belief_and_truth(belief: Any, pool: Any, true_rewards: Any,
                      minimum: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The belief's mean utility of each pool trajectory and the checked ``true_rewards``
    (N,), for a pool of at least ``minimum`` trajectories."""
    belief = _check_utility_belief(belief)
    if not isinstance(pool, TrajectorySet):
        raise TypeError("pool: expected a TrajectorySet")
    if len(pool) < minimum:
        raise ValueError(f"pool: expected at least {minimum} trajectories to rank, "
                         f"got {len(pool)}")
    truth = as_vector(true_rewards, "true_rewards", len(pool))
    return pool_mean_utilities(belief, pool), truth


def kendall_tau(belief: UtilityBelief, pool: TrajectorySet, true_rewards: Any) -> float:
    """Kendall's τ-b between the belief's :func:`mean_utilities` of the pool and the
    person's ``true_rewards`` (N,) of it (1: same order; NaN if either is constant)."""
    estimate, truth = _belief_and_truth(belief, pool, true_rewards, minimum=2)
    return float(kendall_taus(estimate[None], truth[None])[0])


def spearman_rho(belief: UtilityBelief, pool: TrajectorySet, true_rewards: Any) -> float:
    """Spearman's ρ between the belief's :func:`mean_utilities` of the pool and the
    person's ``true_rewards`` (N,) of it (1: same order; NaN if either is constant)."""
    estimate, truth = _belief_and_truth(belief, pool, true_rewards, minimum=2)
    return float(spearman_rhos(estimate[None], truth[None])[0])


def utility_regret(belief: UtilityBelief, pool: TrajectorySet, true_rewards: Any) -> float:
    """Reward lost by the pool trajectory the belief's mean utility ranks best, in [0, 1].

    ``(max_j R*_j − R*_k) / (max_j R*_j − min_j R*_j)`` with ``k`` the argmax of
    :func:`mean_utilities` (the first on a tie) and ``R*`` = ``true_rewards`` (N,); 0 when
    every trajectory has the same true reward. The formula is :func:`normalized_regret`'s.
    """
    estimate, truth = _belief_and_truth(belief, pool, true_rewards)
    return float(_regrets(estimate[None], truth[None])[0])
