"""The classic query optimizers as baseline policies of the env: they act through env actions.

A :class:`BaselinePolicy` returns an action in whichever mode the env is in: in slate mode
the method as published — it scores the pool (every K-subset or ``num_candidates`` random
ones) and names the chosen slates; in candidate mode it scores the env's candidate list and
names the best candidates, as a learned policy would. It reads only public views — the
observation, ``env.unwrapped.belief`` and ``.trajectories``, the asked slates and the
candidate list — and draws from its own generator, seeded at :meth:`BaselinePolicy.reset`
from the episode's seed. Any Gymnasium wrapper may sit between it and the env.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from prefgym import acquisition as acq
from prefgym._validation import choice
from prefgym.batch import BATCH_METHODS
from prefgym.optimizer import QueryOptimizer
from prefgym.streams import policy_generator


class BaselinePolicy:
    """An acquisition function + batch method acting in a :class:`QuerySelectionEnv`.

    Parameters
    ----------
    acquisition : str
        Any of :data:`prefgym.acquisition.ACQUISITIONS`.
    batch_method : str
        Any of :data:`prefgym.batch.BATCH_METHODS`.
    num_candidates : int or None
        In slate mode, random slates scored per decision (None: every K-subset).
    top_candidates : int
        B for the batch methods.

    Attributes
    ----------
    action_mode : str
        ``"slates"``: the mode this policy is meant for (it acts in both; planners need it).
    """

    action_mode = "slates"

    def __init__(
        self,
        acquisition: str,
        batch_method: str = "greedy",
        *,
        num_candidates: int | None = None,
        top_candidates: int = 100,
    ) -> None:
        self.acquisition = choice(acquisition, "acquisition", acq.ACQUISITIONS)
        self.batch_method = choice(batch_method, "batch_method", BATCH_METHODS)
        self.num_candidates = num_candidates
        self.top_candidates = top_candidates
        self.name = acquisition if batch_method == "greedy" else f"{acquisition}+{batch_method}"
        self._optimizers: dict[tuple, QueryOptimizer] = {}
        self._rng = policy_generator(None)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reseed this policy's own generator from the episode's seed."""
        self._rng = policy_generator(seed)

    def _optimizer(self, env: Any) -> QueryOptimizer:
        key = (env.query_type, env.batch_size)
        if key not in self._optimizers:
            self._optimizers[key] = QueryOptimizer(
                self.acquisition, self.batch_method, env.batch_size,
                query_type=env.query_type, num_candidates=self.num_candidates,
                top_candidates=self.top_candidates,
            )
        return self._optimizers[key]

    def __call__(self, observation: Any, env: gym.Env) -> Any:
        """The next action for ``env`` (wrapped or not; the observation itself is not needed:
        the belief and candidate list are read from the env's public views)."""
        base = env.unwrapped
        optimizer = self._optimizer(base)
        if base.action_mode == "slates":
            return self._slate_action(optimizer, base)
        if optimizer.plans:
            raise ValueError(f"env: {self.acquisition!r} plans slates from the whole pool; make "
                             "the env with action_mode='slates' for it")
        legal = np.flatnonzero(base.candidate_mask)
        slates = base.candidate_slates[legal]
        picks = legal[:0]
        if len(legal):
            scores = optimizer.scores(base.belief, base.trajectories, slates, self._rng)
            picks = legal[optimizer.choose(scores, slates, base.trajectories)]
        if len(picks) < base.batch_size:  # fewer legal candidates than b: masked ones, wasted
            picks = np.concatenate([picks, np.zeros(base.batch_size - len(picks), dtype=int)])
        return int(picks[0]) if base.batch_size == 1 else picks.astype(np.int64)

    def _slate_action(self, optimizer: QueryOptimizer, base: Any) -> np.ndarray:
        asked = base.asked_slates
        selection = optimizer.select(base.belief, base.trajectories, self._rng, exclude=asked,
                                     allow_fewer=True)
        slates = list(selection.slates)
        # Fewer unasked slates than b (a small pool late in an episode): the other places
        # repeat an asked slate, which the env counts as wasted.
        filler = slates[0] if slates else np.asarray(asked[0])
        slates += [filler] * (base.batch_size - len(slates))
        return np.concatenate(slates).astype(np.int64)

    def __repr__(self) -> str:
        return f"BaselinePolicy({self.acquisition!r}, {self.batch_method!r})"
