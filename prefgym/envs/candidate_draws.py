"""Candidate lists of E envs drawn at once, each exactly what :func:`draw_candidates` gives.

Every env draws from its own generator (one ``integers`` call per env, the first round of
:func:`prefgym.candidates.random_subsets`); de-duplicating
(:func:`~prefgym.candidates.first_distinct`, as that round does), leaving out asked
slates and cutting to C are then done for all E draws as one array computation. A row
whose first round does not hold enough distinct slates (a small pool, or most of it
asked) has its generator put back and takes the scalar :func:`draw_candidates` path, and
so does a row whose draw starts otherwise (:func:`~prefgym.candidates.draws_independently`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from prefgym.candidates import draw_candidates, draws_independently, first_distinct


def draw_candidate_stack(
    pool_size: int,
    size: int,
    num: int,
    rngs: Sequence[np.random.Generator],
    asked: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Unasked candidate slates for E envs, padded to ``num``.

    Parameters
    ----------
    pool_size, size, num : int
        N, K and C.
    rngs : sequence of E numpy.random.Generator
        Each env's candidate stream.
    asked : ndarray of int64, shape (E, A)
        :func:`~prefgym.candidates.slate_keys` of each env's asked slates, padded with −1
        (row e's keys are ``asked[e][asked[e] >= 0]``).

    Returns
    -------
    slates : ndarray, shape (E, C, K)
        Row e starts with ``draw_candidates(N, K, C, rngs[e], keys of row e)``; zeros after.
    mask : ndarray of int8, shape (E, C)
        1 for a drawn slate, 0 for padding.
    """
    count = len(rngs)
    if count == 1:  # one env: the scalar generator itself
        return _padded([draw_candidates(pool_size, size, num, rngs[0], _row(asked, 0))],
                       num, size)
    total = math.comb(pool_size, size)
    wanted = np.minimum(total, num + np.count_nonzero(asked >= 0, axis=1))
    states, draws = [], []
    for rng, want in zip(rngs, wanted.tolist(), strict=True):
        states.append(rng.bit_generator.state)
        draws.append(rng.integers(pool_size, size=(2 * want + 8, size))
                     if draws_independently(pool_size, size, want)
                     else np.zeros((0, size), dtype=np.int64))
    length = max(len(draw) for draw in draws)
    stacked = np.zeros((count, length, size), dtype=np.int64)  # zero rows repeat: never valid
    for row, draw in enumerate(draws):
        stacked[row, : len(draw)] = draw
    ordered, keys, kept = first_distinct(stacked, pool_size)
    rank = np.cumsum(kept, axis=1)
    found = kept & (rank <= wanted[:, None])
    if asked.size:
        found &= ~_in_rows(keys, asked, pool_size**size)
    chosen = found & (np.cumsum(found, axis=1) <= num)
    independent = np.array([len(draw) > 0 for draw in draws])
    enough = (rank[:, -1] >= wanted) & independent if length else wanted < 0
    slates = np.zeros((count, num, size), dtype=np.intp)
    mask = np.zeros((count, num), dtype=np.int8)
    # an enough row keeps exactly C: its first `wanted` distinct slates less ≤ A asked ones
    slates[enough] = ordered[chosen & enough[:, None]].reshape(-1, num, size)
    mask[enough] = 1
    for row in np.flatnonzero(~enough).tolist():
        rngs[row].bit_generator.state = states[row]
        fresh = draw_candidates(pool_size, size, num, rngs[row], _row(asked, row))
        slates[row, : len(fresh)] = fresh
        mask[row, : len(fresh)] = 1
    return slates, mask


def _padded(drawn: Sequence[np.ndarray], num: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Slate lists of up to ``num`` rows each, as (E, num, K) slates and an (E, num) mask."""
    slates = np.zeros((len(drawn), num, size), dtype=np.intp)
    mask = np.zeros((len(drawn), num), dtype=np.int8)
    for row, fresh in enumerate(drawn):
        slates[row, : len(fresh)] = fresh
        mask[row, : len(fresh)] = 1
    return slates, mask


def _row(asked: np.ndarray, row: int) -> np.ndarray:
    """Row ``row``'s asked keys, without the padding."""
    return asked[row][asked[row] >= 0]


def _in_rows(keys: np.ndarray, tables: np.ndarray, span: int) -> np.ndarray:
    """Whether ``keys[e, i]`` (in [−1, span)) is in row e of ``tables`` (E, A) (keys in
    [0, span), padded with −1), shape (E, L): one sorted search, each row shifted into a
    range of its own. (A −1 key, an invalid draw, may match the padding: it is never kept.)"""
    count = len(tables)
    if count * (span + 2) >= 2**62:  # shifted keys would overflow: row by row
        return np.stack([np.isin(row, table) for row, table in zip(keys, tables, strict=True)])
    shifts = np.arange(count, dtype=np.int64)[:, None] * (span + 2)
    table = np.sort((tables + shifts).ravel())
    flat = keys + shifts
    return table[np.minimum(np.searchsorted(table, flat), table.size - 1)] == flat
