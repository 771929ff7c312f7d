"""Rewards of the query-selection env: one function per name, one signature.

``reward(bits, before, after) -> rewards`` over E envs at once (the single env is E = 1):
the expected information of each place of the step, ``bits`` (E, b) (0 for a wasted place
or a skipped query), and the reward's measure (:data:`REWARD_MEASURES`: alignment, or
Kendall's τ) before and after the step, (E,) each.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Reward = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def measure_gain(bits: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Change in the measure over the step (sums to final − initial)."""
    return after - before


def information_gain(bits: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Expected information of the asked queries, in bits, under the belief before each
    (needs no w*; a skipped query earns 0)."""
    return bits.sum(axis=1)


REWARDS: dict[str, Reward] = {"alignment": measure_gain, "ranking": measure_gain,
                              "info_gain": information_gain}
"""Env rewards by name (the ``reward`` option)."""

REWARD_MEASURES: dict[str, str | None] = {"alignment": "alignment", "ranking": "kendall_tau",
                                          "info_gain": None}
"""What each reward measures the change of: alignment Σ π_m cos(w_m, w*), Kendall's τ of the
belief's mean utility with the true reward over the pool (:mod:`prefgym.metrics`), or
nothing (information needs no truth)."""
