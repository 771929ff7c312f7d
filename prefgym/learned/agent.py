"""A trained model acting in the env like a baseline policy: ``policy(observation, env)``."""

from __future__ import annotations

import os
import pickle
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib import MaskablePPO
from scipy.special import softmax

from prefgym._validation import boolean, observed_mask, policy_env
from prefgym.learned import model_file
from prefgym.learned.sb3_policy import CandidatePolicy
from prefgym.streams import policy_generator


class LearnedPolicy:
    """A :class:`CandidatePolicy` choosing among a :class:`QuerySelectionEnv`'s candidates.

    Each call reads the observation it is given (belief summary, candidates, their
    utilities and the mask); nothing is kept between calls. Works for any number of
    candidates C and feature dimension d (the scorer is equivariant and dimension-agnostic),
    also where they differ from training.

    Parameters
    ----------
    policy : CandidatePolicy
    name : str
        Shown in tables (``ppo:PATH`` for a loaded model).
    deterministic : bool
        Highest-logit legal candidates (default) or a sample from the masked softmax.
    seed : int or None
        For sampling only; :meth:`reset` reseeds it from each episode's seed.
    """

    action_mode = "candidates"

    def __init__(
        self, policy: CandidatePolicy, name: str = "ppo", *, deterministic: bool = True,
        seed: int | None = None,
    ) -> None:
        if not isinstance(policy, CandidatePolicy):
            raise TypeError(f"policy: expected a CandidatePolicy, got {type(policy).__name__}")
        if not isinstance(name, str):  # 5 was taken, and shown as 5 in tables
            raise TypeError(f"name: expected a str, got {type(name).__name__}")
        self.policy = policy
        self.name = name
        self.deterministic = boolean(deterministic, "deterministic")
        self._rng = policy_generator(seed)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reseed the sampling generator from the episode's seed."""
        self._rng = policy_generator(seed)

    def __call__(self, observation: dict[str, np.ndarray], env: gym.Env) -> int | np.ndarray:
        """The next action: an int (``batch_size`` 1) or b distinct candidate indices."""
        base = policy_env(env)
        if base.action_mode != "candidates":
            raise ValueError("env: a learned policy chooses among the env's candidates; make "
                             "the env with action_mode='candidates'")
        mask = observed_mask(observation, base)
        trained_on = set(self.policy.observation_space.spaces) - self.policy.own_keys
        lists = {key for key in trained_on if key.endswith("_candidates")}  # kinds of question
        if not trained_on <= set(observation) or lists != {
                key for key in observation if key.endswith("_candidates")}:
            raise ValueError(f"env: {self.name} was trained on observations with "
                             f"{sorted(trained_on)}; this env's have {sorted(observation)} "
                             "(a policy of another kind of env)")
        logits = self.policy.candidate_logits(observation)
        picks: list[int] = []
        for slot in range(base.batch_size):
            legal = mask.copy()
            legal[picks] = False  # no candidate twice in one batch
            if not legal.any():
                picks.append(0)  # nothing left to ask: the env counts it as wasted
                continue
            head = logits[min(slot, len(logits) - 1)]
            picks.append(self._choose(np.where(legal, head, -np.inf)))
        return picks[0] if base.batch_size == 1 else np.asarray(picks, dtype=np.int64)

    def _choose(self, logits: np.ndarray) -> int:
        if self.deterministic:
            return int(np.argmax(logits))
        return int(self._rng.choice(len(logits), p=softmax(logits)))

    def __repr__(self) -> str:
        return f"LearnedPolicy({self.name!r}, deterministic={self.deterministic})"


def load_policy(path: str | os.PathLike, *, deterministic: bool = True) -> LearnedPolicy:
    """The policy saved by ``prefgym train`` at ``path`` (a ``model.zip`` or its folder).

    Sets torch to one thread (small networks run many times faster that way).
    """
    deterministic = boolean(deterministic, "deterministic")  # before the model is read
    file = model_file(path)
    if not file.is_file():
        raise ValueError(f"path: no saved model at {str(file)!r}")
    torch.set_num_threads(1)
    try:
        model: Any = MaskablePPO.load(file, device="cpu")
    # sb3 reports a file it cannot use with whichever of these its reader meets first
    except (AssertionError, KeyError, ValueError, TypeError, EOFError, RuntimeError, OSError,
            zipfile.BadZipFile, pickle.UnpicklingError) as error:
        why = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ValueError(f"path: {str(file)!r} is not a model saved by prefgym train "
                         f"({why})") from None
    if not isinstance(model.policy, CandidatePolicy):
        raise ValueError(f"path: {str(file)!r} holds a {type(model.policy).__name__}, not a "
                         "prefgym CandidatePolicy")
    return LearnedPolicy(model.policy, f"ppo:{os.fspath(path)}", deterministic=deterministic)
