"""The classic query optimizers as baseline policies of the env: they act through env actions.

A :class:`BaselinePolicy` returns an action in whichever mode the env is in: in slate mode
the method as published — it scores the pool (every K-subset or ``num_candidates`` random
ones) and names the chosen slates; in candidate mode it scores the env's candidate list and
names the best candidates, as a learned policy would. It reads only public views —
``env.unwrapped.belief`` and ``.trajectories``, the asked slates and the candidate list —
and draws from its own generator, seeded at :meth:`BaselinePolicy.reset` from the episode's
seed. Any Gymnasium wrapper may sit between it and the env: the observation is not read (so
``FlattenObservation``'s, say, is as good as the env's own).
"""

from __future__ import annotations

import re
from typing import Any

import gymnasium as gym
import numpy as np

from prefgym import acquisition as acq
from prefgym._validation import (
    choice,
    did_you_mean,
    observed_mask,
    policy_env,
    renamed,
    reset_seed,
)
from prefgym.batch import BATCH_METHODS
from prefgym.optimizer import QueryOptimizer
from prefgym.query_kinds import QUERY_KINDS
from prefgym.streams import policy_generator


def baseline_name(acquisition: str, batch_method: str = "greedy", skip_ties: float = 0.0
                  ) -> str:
    """The name of a :class:`BaselinePolicy` — ``acquisition[+method][(skips<T)]``, what
    :func:`baseline` reads back: the batch method unless greedy, the skip threshold unless
    0 (as its repr: the shortest text that reads back as this float)."""
    name = acquisition if batch_method == "greedy" else f"{acquisition}+{batch_method}"
    return f"{name}(skips<{float(skip_ties)!r})" if skip_ties else name


