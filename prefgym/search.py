"""Good query slates from a large pool without scoring every one: screen, then climb.

Scoring all C(N, K) slates of a pool of N = 500,000 (1.25·10¹¹ pairs) is out of reach, but
the best slates are made of trajectories that some belief samples rate far above others.
:func:`search_slates` works in four steps, all from the belief's utilities:

1. **Stream the pool** in chunks of rows: note each sample's highest- and lowest-utility
   trajectory, and the same for the utilities centred on the belief mean
   (``u − Σ_m π_m u_m``: the trajectories the belief's uncertain directions favour), and keep
   the utilities of ``m`` = 32 samples drawn by weight (systematic resampling; all of them
   when M ≤ 32) in float32 for :mod:`prefgym.fast_scores` — never an (N, M) array.
2. **Screen** every K-subset of those extremes plus random trajectories (``screen`` in all
   for pairs, about ``screen^(2/K)`` for larger slates), scored with every sample.
3. **Climb** from the ``starts`` best screened slates: replace one member at a time by the
   best trajectory of the whole pool given the others, until no member changes or
   ``rounds`` passes are done. A pass scores every trajectory j with the ``m`` samples (one
   pass over the N × m rows, :func:`~prefgym.fast_scores.anchored_scores`), then re-scores
   its best ``shortlist`` exactly with every sample and moves to the exact best. A pass is
   remembered by its fixed members, so climbs that meet share it.
4. **Re-score exactly** (float64) every slate met on the way — the screen's best, each pass's
   best few — and return the best ``num``.

Cost: O(N·M·d) to stream, O(C(s, K)·M) to screen and O(P·(N·m + shortlist·M)) to climb,
with P the passes made (at most ``starts·rounds·K``, usually 6–10); memory O(N·m) and never
O(N²). Quality and speed against exhaustive search: ``prefgym bench search``
(docs/search.md).

:func:`focused_slates` is the cheap alternative for a candidate list: slates drawn
uniformly among the trajectories the belief is least sure of, judged on a random
:data:`FOCUS_ROWS` of the pool — O(min(N, 10⁴)·M·d), whatever N is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from prefgym import acquisition as acq
from prefgym import fast_scores
from prefgym._validation import choice, positive_int
from prefgym.beliefs import systematic_resample
from prefgym.candidates import (
    all_subsets,
    draw_candidates,
    first_distinct,
    in_keys,
    slate_keys,
    top_set,
)
from prefgym.queries import QueryType

_STREAM_ROWS = 1024  # a chunk's utilities, plain and centred, stay in L2 for the argmax
_PASS_SAMPLES = 32  # samples a climb pass scores the whole pool with
_SHORTLIST = 1024  # trajectories of a pass re-scored exactly with every sample
_KEEP_PER_PASS = 64  # slates kept from each climb pass for the final re-scoring

FOCUS_ROWS = 10_000
"""Pool rows on which :func:`focused_slates` judges the belief's uncertainty."""
_NOTHING_ASKED = np.empty(0, dtype=np.int64)


