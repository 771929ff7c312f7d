"""Mutual information and volume removal over many candidates from exponentiated utilities.

Softmax-family answers depend on a slate's utilities only through ratios of ``e^u``. With
``E = e^{u − c_m}`` (one shift c_m per sample) and ``F = E·(u − c_m)`` computed once for the
whole pool (N × M), a best-of-K slate's answer probabilities and answer entropy are

    P(r) = E_r / S,    H = log S − (Σ_k F_k) / S,    S = Σ_k E_k,

so scoring a candidate needs sums, one reciprocal and one logarithm per sample — no
exponential, no log-sum-exp. Weak comparisons (``S_0 = E_0 + e^δ E_1``, …) and full
rankings (one sum per subset of the slate) follow the same way. The arithmetic runs in
float32 or float64 over chunks of candidates small enough to stay in cache.

Exactness: in float64 the scores agree with :mod:`prefgym.acquisition`'s to about 1e-15.
In float32 every probability and log-probability is exact to a few units of 2⁻²⁴ times
the largest |u − c_m| (r, at most half of a sample's utility range over the pool), so a
score is off by at most :func:`float32_error_bound` bits; the query optimizer re-scores its
top candidates in float64, so the scores it reports are exact. A shift keeps ``e^{±r}``
finite only up to r = 80 in float32 and 700 in float64; :func:`exp_utilities` returns None
beyond, and the caller falls back to the log-space path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefgym.queries import FullRanking, Preference, QueryType, WeakComparison

SCORE_NAMES = ("mutual_information", "volume_removal")
"""The score acquisitions this path computes."""

_MAX_HALF_RANGE = {np.dtype(np.float32): 80.0, np.dtype(np.float64): 700.0}
_CHUNK_ELEMENTS = 1 << 16  # one (chunk × M) array: 256 KB in float32, stays in L2
_LN2 = float(np.log(2.0))


def float32_error_bound(half_range: float, size: int = 2) -> float:
    """Bound on |float32 score − exact score| in bits, for shifted utilities in ±``half_range``
    and slates of ``size``: ``4·K·(r + 1)·2⁻²⁴ / ln 2`` (the worst error seen over 150 random
    problems of every query type was a quarter of it)."""
    return 4.0 * size * (half_range + 1.0) * 2.0**-24 / _LN2


def supports(query_type: QueryType) -> bool:
    """Whether this path scores ``query_type`` (best-of-K, weak comparisons, rankings)."""
    return isinstance(query_type, Preference | WeakComparison | FullRanking)


@dataclass(frozen=True)
class ExpUtilities:
    """The pool's shifted utilities and their exponentials, in one float dtype.

    Attributes
    ----------
    shifted : ndarray, shape (N, M)
        ``u − c_m``, with c_m the midpoint of sample m's utilities over the pool.
    exp : ndarray, shape (N, M)
        ``E = e^{u − c_m}``.
    weighted : ndarray, shape (N, M)
        ``F = E·(u − c_m)``.
    weights : ndarray, shape (M,)
        Sample weights π.
    half_range : float
        The largest |u − c_m|.
    """

    shifted: np.ndarray
    exp: np.ndarray
    weighted: np.ndarray
    weights: np.ndarray
    half_range: float


def exp_utilities(utilities: np.ndarray, weights: np.ndarray, dtype: type = np.float32
                  ) -> ExpUtilities | None:
    """:class:`ExpUtilities` of a pool's utilities (N, M) in ``dtype``, or None when some
    sample's utilities span more than its exponent range (2·80 in float32, 2·700 in float64)."""
    dtype = np.dtype(dtype)
    top, bottom = utilities.max(axis=0), utilities.min(axis=0)
    half_range = float(np.max(top - bottom)) / 2
    if not half_range <= _MAX_HALF_RANGE[dtype]:
        return None
    shifted = (utilities - (top + bottom) / 2).astype(dtype)
    exp = np.exp(shifted)
    return ExpUtilities(shifted, exp, exp * shifted, weights.astype(dtype), half_range)


