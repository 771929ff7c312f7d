"""Good query slates from a large pool without scoring every one: screen, then climb.

Scoring all C(N, K) slates of a pool of N = 500,000 (1.25·10¹¹ pairs) is out of reach, but
the best slates are made of trajectories that some belief samples rate far above others.
:func:`search_slates` works in four steps, all from the belief's utilities:

1. **Stream the pool** in chunks of rows: note each sample's highest- and lowest-utility
   trajectory, and the same for the utilities centred on the belief mean
   (``u − Σ_m π_m u_m``: the trajectories the belief's uncertain directions favour), and keep
   the utilities in float32 for :mod:`prefgym.fast_scores` (never an (N, M) float64 array).
2. **Screen** every K-subset of those extremes plus random trajectories (``screen`` in all
   for pairs, about ``screen^(2/K)`` for larger slates).
3. **Climb** from the ``starts`` best screened slates: replace one member at a time by the
   best trajectory of the whole pool given the others (one pass over the N rows,
   :func:`~prefgym.fast_scores.anchored_scores`), until no member changes or ``rounds``
   passes are done. A pass is remembered by its fixed members, so climbs that meet share it.
4. **Re-score exactly** (float64) every slate met on the way — the screen's best, each pass's
   best few — and return the best ``num``.

Cost: O(N·M·d) to stream, O(C(s, K)·M) to screen and O(P·N·M) to climb, with P the passes
made (at most ``starts·rounds·K``, usually 2–6); memory O(N·M) in float32 and never O(N²).
Quality and speed against exhaustive search: ``prefgym bench search`` (docs/search.md).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from prefgym import acquisition as acq
from prefgym import fast_scores
from prefgym.candidates import all_subsets, in_keys, slate_keys
from prefgym.queries import QueryType

_STREAM_ROWS = 1024  # a chunk's utilities, plain and centred, stay in L2 for the argmax
_KEEP_PER_PASS = 64  # slates kept from each climb pass for exact re-scoring


def _stream(utilities: Callable[[np.ndarray], np.ndarray], features: np.ndarray,
            weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One pass over the pool's utilities, chunk by chunk.

    Returns
    -------
    extremes : ndarray, shape (E,)
        Distinct indices of every sample's best and worst trajectory, plain and centred.
    top, bottom : ndarray, shape (M,)
        Each sample's largest and smallest utility.
    """
    best = worst = None  # (index, value) of each column's extreme so far, plain then centred
    for start in range(0, len(features), _STREAM_ROWS):
        chunk = utilities(features[start:start + _STREAM_ROWS])  # (n, M)
        centred = chunk - (chunk @ weights)[:, None]
        columns = np.arange(chunk.shape[1])
        high = [(a.argmax(axis=0), a) for a in (chunk, centred)]
        low = [(a.argmin(axis=0), a) for a in (chunk, centred)]
        high = (np.concatenate([i for i, _ in high]) + start,
                np.concatenate([a[i, columns] for i, a in high]))
        low = (np.concatenate([i for i, _ in low]) + start,
               np.concatenate([a[i, columns] for i, a in low]))
        if best is None:
            best, worst = high, low
            continue
        better, lower = high[1] > best[1], low[1] < worst[1]
        best = (np.where(better, high[0], best[0]), np.where(better, high[1], best[1]))
        worst = (np.where(lower, low[0], worst[0]), np.where(lower, low[1], worst[1]))
    num_samples = len(weights)
    return (np.unique(np.concatenate([best[0], worst[0]])), best[1][:num_samples],
            worst[1][:num_samples])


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
        Draws the screen's random trajectories.
    screen, starts, rounds : int
        See the module docstring.

    Returns
    -------
    slates : ndarray, shape (S, K), S ≤ num
    scores : ndarray, shape (S,), exact, in decreasing order
    """
    pool_size, size = len(features), query_type.size
    extremes, top, bottom = _stream(utilities, features, weights)
    pool = _exp_utilities(utilities, features, top, bottom, weights)
    members = _screen_members(extremes, pool_size, size, screen, rng)

    def unasked(slates: np.ndarray) -> np.ndarray:
        return ~in_keys(slate_keys(slates, pool_size), asked) if asked.size else slice(None)

    screened = members[all_subsets(len(members), size)]
    screened = screened[unasked(screened)]
    screened_scores = fast_scores.scores(name, query_type, pool, screened, delta)
    order = np.argsort(-screened_scores, kind="stable")
    met = [screened[order[:num]]]
    passes: dict[tuple[int, ...], np.ndarray] = {}
    for slate in _diverse(screened[order[:10 * starts]], starts):
        met.extend(_climb(slate, name, query_type, pool, delta, asked, rounds, passes))
    met = np.concatenate(met)
    return _best_exactly(name, query_type, utilities, features, weights, delta,
                         met[unasked(met)], num, rng)


def _exp_utilities(utilities: Callable[[np.ndarray], np.ndarray], features: np.ndarray,
                   top: np.ndarray, bottom: np.ndarray, weights: np.ndarray
                   ) -> fast_scores.ExpUtilities:
    """The fast path's pool arrays, built chunk by chunk: float32, or float64 where the
    utilities' range needs it."""
    exp = fast_scores.exp_utilities_of(lambda rows: utilities(features[rows]), len(features),
                                       top, bottom, weights, np.float32, fallback=True)
    if exp is not None:
        return exp
    raise ValueError("belief: utilities span more than 700 within one sample; the pool is too "
                     "wide for the large-pool search (scale the features or cap β)")


