"""Candidate slates: which K-subsets of a pool are on offer, and which were asked already.

A slate is K distinct pool indices; its order does not matter to "was it asked?", so slates
are compared by :func:`slate_keys`. :func:`draw_candidates` is the one candidate generator,
shared by the query optimizer and the env's candidate list: every unasked K-subset, or
``num`` distinct unasked ones drawn uniformly.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

MAX_ALL_SUBSETS = 5_000_000
"""The most K-subsets that are ever listed at once (every pair of a pool of ~3,160)."""


def all_subsets(pool_size: int, size: int) -> np.ndarray:
    """Every K-subset of ``range(pool_size)`` as sorted rows, shape (C(N, K), K)."""
    if size == 2:
        return np.stack(np.triu_indices(pool_size, k=1), axis=1)
    count = math.comb(pool_size, size)
    flat = np.fromiter(
        itertools.chain.from_iterable(itertools.combinations(range(pool_size), size)),
        dtype=np.intp, count=count * size,
    )
    return flat.reshape(count, size)


def check_listable(pool_size: int, size: int) -> int:
    """The number of K-subsets, or a ValueError naming ``num_candidates`` when there are too
    many to list."""
    total = math.comb(pool_size, size)
    if total > MAX_ALL_SUBSETS:
        raise ValueError(
            f"num_candidates: all {total:,} {size}-subsets of a pool of {pool_size} are too "
            f"many to list (more than {MAX_ALL_SUBSETS:,}); pass a number such as 10000"
        )
    return total


def check_drawable(pool_size: int, size: int, num: int) -> int:
    """``min(num, C(N, K))``, the number of slates a draw of ``num`` gives, or a ValueError
    naming ``num_candidates`` when that is more than :data:`MAX_ALL_SUBSETS`."""
    count = min(num, math.comb(pool_size, size))
    if count > MAX_ALL_SUBSETS:
        raise ValueError(
            f"num_candidates: {num:,} {size}-subsets of a pool of {pool_size} are too many "
            f"to draw at once (more than {MAX_ALL_SUBSETS:,}); pass a number such as 10000"
        )
    return count


def check_keyable(pool_size: int, size: int) -> None:
    """A ValueError naming ``query_size`` where :func:`slate_keys` would overflow int64
    (N^K > 2⁶³: asked slates would be asked again, new ones refused as asked)."""
    if pool_size**size > 2**63:
        raise ValueError(f"query_size: slates of K = {size} of a pool of N = {pool_size} are "
                         f"more than int64 keys can tell apart (N^K > 2^63); use a smaller K "
                         f"or pool")


def checked_slates(slates: Any, size: int, pool_size: int, name: str) -> np.ndarray:
    """``slates`` as a (C, K) integer array of slates of K different pool indices in
    [0, N), or a ValueError/TypeError naming ``name``."""
    try:
        array = np.asarray(slates)
    except ValueError:  # rows of different lengths
        array = np.asarray(slates, dtype=object)
    if array.size and not np.issubdtype(array.dtype, np.integer) and array.dtype != object:
        raise TypeError(f"{name}: expected integer pool indices, got {array.dtype} values")
    if array.ndim != 2 or array.shape[1] != size or array.dtype == object:
        raise ValueError(f"{name}: expected slates of {size} pool indices, shape (C, {size}), "
                         f"got shape {array.shape}")
    if array.size and (array.min() < 0 or array.max() >= pool_size):
        raise ValueError(f"{name}: pool indices must be in 0..{pool_size - 1}, got "
                         f"{array.min()}..{array.max()}")
    twice = (array[:, 0] == array[:, 1]).any() if size == 2 else not distinct_members(
        np.sort(array, axis=1)).all()  # pairs: no sort of a large candidate list
    if twice:
        raise ValueError(f"{name}: a slate names one trajectory twice")
    return array.astype(np.int64, copy=False)


def slate_keys(slates: np.ndarray, pool_size: int) -> np.ndarray:
    """An integer key per slate that ignores order: (C, K) → (C,) int64."""
    return sorted_slate_keys(np.sort(np.asarray(slates, dtype=np.int64), axis=1), pool_size)


def sorted_slate_keys(ordered: np.ndarray, pool_size: int) -> np.ndarray:
    """:func:`slate_keys` of slates whose members are sorted already: (..., K) → (...)
    int64, the members' digits in base N."""
    ordered = np.asarray(ordered, dtype=np.int64)
    if ordered.shape[-1] == 2:  # a multiply-add: a product over 2 columns is slower
        return ordered[..., 0] * pool_size + ordered[..., 1]
    return ordered @ (pool_size ** np.arange(ordered.shape[-1] - 1, -1, -1, dtype=np.int64))