def scores(name: str, query_type: QueryType, pool: ExpUtilities, slates: np.ndarray,
           delta: float) -> np.ndarray:
    """``name``'s score (see :data:`SCORE_NAMES`) of each slate (C, K), in float64, shape (C,)."""
    kernel = _KERNELS[type(query_type)]
    information = name == "mutual_information"
    rows = max(1, _CHUNK_ELEMENTS // pool.exp.shape[1])
    marginal = np.empty((len(slates), query_type.num_responses))
    conditional = np.empty(len(slates)) if information else None
    for start in range(0, len(slates), rows):
        end = start + rows
        kernel(pool, slates[start:end], query_type, delta, marginal[start:end],
               None if conditional is None else conditional[start:end])
    if not information:
        return 1.0 - np.square(marginal).sum(axis=1)
    entropy = -np.sum(marginal * np.log(np.maximum(marginal, 1e-300)), axis=1)
    return np.maximum((entropy - conditional) / _LN2, 0.0)


# Each kernel writes the belief-averaged answer probabilities p̄ of a chunk of c slates into
# ``marginal`` (c, R) and, unless it is None, the belief-averaged answer entropy
# Σ_m π_m H_m (in nats) into ``conditional`` (c,).


def _preference(pool: ExpUtilities, slates: np.ndarray, query_type: QueryType, delta: float,
                marginal: np.ndarray, conditional: np.ndarray | None) -> None:
    size = slates.shape[1]
    members = [pool.exp.take(slates[:, k], axis=0) for k in range(size - 1)]
    inverse = pool.exp.take(slates[:, size - 1], axis=0)
    for member in members:
        inverse += member
    if conditional is not None:
        weighted = pool.weighted.take(slates[:, 0], axis=0)
        for k in range(1, size):
            weighted += pool.weighted.take(slates[:, k], axis=0)
        log_sum = np.log(inverse)
        np.reciprocal(inverse, out=inverse)
        weighted *= inverse
        log_sum -= weighted  # H = log S − ΣF / S
        conditional[:] = log_sum @ pool.weights
    else:
        np.reciprocal(inverse, out=inverse)
    for k, member in enumerate(members):  # P(r) = E_r / S; the last answer takes the rest
        member *= inverse
        marginal[:, k] = member @ pool.weights
    marginal[:, -1] = 1.0 - marginal[:, :-1].sum(axis=1)


def _weak(pool: ExpUtilities, slates: np.ndarray, query_type: QueryType, delta: float,
          marginal: np.ndarray, conditional: np.ndarray | None) -> None:
    # P0 = E0 / (E0 + e^δ E1), P1 = E1 / (E1 + e^δ E0), P(equal) = 1 − P0 − P1, and
    # log P(equal) = log(e^{2δ} − 1) + log P0 + log P1 (see queries.WeakComparison).
    scale = pool.exp.dtype.type(np.exp(delta))
    first, second = pool.exp.take(slates[:, 0], axis=0), pool.exp.take(slates[:, 1], axis=0)
    sum_first, sum_second = first + scale * second, second + scale * first
    p_first, p_second = first / sum_first, second / sum_second
    marginal[:, 0], marginal[:, 1] = p_first @ pool.weights, p_second @ pool.weights
    marginal[:, 2] = 1.0 - marginal[:, 0] - marginal[:, 1]
    if conditional is None:
        return
    p_equal = 1 - p_first - p_second
    np.maximum(p_equal, 0, out=p_equal)
    # log P0 = (u0 − c) − log S0, finite even where P0 underflows
    log_first = pool.shifted.take(slates[:, 0], axis=0) - np.log(sum_first)
    log_second = pool.shifted.take(slates[:, 1], axis=0) - np.log(sum_second)
    # −H = P0 log P0 + P1 log P1 + Pe (log(e^{2δ} − 1) + log P0 + log P1)
    negative = (p_first + p_equal) * log_first
    negative += (p_second + p_equal) * log_second
    negative += pool.exp.dtype.type(2 * delta + np.log(-np.expm1(-2 * delta))) * p_equal
    conditional[:] = -(negative @ pool.weights)


def _ranking(pool: ExpUtilities, slates: np.ndarray, query_type: QueryType, delta: float,
             marginal: np.ndarray, conditional: np.ndarray | None) -> None:
    # log P(σ) = Σ_{i<K−1} (u_{σ_i} − log S(suffix_i(σ))), one sum S per subset of ≥ 2 members.
    ranking: FullRanking = query_type  # type: ignore[assignment]
    exp = [pool.exp.take(slates[:, k], axis=0) for k in range(ranking.size)]
    shifted = [pool.shifted.take(slates[:, k], axis=0) for k in range(ranking.size)]
    log_sums = {}
    for row, members in enumerate(ranking.subset_members.astype(bool)):
        if members.sum() > 1:
            total = sum(exp[k] for k in np.flatnonzero(members))
            log_sums[row] = np.log(total, out=total)
    negative = None if conditional is None else np.zeros_like(exp[0])
    for r, (order, suffixes) in enumerate(zip(ranking.responses, ranking.suffix_subsets,
                                              strict=True)):
        log_p = shifted[order[0]] - log_sums[suffixes[0]]
        for i in range(1, ranking.size - 1):
            log_p += shifted[order[i]]
            log_p -= log_sums[suffixes[i]]
        probs = np.exp(log_p)
        marginal[:, r] = probs @ pool.weights
        if negative is not None:
            log_p *= probs
            negative += log_p
    if negative is not None:
        conditional[:] = -(negative @ pool.weights)


_KERNELS = {Preference: _preference, WeakComparison: _weak, FullRanking: _ranking}