def utility_variances(utilities: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Each row's utility variance over the belief, ``Σ_m π_m (u_m − ū)²`` with
    ``ū = Σ_m π_m u_m``: utilities (n, M), weights (M,) → (n,)."""
    return _centred_variances(utilities - (utilities @ weights)[:, None], weights)


def _centred_variances(centred: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``Σ_m π_m c_m²`` of utilities centred on the belief mean, (n, M) → (n,) (any memory
    layout: the square keeps it, and the product reads either)."""
    return np.square(centred) @ weights


def focused_slates(utilities: Callable[[np.ndarray], np.ndarray], features: np.ndarray,
                   weights: np.ndarray, size: int, num: int, focus: int, asked: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    """Up to ``num`` distinct unasked K-subsets, drawn uniformly among the ``focus``
    trajectories the belief is least sure of, shape (S, K), S ≤ num.

    Uncertainty is :func:`utility_variances`, on :data:`FOCUS_ROWS` pool rows drawn from
    ``rng`` (every row of a smaller pool; a ``focus`` above their count is taken as that
    count): the pairs mutual information likes best are made of such trajectories, and
    finding them costs O(min(N, 10⁴)·M·d) for any pool size.
    ``utilities`` is the belief's (features (n, d) → (n, M)); ``asked`` holds the
    :func:`~prefgym.candidates.slate_keys` of slates to leave out.
    """
    pool_size = len(features)
    _check_slates_wanted(size, num, pool_size)
    focus = positive_int(focus, "focus", minimum=size)
    rows = (np.sort(rng.choice(pool_size, FOCUS_ROWS, replace=False))
            if FOCUS_ROWS < pool_size else np.arange(pool_size))
    focus = max(size, min(focus, len(rows)))
    variances = np.concatenate([  # chunk by chunk: small temporaries stay in cache
        utility_variances(utilities(features[rows[start:start + _STREAM_ROWS]]), weights)
        for start in range(0, len(rows), _STREAM_ROWS)])
    chosen = rows[top_set(variances, focus)]
    slates = chosen[draw_candidates(focus, size, num + asked.size, rng, _NOTHING_ASKED)]
    if asked.size:
        slates = slates[~in_keys(slate_keys(slates, pool_size), asked)]
    return slates[:num]


@dataclass(frozen=True)
class _Problem:
    """One search: what to score, on which pool, under which belief."""

    name: str
    query_type: QueryType
    utilities: Callable[[np.ndarray], np.ndarray]
    features: np.ndarray
    weights: np.ndarray
    delta: float
    asked: np.ndarray
    rng: np.random.Generator

    def unasked(self, slates: np.ndarray) -> np.ndarray | slice:
        """A mask of the slates (S, K) not asked yet."""
        if not self.asked.size:
            return slice(None)
        return ~in_keys(slate_keys(slates, len(self.features)), self.asked)

    def best_exactly(self, slates: np.ndarray, num: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``num`` best distinct slates (S, K) of ``slates`` by their exact (log-space)
        score, and those scores, the best first."""
        slates = slates[first_distinct(slates[None], len(self.features))[2][0]]
        members, local = np.unique(slates, return_inverse=True)
        scores = acq.block_scores(self.name, local.reshape(slates.shape),
                                  self.utilities(self.features[members]), self.weights,
                                  self.query_type, self.delta, self.rng)
        order = np.argsort(-scores, kind="stable")[:num]
        return slates[order], scores[order]


def _pass_samples(weights: np.ndarray, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The samples a climb pass uses: every sample when M ≤ 32, else 32 drawn by weight
    (systematic resampling), equally weighted. Returns columns (m,) and weights (m,)."""
    if len(weights) <= _PASS_SAMPLES:
        return np.arange(len(weights)), weights
    columns = systematic_resample((weights / weights.sum())[None], np.array([rng.random()]),
                                  _PASS_SAMPLES)[0]
    return columns, np.full(_PASS_SAMPLES, 1.0 / _PASS_SAMPLES)


def _stream(utilities: Callable[[np.ndarray], np.ndarray], features: np.ndarray,
            weights: np.ndarray, columns: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One pass over the pool's utilities, chunk by chunk.

    Returns
    -------
    extremes : ndarray, shape (E,)
        Distinct indices of every sample's best and worst trajectory, plain and centred.
    spread : ndarray, shape (N,)
        Each trajectory's utility variance over the belief, ``Σ_m π_m (u_m − ū)²``.
    kept : ndarray, shape (N, m), float32
        The utilities of the samples ``columns`` (m,).
    top, bottom : ndarray, shape (m,)
        Their largest and smallest utility over the pool.
    """
    num_samples = len(weights)
    kept = np.empty((len(features), len(columns)), np.float32)
    spread = np.empty(len(features))
    # Rows 0..M−1: each sample's utilities of a chunk; rows M..2M−1: the same centred on the
    # belief mean. Sample-major, so that each argmax runs along contiguous memory (~3× faster).
    both = np.empty((2 * num_samples, _STREAM_ROWS))
    samples = np.arange(2 * num_samples)
    best = worst = None  # (index, value) of each row's extreme so far
    for start in range(0, len(features), _STREAM_ROWS):
        chunk = utilities(features[start:start + _STREAM_ROWS])  # (n, M)
        kept[start:start + len(chunk)] = chunk[:, columns]
        rows = both[:, :len(chunk)]
        np.copyto(rows[:num_samples], chunk.T)
        np.subtract(rows[:num_samples], chunk @ weights, out=rows[num_samples:])
        spread[start:start + len(chunk)] = _centred_variances(rows[num_samples:].T, weights)
        high, low = rows.argmax(axis=1), rows.argmin(axis=1)
        high, low = (high + start, rows[samples, high]), (low + start, rows[samples, low])
        if best is None:
            best, worst = high, low
            continue
        better, lower = high[1] > best[1], low[1] < worst[1]
        best = (np.where(better, high[0], best[0]), np.where(better, high[1], best[1]))
        worst = (np.where(lower, low[0], worst[0]), np.where(lower, low[1], worst[1]))
    return (np.unique(np.concatenate([best[0], worst[0]])), spread, kept,
            best[1][:num_samples][columns], worst[1][:num_samples][columns])


def search_slates(
    name: str,
    query_type: QueryType,
    utilities: Callable[[np.ndarray], np.ndarray],
    features: np.ndarray,
    weights: np.ndarray,
    delta: float,
    asked: np.ndarray,
    num: int,
    rng: np.random.Generator,
    *,
    screen: int = 600,
    starts: int = 4,
    rounds: int = 3,
    shortlist: int = _SHORTLIST,
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``num`` good unasked slates of a large pool and their exact scores.

    Parameters
    ----------
    name : str
        ``mutual_information`` or ``volume_removal``.
    query_type : QueryType
    utilities : callable
        The belief's ``utilities``: features (n, d) → (n, M).
    features : ndarray, shape (N, d)
    weights : ndarray, shape (M,)
    delta : float
    asked : ndarray, shape (A,)
        :func:`~prefgym.candidates.slate_keys` of slates to leave out.
    num : int
        Slates wanted (the best first).
    rng : numpy.random.Generator
        Draws the passes' samples and the screen's random trajectories.
    screen, starts, rounds, shortlist : int
        See the module docstring.

    Returns
    -------
    slates : ndarray, shape (S, K), S ≤ num
    scores : ndarray, shape (S,), exact, in decreasing order
    """
    choice(name, "name", fast_scores.SCORE_NAMES)
    if not fast_scores.supports(query_type):
        raise ValueError(f"query_type: the search scores best-of-K, weak comparisons and "
                         f"rankings, not {query_type!r}")
    _check_slates_wanted(query_type.size, num, len(features))
    screen = positive_int(screen, "screen", minimum=query_type.size + 1)
    for value, label in ((starts, "starts"), (rounds, "rounds"), (shortlist, "shortlist")):
        positive_int(value, label)
    problem = _Problem(name, query_type, utilities, features, weights, delta, asked, rng)
    columns, pass_weights = _pass_samples(weights, rng)
    extremes, spread, kept, top, bottom = _stream(utilities, features, weights, columns)
    reach = fast_scores.reach(query_type, delta)
    pool = _in_range(fast_scores.exp_utilities_of(kept.__getitem__, len(features), top,
                                                  bottom, pass_weights, fallback=True,
                                                  shifted=kept, reach=reach))
    members = _screen_members(extremes, spread, query_type.size, screen, rng)
    screened = members[all_subsets(len(members), query_type.size)]
    local = _in_range(fast_scores.exp_utilities(utilities(features[members]), weights,
                                                fallback=True, reach=reach))
    screened_scores = fast_scores.scores(name, query_type, local,
                                         np.searchsorted(members, screened), delta)
    ranked = screened[np.argsort(-screened_scores, kind="stable")]
    unasked = ranked[problem.unasked(ranked)]
    met = [unasked[:num]]
    passes: dict[tuple[int, ...], np.ndarray] = {}
    # climbs start from the best unasked slates; from asked ones when the screen holds no
    # other (a few members for K ≥ 6): the passes leave asked slates out
    for slate in _diverse((unasked if len(unasked) else ranked)[:10 * starts], starts):
        met.extend(_climb(slate, problem, pool, rounds, shortlist, passes))
    met = np.concatenate(met)
    return problem.best_exactly(met[problem.unasked(met)], num)


def _check_slates_wanted(size: int, num: int, pool_size: int) -> None:
    """A ValueError/TypeError naming ``size`` (K, 2 … N) or ``num`` (≥ 1) when either is bad."""
    positive_int(size, "size", minimum=2)
    if size > pool_size:
        raise ValueError(f"size: K = {size} is more than the pool's {pool_size} trajectories")
    positive_int(num, "num")


def _in_range(exp: fast_scores.ExpUtilities | None) -> fast_scores.ExpUtilities:
    """The fast path's arrays, or a ValueError where the utilities are too wide for them."""
    if exp is not None:
        return exp
    raise ValueError("belief: utilities span more than 700 within one sample (less 2δ for weak "
                     "comparisons); the pool is too wide for the large-pool search (scale the "
                     "features, cap β or δ)")


def _screen_members(extremes: np.ndarray, spread: np.ndarray, size: int, screen: int,
                    rng: np.random.Generator) -> np.ndarray:
    """The screen's trajectories, sorted, shape (s,): the extremes and the ``s/3`` trajectories
    the belief is least sure of (largest ``spread``; at most ``s`` of them, drawn at random
    beyond), then random ones up to ``s`` = ``screen`` (fewer for K ≥ 3, whose subsets grow
    as s^K)."""
    pool_size = len(spread)
    target = min(pool_size, screen if size == 2 else max(size + 1, int(screen ** (2 / size))))
    uncertain = top_set(spread, target // 3) if target < pool_size else np.arange(pool_size)
    chosen = np.union1d(extremes, uncertain)
    if len(chosen) > target:
        chosen = rng.choice(chosen, target, replace=False)
    missing = target - len(chosen)
    if missing > 0:  # in draw order: setdiff1d's sorted output kept the lowest indices
        drawn = rng.choice(pool_size, min(pool_size, 2 * target), replace=False)
        chosen = np.concatenate([chosen, drawn[~np.isin(drawn, chosen)][:missing]])
    return np.sort(chosen)


def _diverse(slates: np.ndarray, num: int) -> list[np.ndarray]:
    """Up to ``num`` of ``slates`` (best first), each sharing no trajectory with an earlier
    one (climbs from different basins), then the best others to make up the number."""
    chosen: list[np.ndarray] = []
    used: set[int] = set()
    for slate in slates:
        if used.isdisjoint(slate.tolist()):
            chosen.append(slate)
            used.update(slate.tolist())
            if len(chosen) == num:
                return chosen
    taken = {tuple(slate.tolist()) for slate in chosen}
    extra = [slate for slate in slates if tuple(slate.tolist()) not in taken]
    return chosen + extra[: num - len(chosen)]


def _climb(slate: np.ndarray, problem: _Problem, pool: fast_scores.ExpUtilities, rounds: int,
           shortlist: int, passes: dict[tuple[int, ...], np.ndarray]) -> list[np.ndarray]:
    """Coordinate ascent from ``slate`` (K,): each member in turn, from the first, becomes the
    pool's best trajectory given the others. Returns the best few slates of every pass, each
    (S, K); ``passes`` maps fixed members to a pass's best slates (the best first)."""
    met = []
    current = np.array(slate)
    for _ in range(rounds):
        changed = False
        for position in range(len(current)):
            others = tuple(sorted(np.delete(current, position).tolist()))
            if others not in passes:
                passes[others] = _pass(np.array(others), problem, pool, shortlist)
            best = passes[others]
            met.append(best)
            if len(best) and best[0, -1] != current[position]:
                current, changed = best[0].copy(), True
        if not changed:
            break
    return met


def _pass(others: np.ndarray, problem: _Problem, pool: fast_scores.ExpUtilities,
          shortlist: int) -> np.ndarray:
    """The best unasked slates ``(*others, j)`` over every trajectory j, (≤ 64, K), the best
    first: every j scored with the pass's samples, the best ``shortlist`` exactly."""
    pool_size = pool.exp.shape[0]
    scores = fast_scores.anchored_scores(problem.name, problem.query_type, pool, others,
                                         problem.delta)
    scores[others] = -np.inf
    keep = min(shortlist, pool_size - len(others))
    top = top_set(scores, keep)
    slates = np.column_stack([np.broadcast_to(others, (len(top), len(others))), top])
    slates = slates[problem.unasked(slates)]
    if not len(slates):
        return slates
    return problem.best_exactly(slates, _KEEP_PER_PASS)[0]
