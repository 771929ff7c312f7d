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

import re
from pathlib import Path
from typing import Any

from prefgym import acquisition as acq
from prefgym._validation import choice
from prefgym.baselines import BaselinePolicy, InformationPerSecondPolicy
from prefgym.batch import BATCH_METHODS

__all__ = ["BaselinePolicy", "InformationPerSecondPolicy", "load", "make"]


def load(path: str | Path) -> Any:
    """A learned policy saved by ``prefgym train`` (a ``model.zip``), usable like a baseline
    (needs the ``rl`` extra)."""
    from prefgym.learned import load_policy

    return load_policy(path)


def make(name: str, batch_method: str = "greedy", **options: Any) -> Any:
    """A policy by name — what its ``name`` attribute prints:

    - an acquisition (``mutual_information``, ``random``, ...), with ``+METHOD`` for a
      batch method other than ``batch_method`` (``mutual_information+dpp``);
    - ``mutual_information(skips<T)``: mutual information that knows the person skips
      slates whose two best rewards differ by less than T
      (:class:`~prefgym.baselines.BaselinePolicy`'s ``skip_ties``);
    - ``mi_per_second`` and ``mutual_information[KIND]``: greedy information per second
      over every kind of question, or one kind only, for
      :class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`
      (:class:`~prefgym.baselines.InformationPerSecondPolicy`);
    - ``ppo:PATH`` for a learned policy saved by ``prefgym train``.

    ``options`` go to :class:`~prefgym.baselines.BaselinePolicy` (``num_candidates``,
    ``top_candidates``).
    """
    if isinstance(name, str) and name.startswith("ppo:"):
        return load(name[len("ppo:"):])
    if name == "mi_per_second":
        return InformationPerSecondPolicy()
    kind = re.fullmatch(r"mutual_information\[(\w+)\]", name) if isinstance(name, str) else None
    if kind:
        return InformationPerSecondPolicy(kind.group(1))
    parts = _BASELINE_NAME.fullmatch(name) if isinstance(name, str) else None
    acquisition = parts.group("acquisition") if parts else name
    if acquisition not in acq.ACQUISITIONS:
        choice(name, "policy", [*acq.ACQUISITIONS, "ACQUISITION+BATCH_METHOD",
                                "mutual_information(skips<T)", "mi_per_second",
                                "mutual_information[KIND]", "ppo:PATH"])
    if parts and parts.group("method"):
        batch_method = parts.group("method")
        if batch_method not in BATCH_METHODS:
            raise ValueError(f"policy: unknown batch method {batch_method!r} in {name!r}; "
                             f"expected one of {', '.join(BATCH_METHODS)}")
    skips = float(parts.group("skips")) if parts and parts.group("skips") else 0.0
    return BaselinePolicy(acquisition, batch_method, skip_ties=skips, **options)


_BASELINE_NAME = re.compile(
    r"(?P<acquisition>\w+)(?:\+(?P<method>\w+))?(?:\(skips<(?P<skips>[0-9.eE+-]+)\))?")
"""``acquisition[+method][(skips<T)]``: a :class:`BaselinePolicy`'s ``name``."""
