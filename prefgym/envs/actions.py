"""The env's two action modes: which slates an action asks, and which places it wastes.

- :class:`CandidateActions` (``action_mode="candidates"``): ``Discrete(C)``, or
  ``MultiDiscrete([C] * b)`` for a batch — indices into a candidate list of C unasked
  slates, redrawn after every step (or every K-subset, fixed, with ``num_candidates=None``).
- :class:`SlateActions` (``action_mode="slates"``): ``MultiDiscrete([N] * (K·b))`` — the
  pool indices of b slates of K trajectories, row after row.

Every action inside the action space may be sent. A masked or padded candidate, a slate
that shows one trajectory twice or was asked already, and a repeat within a batch each
waste their place (they spend a query and ask nothing). An action outside the action space
is a ValueError.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from prefgym.candidates import all_subsets, check_listable, draw_candidates, in_keys, slate_keys


def _indices(action: Any, count: int, high: int) -> list[int]:
    """``action`` as ``count`` integers in [0, high), or a ValueError."""
    if count == 1 and isinstance(action, int | np.integer) and not isinstance(action, bool):
        if not 0 <= action < high:  # the common case, checked without building an array
            raise ValueError(f"action: every index must lie in 0..{high - 1} (the action "
                             f"space), got {[int(action)]}")
        return [int(action)]
    array = np.asarray(action)
    if array.dtype == object or not (np.issubdtype(array.dtype, np.integer) or (
            np.issubdtype(array.dtype, np.floating) and np.all(array == np.round(array)))):
        raise ValueError(f"action: expected integers, got {action!r}")
    values = array.astype(np.int64).ravel()
    if values.size != count:
        raise ValueError(f"action: expected {count} indices, got {values.size}")
    if np.any(values < 0) or np.any(values >= high):
        raise ValueError(f"action: every index must lie in 0..{high - 1} (the action space), "
                         f"got {values.tolist()}")
    return values.tolist()


class CandidateActions:
    """Actions that pick among a list of C candidate slates.

    Parameters
    ----------
    pool_size, size, batch_size : int
        N, K, b.
    num_candidates : int or None
        C random unasked slates per step; None: every K-subset, in a fixed order (action i
        is always subset i), asked ones masked.
    """

    name = "candidates"

    def __init__(self, pool_size: int, size: int, batch_size: int,
                 num_candidates: int | None) -> None:
        self.pool_size, self.size, self.batch_size = pool_size, size, batch_size
        self._fixed = num_candidates is None
        total = check_listable(pool_size, size) if self._fixed else math.comb(pool_size, size)
        self.num_candidates = total if self._fixed else min(num_candidates, total)
        if batch_size > self.num_candidates:
            raise ValueError(f"batch_size: {batch_size} is more than the "
                             f"{self.num_candidates} candidates")
        self.space = (spaces.Discrete(self.num_candidates) if batch_size == 1
                      else spaces.MultiDiscrete([self.num_candidates] * batch_size))
        self.slates = (all_subsets(pool_size, size) if self._fixed
                       else np.zeros((self.num_candidates, size), dtype=np.intp))
        # The fixed list's keys, computed once (every step only re-masks them).
        self._keys = slate_keys(self.slates, pool_size) if self._fixed else None
        self.mask = np.zeros(self.num_candidates, dtype=np.int8)

    def refresh(self, asked: np.ndarray, rng: np.random.Generator) -> None:
        """A new candidate list without the ``asked`` slate keys (A,)."""
        if self._fixed:
            self.mask = (~in_keys(self._keys, asked)).astype(np.int8)
            return
        fresh = draw_candidates(self.pool_size, self.size, self.num_candidates, rng, asked)
        self.slates = np.zeros((self.num_candidates, self.size), dtype=np.intp)
        self.slates[: len(fresh)] = fresh
        self.mask = np.zeros(self.num_candidates, dtype=np.int8)
        self.mask[: len(fresh)] = 1

    def decode(self, action: Any, is_asked: Any) -> tuple[list[np.ndarray], int]:
        """The slates ``action`` asks, in order, and how many places it wastes."""
        slates, seen, wasted = [], set(), 0
        for index in _indices(action, self.batch_size, self.num_candidates):
            if not self.mask[index] or index in seen:
                wasted += 1
                continue
            seen.add(index)
            slates.append(self.slates[index])
        return slates, wasted

    def masks(self) -> np.ndarray:
        """Legal actions as sb3-contrib's MaskablePPO expects: (b·C,) booleans."""
        return np.tile(self.mask.astype(bool), self.batch_size)


class SlateActions:
    """Actions that name b slates of K trajectories straight from the pool.

    Parameters
    ----------
    pool_size, size, batch_size : int
        N, K, b.
    """

    name = "slates"

    def __init__(self, pool_size: int, size: int, batch_size: int) -> None:
        self.pool_size, self.size, self.batch_size = pool_size, size, batch_size
        if batch_size > math.comb(pool_size, size):
            raise ValueError(f"batch_size: {batch_size} is more than the "
                             f"{math.comb(pool_size, size)} {size}-subsets of the pool")
        self.space = spaces.MultiDiscrete([pool_size] * (size * batch_size))

    def refresh(self, asked: np.ndarray, rng: np.random.Generator) -> None:
        """Nothing to redraw."""

    def decode(self, action: Any, is_asked: Any) -> tuple[list[np.ndarray], int]:
        """The slates ``action`` asks, in order, and how many places it wastes
        (``is_asked(slates) -> bool mask`` says which were asked before this step)."""
        rows = np.array(_indices(action, self.size * self.batch_size, self.pool_size),
                        dtype=np.intp).reshape(self.batch_size, self.size)
        distinct = np.array([len(set(row.tolist())) == self.size for row in rows])
        keys = slate_keys(rows, self.pool_size)
        fresh = distinct & ~np.asarray(is_asked(rows), dtype=bool)
        slates, seen = [], set()
        for row, key, ok in zip(rows, keys.tolist(), fresh, strict=True):
            if ok and key not in seen:
                seen.add(key)
                slates.append(row)
        return slates, self.batch_size - len(slates)

    def masks(self) -> np.ndarray:
        """Every index is allowed in every place: (K·b·N,) booleans (MaskablePPO's format)."""
        return np.ones(self.size * self.batch_size * self.pool_size, dtype=bool)


ACTION_MODES = ("candidates", "slates")