def _screen_members(extremes: np.ndarray, pool_size: int, size: int, screen: int,
                    rng: np.random.Generator) -> np.ndarray:
    """The screen's trajectories: the extremes (at most ``screen``), then random ones up to
    ``screen`` in all (fewer for K ≥ 3, whose subsets grow as s^K), shape (s,)."""
    target = min(pool_size, screen if size == 2 else max(size + 1, int(screen ** (2 / size))))
    chosen = extremes if len(extremes) <= target else rng.choice(extremes, target, replace=False)
    missing = target - len(chosen)
    if missing > 0:
        others = np.setdiff1d(rng.choice(pool_size, min(pool_size, 2 * target), replace=False),
                              chosen)[:missing]
        chosen = np.concatenate([chosen, others])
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


def _climb(slate: np.ndarray, name: str, query_type: QueryType, pool: fast_scores.ExpUtilities,
           delta: float, asked: np.ndarray, rounds: int,
           passes: dict[tuple[int, ...], np.ndarray]) -> list[np.ndarray]:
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
                passes[others] = _pass(np.array(others), name, query_type, pool, delta, asked)
            best = passes[others]
            met.append(best)
            if len(best) and best[0, -1] != current[position]:
                current, changed = best[0].copy(), True
        if not changed:
            break
    return met


def _pass(others: np.ndarray, name: str, query_type: QueryType, pool: fast_scores.ExpUtilities,
          delta: float, asked: np.ndarray) -> np.ndarray:
    """The best unasked slates ``(*others, j)`` over every trajectory j, (≤ 64, K), the best
    first."""
    pool_size = pool.exp.shape[0]
    scores = fast_scores.anchored_scores(name, query_type, pool, others, delta)
    scores[others] = -np.inf
    keep = min(_KEEP_PER_PASS, pool_size - len(others))
    top = np.argpartition(-scores, keep - 1)[:keep]
    top = top[np.argsort(-scores[top], kind="stable")]
    slates = np.column_stack([np.broadcast_to(others, (len(top), len(others))), top])
    if asked.size:
        slates = slates[~in_keys(slate_keys(slates, pool_size), asked)]
    return slates


def _best_exactly(name: str, query_type: QueryType, utilities: Callable[[np.ndarray], np.ndarray],
                  features: np.ndarray, weights: np.ndarray, delta: float, slates: np.ndarray,
                  num: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The ``num`` best distinct slates (S, K) of ``slates`` by their exact (log-space) score."""
    _, first = np.unique(slate_keys(slates, len(features)), return_index=True)
    slates = slates[np.sort(first)]
    members, local = np.unique(slates, return_inverse=True)
    scores = acq.block_scores(name, local.reshape(slates.shape), utilities(features[members]),
                              weights, query_type, delta, rng)
    order = np.argsort(-scores, kind="stable")[:num]
    return slates[order], scores[order]
