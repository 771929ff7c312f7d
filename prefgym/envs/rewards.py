"""Rewards of the query-selection env: one function per name, one signature.

``reward(asked, before, after) -> float`` over the queries asked in a step (their
:class:`~prefgym.loop.Asked` records; wasted places ask nothing) and the alignment before
and after the step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from prefgym.loop import Asked

Reward = Callable[[Sequence[Asked], float, float], float]


def alignment_gain(asked: Sequence[Asked], before: float, after: float) -> float:
    """Change in alignment Σ π_m cos(w_m, w*) over the step (sums to final − initial)."""
    return after - before


def information_gain(asked: Sequence[Asked], before: float, after: float) -> float:
    """Expected information of the asked queries, in bits, under the belief before each
    (needs no w*; a skipped query earns 0)."""
    return float(sum(record.expected_bits for record in asked))


REWARDS: dict[str, Reward] = {"alignment": alignment_gain, "info_gain": information_gain}
"""Env rewards by name (the ``reward`` option)."""
