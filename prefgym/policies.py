"""Query-selection policies for the environment: the classic optimizers as baselines.

A policy is called on an env (wrapped or not) and returns either an action for
``env.step`` or an :class:`Ask` — slates of pool indices to put through ``env.ask``.
:func:`act` carries out either.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from prefgym import acquisition as acq
from prefgym._validation import choice
from prefgym.batch import BATCH_METHODS
from prefgym.optimizer import QueryOptimizer

_SCOPES = ("pool", "candidates")


@dataclass(frozen=True)
class Ask:
    """A decision to ask these slates, shape (b, K) pool indices, through ``env.ask``."""

    slates: np.ndarray


class BaselinePolicy:
    """An acquisition function + batch method acting in a :class:`QuerySelectionEnv`.

    Parameters
    ----------
    acquisition : str
        Any of ``prefgym.acquisition.ACQUISITIONS``.
    batch_method : str
        Any of ``prefgym.batch.BATCH_METHODS``.
    over : str
        ``"pool"`` (the method as published: every K-subset of the pool, or
        ``num_candidates`` random ones, asked through ``env.ask``) or ``"candidates"`` (only
        the env's current candidate list, returned as an action — what a learned policy
        sees; score-based acquisitions only).
    num_candidates : int or None
        With ``over="pool"``: None scores every K-subset.
    top_candidates : int
        B for the non-greedy batch methods.
    """

    def __init__(
        self,
        acquisition: str,
        batch_method: str = "greedy",
        *,
        over: str = "pool",
        num_candidates: int | None = None,
        top_candidates: int = 100,
    ) -> None:
        self.acquisition = choice(acquisition, "acquisition", acq.ACQUISITIONS)
        self.batch_method = choice(batch_method, "batch_method", BATCH_METHODS)
        self.over = choice(over, "over", _SCOPES)
        if self.over == "candidates" and self.acquisition in acq.PLANNER_ACQUISITIONS:
            raise ValueError(f"over: {self.acquisition!r} plans over the whole pool; use "
                             "over='pool' for it")
        self.num_candidates = num_candidates
        self.top_candidates = top_candidates
        self.name = acquisition if batch_method == "greedy" else f"{acquisition}+{batch_method}"
        self._optimizers: dict[tuple, QueryOptimizer] = {}

    def _optimizer(self, env: Any) -> QueryOptimizer:
        key = (env.query_type, env.batch_size)
        if key not in self._optimizers:
            self._optimizers[key] = QueryOptimizer(
                self.acquisition, self.batch_method, env.batch_size,
                query_type=env.query_type, num_candidates=self.num_candidates,
                top_candidates=self.top_candidates,
            )
        return self._optimizers[key]

    def __call__(self, env: gym.Env) -> Any:
        """The next decision for ``env``: an :class:`Ask` (over the pool) or an action."""
        base = env.unwrapped
        optimizer = self._optimizer(base)
        if self.over == "pool":
            selection = optimizer.select(base.belief, base.trajectories, base.np_random,
                                         allow_fewer=True)
            if len(selection.slates):
                return Ask(selection.slates)
            # Every slate of a small pool has been asked: an action that asks nothing (every
            # candidate is masked), so the budget runs out with the curve flat.
            return 0 if base.batch_size == 1 else np.zeros(base.batch_size, dtype=np.int64)
        legal = np.flatnonzero(base.candidate_mask)
        slates = base.candidate_slates[legal]
        if self.acquisition == "random":
            scores = acq.random_scores(len(legal), base.np_random)
        else:
            scores = optimizer.scores(base.belief, base.trajectories, slates)
        picks = legal[optimizer.choose(scores, slates, base.trajectories)] if len(legal) else legal
        if len(picks) < base.batch_size:  # fewer legal candidates than b: pad (counted invalid)
            picks = np.concatenate([picks, np.zeros(base.batch_size - len(picks), dtype=int)])
        return int(picks[0]) if base.batch_size == 1 else picks.astype(np.int64)

    def __repr__(self) -> str:
        return f"BaselinePolicy({self.acquisition!r}, {self.batch_method!r}, over={self.over!r})"


def load(path: str | Path) -> Any:
    """A learned policy saved by ``prefgym train`` (a ``model.zip``), usable like a baseline."""
    from prefgym.learned import load_policy

    return load_policy(path)


def make(name: str, batch_method: str = "greedy", **options: Any) -> Any:
    """A policy by name: an acquisition (``mutual_information``, ``random``, ...) or
    ``ppo:PATH`` for a learned policy saved by ``prefgym train``.

    ``options`` go to :class:`BaselinePolicy` (``over``, ``num_candidates``,
    ``top_candidates``).
    """
    if isinstance(name, str) and name.startswith("ppo:"):
        return load(name[len("ppo:"):])
    valid = [*acq.ACQUISITIONS, "ppo:PATH"]
    if name not in acq.ACQUISITIONS:
        choice(name, "policy", valid)
    return BaselinePolicy(name, batch_method, **options)


def carry_out(decision: Any, env: gym.Env) -> tuple[Any, float, bool, bool, dict[str, Any]]:
    """Step ``env`` with an action, or ask an :class:`Ask`'s slates; returns the step tuple."""
    if isinstance(decision, Ask):
        return env.unwrapped.ask(decision.slates)
    return env.step(decision)


def act(policy: Any, env: gym.Env) -> tuple[Any, float, bool, bool, dict[str, Any]]:
    """Let ``policy`` decide on ``env`` and carry the decision out; returns the step tuple."""
    return carry_out(policy(env), env)
