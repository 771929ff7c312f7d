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
score is off by at most :func:`float32_error_bound` bits (its belief averages are summed in
float64 over more than 256 samples: float32 sums lose more with every sample); the query
optimizer re-scores its top candidates in float64, so the scores it reports are exact.
Products of two exponentials (``E_r/S ≥ e^{−2r}/K``) must stay above the smallest normal
number — subnormal arithmetic is about 100× slower on x86 — so the path takes r ≤ 40 in
float32 and r ≤ 350 in float64 (r + δ for weak comparisons, whose sums scale one member by
``e^δ``: :func:`reach`); :func:`exp_utilities` returns None beyond, and the caller falls
back to the log-space path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from prefgym.queries import FullRanking, Preference, QueryType, WeakComparison

SCORE_NAMES = ("mutual_information", "volume_removal")
"""The score acquisitions this path computes."""

_MAX_HALF_RANGE = {np.dtype(np.float32): 40.0, np.dtype(np.float64): 350.0}
_MIN_LOG = {np.dtype(np.float32): -80.0, np.dtype(np.float64): -700.0}  # e^x stays normal
_CHUNK_ELEMENTS = 1 << 15  # one (chunk × M) array: 128 KB in float32; a chunk stays in L2
# Belief averages over more samples are summed in float64: float32 sums of M = 1,000 equal
# weights (BLAS accumulates them in float32) lost 2.6× the bound, 6× at M = 4,096.
_FLOAT32_SUMS = 256
_LN2 = float(np.log(2.0))


def float32_error_bound(half_range: float, size: int = 2, num_responses: int = 2) -> float:
    """Bound on |float32 score − exact score| in bits, for shifted utilities in ±``half_range``
    (plus :func:`reach`: δ for weak comparisons) and slates of ``size`` with
    ``num_responses`` answers R: ``2·K·(r + 1)·(2 + ln R)·2⁻²⁴ / ln 2`` — each
    log-probability is off by a few K·(r + 1) units of 2⁻²⁴ and an entropy weighs them by up
    to ln R + 1. Over 150 random problems of each query type the worst error was 0.16–0.27
    of it (30 rankings of 6: 0.63)."""
    return 2.0 * size * (half_range + 1.0) * (2.0 + np.log(num_responses)) * 2.0**-24 / _LN2


def reach(query_type: QueryType, delta: float) -> float:
    """How far beyond a sample's shifted utilities the kernels exponentiate: δ for weak
    comparisons (``e^δ E``), else 0 — what :func:`exp_utilities`'s ``reach`` takes."""
    return float(delta) if isinstance(query_type, WeakComparison) else 0.0


def supports(query_type: QueryType) -> bool:
    """Whether this path scores ``query_type`` (best-of-K, weak comparisons, rankings; not
    their subclasses, whose likelihoods may differ)."""
    return type(query_type) in _KERNELS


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
        Sample weights π, in float64 when M > 256 (the belief averages' sums then are).
    half_range : float
        The largest |u − c_m|.
    """

    shifted: np.ndarray
    exp: np.ndarray
    weighted: np.ndarray
    weights: np.ndarray
    half_range: float


def exp_utilities(utilities: np.ndarray, weights: np.ndarray, dtype: type = np.float32, *,
                  fallback: bool = False, reach: float = 0.0) -> ExpUtilities | None:
    """:class:`ExpUtilities` of a pool's utilities (N, M) in ``dtype``, or None when some
    sample's utilities span more than its exponent range (2·40 in float32, 2·350 in float64,
    less twice ``reach``: see :func:`reach`); with ``fallback``, in float64 when only
    float64's range is wide enough."""
    return exp_utilities_of(lambda rows: utilities[rows], len(utilities),
                            utilities.max(axis=0), utilities.min(axis=0), weights, dtype,
                            fallback=fallback, reach=reach)


def exp_utilities_of(rows_of: Callable[[slice], np.ndarray], count: int, top: np.ndarray,
                     bottom: np.ndarray, weights: np.ndarray, dtype: type = np.float32,
                     chunk_rows: int = 1024, *, fallback: bool = False,
                     shifted: np.ndarray | None = None, reach: float = 0.0
                     ) -> ExpUtilities | None:
    """:class:`ExpUtilities` of ``count`` utility rows produced chunk by chunk, as
    :func:`exp_utilities`, with no (N, M) temporary.

    Parameters
    ----------
    rows_of : callable
        ``rows_of(slice) -> (n, M)``: the utilities of those pool rows.
    top, bottom : ndarray, shape (M,)
        Each sample's largest and smallest utility over the pool.
    shifted : ndarray, shape (count, M), optional
        Where to write ``u − c_m`` when its dtype is the one chosen; it may be the array
        ``rows_of`` reads (each chunk is read before it is overwritten).
    """
    dtype = np.dtype(dtype)
    half_range = float(np.max(top - bottom)) / 2
    if fallback and not half_range + reach <= _MAX_HALF_RANGE[dtype]:
        dtype = np.dtype(np.float64)
    if not half_range + reach <= _MAX_HALF_RANGE[dtype]:
        return None
    middle = (top + bottom) / 2
    if shifted is None or shifted.dtype != dtype:
        shifted = np.empty((count, len(middle)), dtype)
    exp, weighted = (np.empty((count, len(middle)), dtype) for _ in range(2))
    for start in range(0, count, chunk_rows):
        rows = slice(start, min(count, start + chunk_rows))
        np.subtract(rows_of(rows), middle, out=shifted[rows], casting="same_kind")
        np.exp(shifted[rows], out=exp[rows])
        np.multiply(exp[rows], shifted[rows], out=weighted[rows])
    sums = dtype if len(weights) <= _FLOAT32_SUMS else np.dtype(np.float64)
    return ExpUtilities(shifted, exp, weighted, weights.astype(sums), half_range)


