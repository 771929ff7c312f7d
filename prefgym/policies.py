"""Query-selection policies by name: the baselines, and learned policies saved by ``prefgym train``.

A policy is an object with

- ``reset(seed)`` — called at the start of every episode with the episode's seed (its own
  random generator comes from it, see :func:`prefgym.streams.policy_generator`);
- ``__call__(observation, env) -> action`` — an action of ``env.action_space``, given the
  last observation; ``env`` may be wrapped, and the policy reads only its public views;
- ``action_mode`` — the env action mode it is meant for (``"slates"`` or ``"candidates"``);
- ``name`` — shown in tables.

:class:`~prefgym.baselines.BaselinePolicy` and :class:`prefgym.learned.LearnedPolicy` are
both. :func:`prefgym.evaluate` runs any of them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from prefgym._validation import renamed
from prefgym.baselines import BaselinePolicy, InformationPerSecondPolicy, baseline
from prefgym.learned import learned_path

__all__ = ["BaselinePolicy", "InformationPerSecondPolicy", "baseline", "load", "make"]


def load(path: str | Path) -> Any:
    """A learned policy saved by ``prefgym train`` (a ``model.zip``), usable like a baseline
    (needs the ``rl`` extra)."""
    from prefgym.learned import load_policy

    return load_policy(path)


def make(name: str, batch_method: str = "greedy", **options: Any) -> Any:
    """A policy by name — what its ``name`` attribute prints: ``ppo:PATH`` for a learned
    policy saved by ``prefgym train``, else a baseline (:func:`~prefgym.baselines.baseline`:
    ``mutual_information``, ``mutual_information+dpp``, ``mutual_information(skips<0.5)``,
    ``mi_per_second``, ``mutual_information[weak]``, ...).

    ``options`` go to :class:`~prefgym.baselines.BaselinePolicy` (``num_candidates``,
    ``top_candidates``).
    """
    path = learned_path(name)
    if path is not None:
        if not path:  # the current folder's model.zip, silently
            raise ValueError("policy: ppo: needs the path of a saved model, ppo:PATH")
        try:
            return load(path)
        except ValueError as error:  # the model file is this argument's: name it
            raise renamed(error, "path", "policy") from None
    return baseline(name, batch_method, **options)
