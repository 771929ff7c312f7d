"""The env's two action modes: which slates an action asks, and which places it wastes.

- :class:`CandidateActions` (``action_mode="candidates"``): ``Discrete(C)``, or
  ``MultiDiscrete([C] * b)`` for a batch — indices into a candidate list of C unasked
  slates, redrawn after every step (or every K-subset, fixed, with ``num_candidates=None``).
- :class:`SlateActions` (``action_mode="slates"``): ``MultiDiscrete([N] * (K·b))`` — the
  pool indices of b slates of K trajectories, row after row.

Both work on stacks of E envs (``draw``, ``places``), which the vector env calls; the
single env's ``refresh`` and ``decode`` are those for E = 1.

Every action inside the action space may be sent. A masked or padded candidate, a slate
that shows one trajectory twice or was asked already, and a repeat within a batch each
waste their place (they spend a query and ask nothing). An action outside the action space
is a ValueError.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from prefgym._validation import is_integer
from prefgym.candidates import (
    all_subsets,
    check_drawable,
    check_listable,
    distinct_members,
    in_keys,
    slate_keys,
    sorted_slate_keys,
)
from prefgym.envs.candidate_draws import draw_candidate_stack


def action_indices(action: Any, shape: tuple[int, ...], high: int) -> np.ndarray:
    """``action`` as an int64 array of ``shape`` with every entry in [0, high), or a
    ValueError (the vector env passes (E, count) actions, the single env (count,))."""
    array = np.asarray(action)
    if array.dtype == object or not (np.issubdtype(array.dtype, np.integer) or (
            np.issubdtype(array.dtype, np.floating) and np.all(np.isfinite(array))
            and np.all(array == np.round(array)))):  # ±inf: a cast warning, then garbage
        raise ValueError(f"action: expected integers, got {action!r}")
    values = array.astype(np.int64)
    if values.size != math.prod(shape):
        raise ValueError(f"action: expected {math.prod(shape)} indices, got {values.size}")
    values = values.reshape(shape)
    if np.any(values < 0) or np.any(values >= high):
        raise ValueError(f"action: every index must lie in 0..{high - 1} (the action space), "
                         f"got {values.tolist()}")
    return values


def within_budget(asking: Any, wasting: Any, room: Any) -> tuple[Any, Any]:
    """How many of a step's ``asking`` slates and ``wasting`` wasted places are spent with
    ``room`` queries left (the slates first, in order): ints, or arrays (E,) for E envs."""
    asked = np.minimum(asking, room)
    return asked, np.minimum(wasting, room - asked)


def _indices(action: Any, count: int, high: int) -> list[int]:
    """``action`` as ``count`` integers in [0, high), or a ValueError."""
    if count == 1 and is_integer(action):
        if not 0 <= action < high:  # the common case, checked without building an array
            raise ValueError(f"action: every index must lie in 0..{high - 1} (the action "
                             f"space), got {[int(action)]}")
        return [int(action)]
    return action_indices(action, (count,), high).tolist()


def _repeats(keys: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """Whether each place's key (E, b) equals a ``counted`` (E, b) earlier place's."""
    same = (keys[:, :, None] == keys[:, None, :]) & counted[:, None, :]
    return np.any(same & np.tri(keys.shape[1], k=-1, dtype=bool), axis=2)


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
        self.num_candidates = (check_listable(pool_size, size) if self._fixed
                               else check_drawable(pool_size, size, num_candidates))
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

    def draw(self, asked: np.ndarray, rngs: Sequence[np.random.Generator]
             ) -> tuple[np.ndarray, np.ndarray]:
        """Candidate lists of E envs without their ``asked`` slate keys (E, A), padded
        with −1: slates (E, C, K) and mask (E, C)."""
        if self._fixed:
            mask = np.stack([~in_keys(self._keys, keys[keys >= 0]) for keys in asked])
            return (np.broadcast_to(self.slates, (len(asked),) + self.slates.shape),
                    mask.astype(np.int8))
        return draw_candidate_stack(self.pool_size, self.size, self.num_candidates, rngs, asked)

    def refresh(self, asked: np.ndarray, rng: np.random.Generator) -> None:
        """A new candidate list without the ``asked`` slate keys (A,)."""
        slates, mask = self.draw(asked[None], [rng])
        self.slates, self.mask = slates[0], mask[0]

    def offer(self, slates: np.ndarray) -> None:
        """A candidate list chosen elsewhere (the large-pool search): up to C unasked
        slates (S, K), padded with masked zeros."""
        self.slates = np.zeros((self.num_candidates, self.size), dtype=np.intp)
        self.slates[: len(slates)] = slates
        self.mask = np.zeros(self.num_candidates, dtype=np.int8)
        self.mask[: len(slates)] = 1

    def places(self, indices: np.ndarray, mask: np.ndarray, asked: np.ndarray) -> np.ndarray:
        """Which places of E actions (E, b) ask their candidate (the rest are wasted: masked,
        or a repeat within the action), given the candidate masks (E, C); shape (E, b)."""
        valid = np.take_along_axis(mask, indices, axis=1) == 1
        if self.batch_size == 1:
            return valid
        return valid & ~_repeats(indices, np.ones_like(valid))

    def decode(self, action: Any, asked: np.ndarray) -> tuple[list[np.ndarray], int]:
        """The slates ``action`` asks, in order, and how many places it wastes."""
        indices = _indices(action, self.batch_size, self.num_candidates)
        if self.batch_size == 1:  # one place: no repeats, and no arrays to build
            return ([self.slates[indices[0]]], 0) if self.mask[indices[0]] else ([], 1)
        asks = self.places(np.array([indices]), self.mask[None], asked[None])[0]
        slates = [self.slates[i] for i, ok in zip(indices, asks.tolist(), strict=True) if ok]
        return slates, self.batch_size - len(slates)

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

    def draw(self, asked: np.ndarray, rngs: Sequence[np.random.Generator]) -> None:
        """Nothing to draw."""

    def refresh(self, asked: np.ndarray, rng: np.random.Generator) -> None:
        """Nothing to redraw."""

    def places(self, indices: np.ndarray, mask: None, asked: np.ndarray) -> np.ndarray:
        """Which slates of E actions (E, K·b) ask (the rest repeat a trajectory, were asked
        before — row e of ``asked``, slate keys padded with −1 — or repeat a slate of the
        action); (E, b)."""
        rows = indices.reshape(len(indices), self.batch_size, self.size)
        ordered = np.sort(rows, axis=2)
        distinct = distinct_members(ordered)
        keys = sorted_slate_keys(ordered, self.pool_size)
        fresh = distinct & ~np.stack([in_keys(row, table[table >= 0])
                                      for row, table in zip(keys, asked, strict=True)])
        return fresh & ~_repeats(keys, fresh)

    def decode(self, action: Any, asked: np.ndarray) -> tuple[list[np.ndarray], int]:
        """The slates ``action`` asks, in order, and how many places it wastes (``asked``:
        the slate keys asked before this step)."""
        indices = np.array([_indices(action, self.size * self.batch_size, self.pool_size)],
                           dtype=np.intp)
        asks = self.places(indices, None, asked[None])[0]
        rows = indices.reshape(self.batch_size, self.size)
        slates = [row for row, ok in zip(rows, asks.tolist(), strict=True) if ok]
        return slates, self.batch_size - len(slates)

    def masks(self) -> np.ndarray:
        """Every index is allowed in every place: (K·b·N,) booleans (MaskablePPO's format)."""
        return np.ones(self.size * self.batch_size * self.pool_size, dtype=bool)


ACTION_MODES = ("candidates", "slates")