def scores(name: str, query_type: QueryType, pool: ExpUtilities, slates: np.ndarray,
           delta: float) -> np.ndarray:
    """``name``'s score (see :data:`SCORE_NAMES`) of each slate (C, K), in float64, shape (C,)."""
    def gather(array: np.ndarray, rows: slice, out: list[np.ndarray]) -> list[np.ndarray]:
        chunk = slates[rows]
        return [array.take(chunk[:, k], axis=0, out=out[k][:len(chunk)], mode="clip")
                for k in range(chunk.shape[1])]

    return _chunked(name, query_type, pool, len(slates), gather, delta)


def anchored_scores(name: str, query_type: QueryType, pool: ExpUtilities, anchors: np.ndarray,
                    delta: float) -> np.ndarray:
    """Scores of the slates ``(*anchors, j)`` for every pool trajectory j, shape (N,).

    One pass over the pool's rows with no gathers: the climb step of
    :mod:`prefgym.search`. Entries where j is an anchor are meaningless; mask them.
    """
    tiles: dict[int, list[np.ndarray]] = {}  # each anchor's row repeated down a chunk

    def anchored(array: np.ndarray, rows: slice, out: list[np.ndarray]) -> list[np.ndarray]:
        count = rows.stop - rows.start
        if id(array) not in tiles:  # same-shape operands: broadcasting a row is ~3× slower
            tiles[id(array)] = [np.repeat(array[a][None], len(out[-1]), axis=0)
                                for a in anchors]
        last = out[-1][:count]
        np.copyto(last, array[rows])
        return [tile[:count] for tile in tiles[id(array)]] + [last]

    return _chunked(name, query_type, pool, pool.exp.shape[0], anchored, delta)


class _Scratch:
    """Reused (rows, M) buffers, so that no chunk allocates: ``members[slot][k]`` for the
    gathered members, ``work[i]`` for a kernel's intermediates."""

    def __init__(self, rows: int, num_samples: int, size: int, dtype: np.dtype) -> None:
        def buffers(count: int) -> list[np.ndarray]:
            return [np.empty((rows, num_samples), dtype) for _ in range(count)]

        self.members = [buffers(size), buffers(size)]
        self.work = buffers(5)
        self.rows = rows