def per_second_name(kind: str | None = None) -> str:
    """The name of an :class:`InformationPerSecondPolicy`: ``mi_per_second`` over every kind
    of question, ``mutual_information[KIND]`` for one kind."""
    return "mi_per_second" if kind is None else f"mutual_information[{kind}]"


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
    skip_ties : float
        Mutual information only: the person skips slates whose two best members' rewards
        differ by less than this (a :class:`~prefgym.users.NoisyTeacher`'s ``skip_ties``),
        and the policy knows it: it scores the information of the answers given
        (:func:`~prefgym.acquisition.answered_information`, on utilities β·reward, so with a
        threshold of β · ``skip_ties`` for the env's β; a belief that learns β is refused,
        its samples' utilities have scales of their own). 0: the person never skips.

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
        skip_ties: float = 0.0,
    ) -> None:
        self.acquisition = choice(acquisition, "acquisition", acq.ACQUISITIONS)
        self.batch_method = choice(batch_method, "batch_method", BATCH_METHODS)
        self.num_candidates = num_candidates
        self.top_candidates = top_candidates
        self.skip_ties = skip_ties
        try:  # a clear error now, in this class's names
            QueryOptimizer(self.acquisition, num_candidates=num_candidates,
                           top_candidates=top_candidates, skip_within=skip_ties)
        except (TypeError, ValueError) as error:
            raise renamed(error, "skip_within", "skip_ties") from None
        self.name = baseline_name(acquisition, batch_method, skip_ties)
        self._optimizers: dict[tuple, QueryOptimizer] = {}
        self._rng = policy_generator(None)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reseed this policy's own generator from the episode's seed."""
        self._rng = policy_generator(seed)

    def _optimizer(self, env: Any) -> QueryOptimizer:
        key = (env.query_type, env.batch_size, env.beta)
        if key not in self._optimizers:
            self._optimizers[key] = QueryOptimizer(
                self.acquisition, self.batch_method, env.batch_size,
                query_type=env.query_type, num_candidates=self.num_candidates,
                top_candidates=self.top_candidates, skip_within=self.skip_ties * env.beta,
            )
        return self._optimizers[key]

    def __call__(self, observation: Any, env: gym.Env) -> Any:
        """The next action for ``env`` (wrapped or not; the observation itself is not needed:
        the belief and candidate list are read from the env's public views)."""
        base = policy_env(env)
        if self.skip_ties and getattr(base.belief, "learn_beta", False):
            # utilities β_m·w·φ with a β per sample: the threshold β·skip_ties of the env's β
            # would predict other skips than the teacher's (w*·φ gaps below skip_ties)
            raise ValueError(f"skip_ties: {self.name} knows the skips on utilities at the "
                             f"env's β = {base.beta:g}, and this env's belief learns β per "
                             f"sample (learn_beta=True); use it with a fixed β")
        optimizer = self._optimizer(base)
        if base.action_mode == "slates":
            return self._slate_action(optimizer, base)
        if optimizer.plans:
            raise ValueError(f"env: {self.acquisition!r} plans slates from the whole pool; make "
                             "the env with action_mode='slates' for it")
        if base.candidate_slates is None:  # an env of several lists (kinds of question)
            raise ValueError(f"env: {self.name} scores one candidate list, and this env has "
                             f"one per kind of question; use mi_per_second or "
                             f"mutual_information[KIND] there")
        legal = np.flatnonzero(base.candidate_mask)
        slates = base.candidate_slates[legal]
        picks = legal[:0]
        if len(legal):
            scores = optimizer.scores(base.belief, base.trajectories, slates, self._rng)
            picks = legal[optimizer.choose(scores, slates, base.trajectories, base.belief)]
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
        skips = f", skip_ties={float(self.skip_ties)!r}" if self.skip_ties else ""
        return f"BaselinePolicy({self.acquisition!r}, {self.batch_method!r}{skips})"


class InformationPerSecondPolicy:
    """Greedy information per second of the person's time, for
    :class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`: the legal candidate of any kind
    with the most expected bits (the observation's ``bits``, mutual information under the
    belief) per second of its kind's cost — INQUIRE's rule. With ``kind``, only that kind's
    candidates, by bits (mutual information with a fixed kind of question).

    Parameters
    ----------
    kind : str or None
        A :data:`~prefgym.query_kinds.QUERY_KINDS` name, or None for every kind.
    """

    action_mode = "candidates"

    def __init__(self, kind: str | None = None) -> None:
        if kind is not None:
            choice(kind, "kind", QUERY_KINDS)
        self.kind = kind
        self.name = per_second_name(kind)

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reseed: the choice is deterministic (``seed`` is checked as
        :class:`BaselinePolicy`'s is: "x" and -1 were taken)."""
        reset_seed(seed)

    def __call__(self, observation: dict[str, np.ndarray], env: gym.Env) -> int:
        """The next action: never a masked one, unless its kind has no legal candidate left
        (none, or it costs more than the time left): then its kind's first, which the env
        wastes."""
        base = policy_env(env)
        if not hasattr(base, "action_start"):
            raise ValueError(f"policy: {self.name} chooses among kinds of question; it "
                             f"needs prefgym/QueryKinds-v0 (a QueryKindsEnv), got "
                             f"{type(base).__name__}")
        legal = observed_mask(observation, base).copy()
        if self.kind is not None:
            if self.kind not in base.action_start:
                raise ValueError(f"kind: {self.kind!r} is not among the env's query_kinds "
                                 f"({', '.join(base.action_start)})")
            legal &= base.action_kinds == self.kind
            if not legal.any():
                return base.action_start[self.kind]
        value = np.asarray(observation["bits"], dtype=float)
        if self.kind is None:
            value = value / np.asarray(observation["costs"], dtype=float)
        return int(np.argmax(np.where(legal, value, -np.inf)))

    def __repr__(self) -> str:
        return f"InformationPerSecondPolicy({self.kind!r})"


def baseline(name: str, batch_method: str = "greedy", **options: Any) -> Any:
    """A built-in baseline by name — what its ``name`` attribute prints:

    - an acquisition (``mutual_information``, ``random``, ...), with ``+METHOD`` for a
      batch method other than ``batch_method`` (``mutual_information+dpp``);
    - ``mutual_information(skips<T)``: mutual information that knows the person skips
      slates whose two best rewards differ by less than T (``skip_ties``);
    - ``mi_per_second`` and ``mutual_information[KIND]``: greedy information per second
      over every kind of question, or one kind only, for
      :class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`
      (:class:`InformationPerSecondPolicy`).

    ``options`` go to :class:`BaselinePolicy` (``num_candidates``, ``top_candidates``);
    they and ``batch_method`` are checked for the greedy-per-second policies too, which
    ignore them.
    """
    unknown = sorted(set(options) - {"num_candidates", "top_candidates"})
    if unknown:  # skip_ties: Python's "got multiple values"; others: accepted silently
        raise TypeError(f"options: unknown {', '.join(unknown)}; a baseline takes "
                        f"num_candidates and top_candidates (a skip threshold goes in the "
                        f"name: mutual_information(skips<T))")
    kind = re.fullmatch(r"mutual_information\[(\w+)\]", name) if isinstance(name, str) else None
    if kind or (isinstance(name, str) and name == "mi_per_second"):  # an array: ambiguous
        # these ignore the batch method and options; BaselinePolicy checks its own
        choice(batch_method, "batch_method", BATCH_METHODS)
        QueryOptimizer(**options)  # their values, by name
        return InformationPerSecondPolicy(kind.group(1) if kind else None)
    parts = _BASELINE_NAME.fullmatch(name) if isinstance(name, str) else None
    acquisition = parts.group("acquisition") if parts else name
    if not isinstance(acquisition, str) or acquisition not in acq.ACQUISITIONS:
        choice(name, "policy", [*acq.ACQUISITIONS, "ACQUISITION+BATCH_METHOD",
                                "mutual_information(skips<T)", "mi_per_second",
                                "mutual_information[KIND]", "ppo:PATH"])
    if parts and parts.group("method"):
        batch_method = parts.group("method")
        if batch_method not in BATCH_METHODS:
            raise ValueError(f"policy: unknown batch method {batch_method!r} in {name!r}; "
                             f"expected one of {', '.join(BATCH_METHODS)}"
                             f"{did_you_mean(batch_method, BATCH_METHODS)}")
    try:
        skips = float(parts.group("skips")) if parts and parts.group("skips") else 0.0
    except ValueError:
        raise ValueError(f"policy: the threshold of {name!r} is not a number; expected "
                         "e.g. mutual_information(skips<0.5)") from None
    return BaselinePolicy(acquisition, batch_method, skip_ties=skips, **options)


_BASELINE_NAME = re.compile(
    r"(?P<acquisition>\w+)(?:\+(?P<method>\w+))?(?:\(skips<(?P<skips>[0-9.eE+-]+)\))?")
"""``acquisition[+method][(skips<T)]``: a :class:`BaselinePolicy`'s ``name``."""