def distinct_members(ordered: np.ndarray) -> np.ndarray:
    """Whether each slate of sorted members (..., K) has K different ones, shape (...)."""
    return np.all(ordered[..., 1:] > ordered[..., :-1], axis=-1)


_BROADCAST_LIMIT = 1 << 22  # elements of in_keys' broadcast temporary: 4 MiB of bools


def in_keys(keys: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Which ``keys`` (C,) occur in ``table`` (A,): a broadcast when its (C, A) temporary is
    small (fast for the env's short lists), else a sort."""
    if table.size <= 64 and keys.size * table.size <= _BROADCAST_LIMIT:
        return (keys[:, None] == table[None, :]).any(axis=1)
    return np.isin(keys, table)


def first_distinct(draws: np.ndarray, pool_size: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The slates of E rows of draws that count: each row's first occurrence, in draw order,
    of every slate of K distinct members.

    draws (E, L, K) pool indices → the slates with sorted members (E, L, K), their
    :func:`slate_keys` (E, L), and ``kept`` (E, L): True where the slate has K distinct
    members and its key does not occur earlier in its row.
    """
    count, length, size = draws.shape
    if size == 2:  # sorting pairs is a min and a max (a sort or reduce over 2 is slow)
        ordered = np.empty_like(draws)
        np.minimum(draws[..., 0], draws[..., 1], out=ordered[..., 0])
        np.maximum(draws[..., 0], draws[..., 1], out=ordered[..., 1])
        valid = ordered[..., 1] > ordered[..., 0]
    else:
        ordered = np.sort(draws, axis=2)
        valid = distinct_members(ordered)
    keys = sorted_slate_keys(ordered, pool_size)
    # a stable sort lines equal keys up in draw order: the first of each run is kept
    marked = np.where(valid, keys, -1)
    order = np.argsort(marked, axis=1, kind="stable")
    rows = np.arange(count)[:, None]  # indexing with it: take/put_along_axis cost ~10 µs more
    lined_up = marked[rows, order]
    leaders = np.ones((count, length), dtype=bool)
    np.not_equal(lined_up[:, 1:], lined_up[:, :-1], out=leaders[:, 1:])
    kept = np.zeros((count, length), dtype=bool)
    kept[rows, order] = leaders
    return ordered, keys, kept & valid


def _draw_plan(pool_size: int, size: int, num: int) -> str:
    """How :func:`random_subsets` draws ``num``: ``"all"`` of them, ``"list"`` (most of a
    listable set, from the list), ``"distinct"`` (rounds of K distinct members) or
    ``"independent"`` (rounds of K independent members)."""
    total = math.comb(pool_size, size)
    if num >= total:
        return "all"
    if 2 * num > total:  # the list is at most twice what is asked for; rounds near the
        return "list"  # total find fewer new slates each (a coupon collector: hours)
    return "distinct" if size * (size - 1) > 2 * pool_size * math.log(2) else "independent"


def draws_independently(pool_size: int, size: int, num: int) -> bool:
    """Whether :func:`random_subsets` of ``num`` starts with a round of ``2·num + 8`` slates of
    K independent members (``rng.integers(N, size=(2·num + 8, K))``) — what
    :mod:`prefgym.envs.candidate_draws` repeats for many envs at once."""
    return _draw_plan(pool_size, size, num) == "independent"


def random_subsets(pool_size: int, size: int, num: int, rng: np.random.Generator) -> np.ndarray:
    """``num`` distinct K-subsets drawn uniformly, as sorted rows, shape (num, K).

    When ``num`` is at least C(N, K), every subset, in order; when it is more than half of
    them, ``num`` of the list without replacement, in random order.
    Else drawn in rounds of ``2·(num − found) + 8`` slates (:func:`first_distinct` keeps the
    new distinct ones), each of K independent members — or K distinct ones where independent
    members repeat one more often than not (K(K − 1) > 2N ln 2). (Near the total, or with K
    near N, independent draws were mostly repeats: 19,899 of 19,900 pairs took 13 s.)
    """
    plan = _draw_plan(pool_size, size, num)
    if plan == "all":
        return all_subsets(pool_size, size)
    if plan == "list":
        subsets = all_subsets(pool_size, size)
        return subsets[rng.choice(len(subsets), num, replace=False)]
    distinct = plan == "distinct"
    found = np.empty((0, size), dtype=np.int64)
    while len(found) < num:
        rounds = 2 * (num - len(found)) + 8
        draws = (np.argsort(rng.random((rounds, pool_size)), axis=1)[:, :size] if distinct
                 else rng.integers(pool_size, size=(rounds, size)))
        ordered, _, kept = first_distinct(np.concatenate([found, draws])[None], pool_size)
        found = ordered[0][kept[0]]
    return found[:num]


def top_set(values: np.ndarray, count: int) -> np.ndarray:
    """The indices of the ``count`` largest ``values`` (C,), in index order, with the lowest
    indices of a tie at the cut: the same set on every CPU (which members of a tie
    ``argpartition`` takes depends on its SIMD kernel)."""
    if count >= values.size:
        return np.arange(values.size)
    if count <= 0:
        return np.arange(0)
    cut = values[np.argpartition(-values, count - 1)[count - 1]]
    above = values > cut
    if np.count_nonzero(above) < count:  # a tie at the cut: its lowest indices
        tied = np.flatnonzero(values == cut)
        above[tied[:count - np.count_nonzero(above)]] = True
    return np.flatnonzero(above)


def draw_candidates(
    pool_size: int,
    size: int,
    num: int | None,
    rng: np.random.Generator,
    asked: np.ndarray,
) -> np.ndarray:
    """Unasked candidate slates, shape (C, K), C ≤ ``num``.

    Parameters
    ----------
    pool_size, size : int
        N and K.
    num : int or None
        None: every unasked K-subset, in order (at most :data:`MAX_ALL_SUBSETS` subsets).
        An int: that many distinct unasked K-subsets drawn uniformly (all that remain, in
        random order, when fewer do); at most :data:`MAX_ALL_SUBSETS` of them.
    rng : numpy.random.Generator
    asked : ndarray, shape (A,)
        :func:`slate_keys` of the slates to leave out.
    """
    if num is None:
        check_listable(pool_size, size)
        slates = all_subsets(pool_size, size)
        return slates[~in_keys(slate_keys(slates, pool_size), asked)] if asked.size else slates
    check_drawable(pool_size, size, num)
    total = math.comb(pool_size, size)
    drawn = random_subsets(pool_size, size, min(total, num + asked.size), rng)
    if len(drawn) == total:  # the whole set: put it in random order
        drawn = drawn[rng.permutation(total)]
    if asked.size:
        drawn = drawn[~in_keys(slate_keys(drawn, pool_size), asked)]
    return drawn[:num]


def drop_asked(slates: np.ndarray, scores: np.ndarray, asked: np.ndarray, pool_size: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """The slates (S, K) and their scores (S,) whose keys are not in ``asked`` (A,)."""
    if not asked.size:
        return slates, scores
    keep = ~in_keys(slate_keys(slates, pool_size), asked)
    return slates[keep], scores[keep]