def _chunked(name: str, query_type: QueryType, pool: ExpUtilities, count: int,
             members: Callable[[np.ndarray, slice, list[np.ndarray]], list[np.ndarray]],
             delta: float) -> np.ndarray:
    """Scores of ``count`` slates whose K members' rows of a pool array come from
    ``members(array, rows, buffers)`` (K arrays of shape (c, M) or (1, M), read only)."""
    kernel = _KERNELS[type(query_type)]
    information = name == "mutual_information"
    step = max(1, _CHUNK_ELEMENTS // pool.exp.shape[1])
    scratch = _Scratch(min(step, count), pool.exp.shape[1], query_type.size, pool.exp.dtype)
    marginal = np.empty((query_type.num_responses, count))  # rows contiguous
    conditional = np.empty(count) if information else None
    for start in range(0, count, step):
        rows = slice(start, min(count, start + step))
        c = rows.stop - rows.start

        def take(array: np.ndarray, slot: int = 0, rows: slice = rows) -> list[np.ndarray]:
            return members(array, rows, scratch.members[slot])

        kernel(pool, take, [w[:c] for w in scratch.work], query_type, delta, marginal[:, rows],
               None if conditional is None else conditional[rows])
    if not information:
        return np.maximum(1.0 - np.square(marginal).sum(axis=0), 0.0)  # as acquisition's
    entropy = -np.sum(marginal * np.log(np.maximum(marginal, 1e-300)), axis=0)
    return np.maximum((entropy - conditional) / _LN2, 0.0)


# Each kernel gets the K members' rows of a pool array from ``take(array, slot)`` (shapes
# (c, M) or (1, M), read only but for the last, a (c, M) copy the kernel may overwrite; a
# second ``take`` into the same slot overwrites the first),
# five (c, M) ``work`` buffers, and writes the belief-averaged answer probabilities p̄ of the
# c slates into ``marginal`` (R, c) and, unless it is None, the belief-averaged answer
# entropy Σ_m π_m H_m (in nats) into ``conditional`` (c,).
_Take = Callable[..., list[np.ndarray]]


def _preference(pool: ExpUtilities, take: _Take, work: list[np.ndarray], query_type: QueryType,
                delta: float, marginal: np.ndarray, conditional: np.ndarray | None) -> None:
    # Few buffers (a chunk's working set stays in L2): S and 1/S overwrite the last member.
    *exp, inverse = take(pool.exp)
    for member in exp:
        inverse += member
    log_sum, product = work[:2]
    if conditional is not None:
        np.log(inverse, out=log_sum)
    np.reciprocal(inverse, out=inverse)
    for k, member in enumerate(exp):  # P(r) = E_r / S; the last answer takes the rest
        marginal[k] = np.multiply(member, inverse, out=product) @ pool.weights
    marginal[-1] = 1.0 - marginal[:-1].sum(axis=0)
    if conditional is not None:
        *weighted, weighted_sum = take(pool.weighted, 1)
        for member in weighted:
            weighted_sum += member
        weighted_sum *= inverse
        log_sum -= weighted_sum  # H = log S − ΣF / S
        conditional[:] = log_sum @ pool.weights


def _weak(pool: ExpUtilities, take: _Take, work: list[np.ndarray], query_type: QueryType,
          delta: float, marginal: np.ndarray, conditional: np.ndarray | None) -> None:
    # P0 = E0 / S0, S0 = E0 + e^δ E1; P1 = E1 / S1, S1 = E1 + e^δ E0; P(equal) =
    # 1 − P0 − P1 = (e^{2δ} − 1)·P0·P1 (that form: no cancellation when it is small), and
    # log P(equal) = log(e^{2δ} − 1) + log P0 + log P1 (see queries.WeakComparison).
    scale = pool.exp.dtype.type(np.exp(delta))
    first, second = take(pool.exp)
    sum_first, sum_second, p_first, p_second, p_equal = work
    np.multiply(second, scale, out=sum_first)
    sum_first += first
    np.multiply(first, scale, out=sum_second)
    sum_second += second
    np.divide(first, sum_first, out=p_first)
    np.divide(second, sum_second, out=p_second)
    np.multiply(p_first, p_second, out=p_equal)
    p_equal *= pool.exp.dtype.type(np.expm1(2 * delta))
    marginal[0], marginal[1] = p_first @ pool.weights, p_second @ pool.weights
    marginal[2] = p_equal @ pool.weights
    if conditional is None:
        return
    # log P0 = (u0 − c) − log S0, finite even where P0 underflows
    shifted_first, shifted_second = take(pool.shifted)
    log_first = np.subtract(shifted_first, np.log(sum_first, out=sum_first), out=sum_first)
    log_second = np.subtract(shifted_second, np.log(sum_second, out=sum_second), out=sum_second)
    # −H = (P0 + Pe) log P0 + (P1 + Pe) log P1 + Pe log(e^{2δ} − 1)
    p_first += p_equal
    p_first *= log_first
    p_second += p_equal
    p_second *= log_second
    p_first += p_second
    p_equal *= pool.exp.dtype.type(2 * delta + np.log(-np.expm1(-2 * delta)))
    p_first += p_equal
    conditional[:] = -(p_first @ pool.weights)


def _ranking(pool: ExpUtilities, take: _Take, work: list[np.ndarray], query_type: QueryType,
             delta: float, marginal: np.ndarray, conditional: np.ndarray | None) -> None:
    # log P(σ) = Σ_{i<K−1} (u_{σ_i} − log S(suffix_i(σ))), one sum S per subset of ≥ 2 members.
    ranking: FullRanking = query_type  # type: ignore[assignment]
    exp, shifted = take(pool.exp, 0), take(pool.shifted, 1)
    log_sums = {}
    for row, members in enumerate(ranking.subset_members.astype(bool)):
        if members.sum() > 1:
            first, *rest = np.flatnonzero(members)
            total = exp[first] + exp[rest[0]]
            for k in rest[1:]:
                total = total + exp[k]  # not in place: anchored members are (1, M)
            log_sums[row] = np.log(total, out=total)
    log_p, negative = work[0], work[1]
    if conditional is not None:
        negative[:] = 0
    for r, (order, suffixes) in enumerate(zip(ranking.responses, ranking.suffix_subsets,
                                              strict=True)):
        np.subtract(shifted[order[0]], log_sums[suffixes[0]], out=log_p)
        for i in range(1, ranking.size - 1):
            log_p += shifted[order[i]]
            log_p -= log_sums[suffixes[i]]
        # Rankings rarer than e^−80 (float32) count as e^−80: no subnormal exponentials.
        np.maximum(log_p, _MIN_LOG[log_p.dtype], out=log_p)
        probs = np.exp(log_p, out=work[2])
        marginal[r] = probs @ pool.weights
        if conditional is not None:
            log_p *= probs
            negative += log_p
    if conditional is not None:
        conditional[:] = -(negative @ pool.weights)


_KERNELS = {Preference: _preference, WeakComparison: _weak, FullRanking: _ranking}
