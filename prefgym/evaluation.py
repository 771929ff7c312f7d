"""Running a policy for full episodes over seeds: learning curves and decision times."""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec, load_env_creator

from prefgym._validation import check_distinct, choice, is_integer, positive_int
from prefgym.envs.query_env import QuerySelectionEnv
from prefgym.envs.registration import registered_ids
from prefgym.loop import MEASURES
from prefgym.stats import curve_areas

MAX_SEEDS = 100_000
"""The most episodes a count of seeds may ask for (per policy and env): 10⁹ filled the memory
with their seed list and 10³⁰ was an unnamed OverflowError, before any episode."""


@dataclass
class EvaluationResult:
    """Curves of one policy on one env.

    Attributes
    ----------
    alignment : ndarray, shape (S, T + 1)
        Alignment before any query and after each of the T = budget queries, per seed.
    mean_cosine : ndarray, shape (S, T + 1)
        Cosine of the belief's mean with w*, likewise.
    kendall_tau, regret : ndarray, shape (S, T + 1)
        Kendall's τ of the belief's mean utility with the true reward over the pool, and
        the normalised regret of the trajectory it ranks best, likewise (NaN when unknown).
    heldout_accuracy : ndarray, shape (S,)
        At the end of each episode: the fraction of the env's held-out answers the belief
        predicts.
    expected_bits : ndarray, shape (S, T)
        Expected information of each asked query (bits; 0 for a wasted or skipped one).
    seconds : ndarray, shape (S, T)
        Decision time per query (a batch's time is shared among its queries).
    person_seconds : ndarray, shape (S, T)
        The person's time used after each query, in envs that count it
        (:class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`: ``info["seconds_used"]``);
        NaN otherwise and after an episode that ended before T queries (whose curves
        hold their last values to the end).
    invalid_actions : ndarray, shape (S,)
        Masked, padded or repeated actions sent, per seed.
    seeds : list of int
    """

    alignment: np.ndarray
    mean_cosine: np.ndarray
    kendall_tau: np.ndarray
    regret: np.ndarray
    heldout_accuracy: np.ndarray
    expected_bits: np.ndarray
    seconds: np.ndarray
    person_seconds: np.ndarray
    invalid_actions: np.ndarray
    seeds: list[int]


def _seed_list(seeds: int | Iterable[int]) -> list[int]:
    if is_integer(seeds):
        if seeds < 1:
            raise ValueError(f"seeds: expected a positive count or a list of seeds, got {seeds}")
        return list(range(positive_int(seeds, "seeds", maximum=MAX_SEEDS)))
    if not isinstance(seeds, Iterable) or isinstance(seeds, str | bytes):
        raise TypeError(f"seeds: expected a positive count or a list of seeds, got "
                        f"{type(seeds).__name__}")
    values = list(seeds)
    if not values:
        raise ValueError("seeds: expected at least one seed")
    if not all(is_integer(s) and s >= 0 for s in values):
        raise ValueError(f"seeds: expected integers ≥ 0, got {values!r}")
    seeds = [int(s) for s in values]
    check_distinct(seeds, "seeds")
    return seeds


def _query_env(spec: EnvSpec, options: dict[str, Any]) -> gym.Env:
    """``gym.make(spec, **options)``, or a ValueError naming ``env`` when the id's env is not
    a query env: before any work for an env class entry point (CartPole was its own
    TypeError on the action_mode passed), else (a factory, a wrapper class: its env may be a
    query env) after the make, with the env made closed."""
    entry = spec.entry_point
    creator = load_env_creator(entry) if isinstance(entry, str) else entry
    if isinstance(creator, type) and not issubclass(creator, (QuerySelectionEnv, gym.Wrapper)):
        raise _not_a_query_env(spec.id, creator.__name__)
    env = gym.make(spec, **options)
    if not isinstance(env.unwrapped, QuerySelectionEnv):
        env.close()
        raise _not_a_query_env(spec.id, type(env.unwrapped).__name__)
    return env


def _not_a_query_env(env_id: str, made: str) -> ValueError:
    return ValueError(f"env: {env_id!r} makes {made}, not a QuerySelectionEnv; expected the "
                      f"id of a prefgym query env, such as {', '.join(registered_ids())}")


def evaluate(
    policy: Any, env: str | gym.Env, seeds: int | Iterable[int] = 20, **env_options: Any
) -> EvaluationResult:
    """Run ``policy`` for one full episode per seed of ``env`` (an id or an instance).

    Each episode is ``env.reset(seed=s)`` and ``policy.reset(s)``, then ``env.step(policy(
    observation, env))`` until it ends; ``seeds`` is a count (seeds 0 … seeds − 1, at most
    :data:`MAX_SEEDS`) or a list of distinct seeds. ``env_options`` are passed to
    ``gym.make`` when ``env`` is an id; the env's ``action_mode`` defaults to the policy's.
    """
    seed_list = _seed_list(seeds)
    if not callable(policy) or not callable(getattr(policy, "reset", None)):
        raise TypeError("policy: expected a policy with reset(seed) and __call__(observation, "
                        "env) (see prefgym.policies.make)")
    if isinstance(env, str):
        try:  # the lookup alone: gym.make's NameNotFound ("Environment `x` doesn't exist.")
            spec = gym.spec(env)  # named no argument
        except gym.error.Error as error:
            raise ValueError(f"env: unknown env id {env!r} ({error}); prefgym's ids are "
                             f"{', '.join(registered_ids())}") from None
        env_options.setdefault("action_mode", getattr(policy, "action_mode", "candidates"))
        env = _query_env(spec, env_options)
    elif env_options:
        raise TypeError("env_options: only allowed when env is an id to gym.make")
    if not isinstance(getattr(env, "unwrapped", None), QuerySelectionEnv):
        raise TypeError(f"env: expected a prefgym env id or a prefgym query env (a "
                        f"QuerySelectionEnv, wrapped or not), got {type(env).__name__}")
    budget = env.unwrapped.budget
    curves = {name: np.zeros((len(seed_list), budget + 1)) for name in MEASURES}
    bits, seconds = np.zeros((len(seed_list), budget)), np.zeros((len(seed_list), budget))
    person_seconds = np.full((len(seed_list), budget), np.nan)
    invalid = np.zeros(len(seed_list), dtype=np.int64)
    accuracy = np.zeros(len(seed_list))
    for row, seed in enumerate(seed_list):
        observation, info = env.reset(seed=seed)
        policy.reset(seed)
        for name, curve in curves.items():
            curve[row, 0] = info.get(name, np.nan)
        done, used = False, 0
        while not done:
            start = time.perf_counter()
            action = policy(observation, env)
            elapsed = time.perf_counter() - start
            observation, _, terminated, truncated, info = env.step(action)
            span = slice(used, info["num_queries"])
            for name, curve in curves.items():
                curve[row, span.start + 1:span.stop + 1] = info.get(f"{name}s", np.nan)
            bits[row, span] = info["expected_bits"]
            seconds[row, span] = elapsed / max(span.stop - span.start, 1)
            person_seconds[row, span] = info.get("seconds_used", np.nan)
            used = info["num_queries"]
            done = terminated or truncated
        for curve in curves.values():  # an episode that ended early holds its last values
            curve[row, used + 1:] = curve[row, used]
        invalid[row] = info["invalid_actions"]
        accuracy[row] = info.get("heldout_accuracy", np.nan)
    return EvaluationResult(**curves, heldout_accuracy=accuracy, expected_bits=bits,
                            seconds=seconds, person_seconds=person_seconds,
                            invalid_actions=invalid, seeds=seed_list)


def rating_measure(env: gym.Env) -> str:
    """The measure whose area rates a policy in ``env``: ``"alignment"`` for a linear person
    and belief (``env.linear``), else ``"kendall_tau"`` (alignment does not apply)."""
    return "alignment" if getattr(env.unwrapped, "linear", True) else "kendall_tau"


def episode_auc(result: EvaluationResult, env: gym.Env, measure: str = "alignment"
                ) -> np.ndarray:
    """Area under each episode's ``measure`` curve, shape (S,): over its queries
    (:func:`~prefgym.stats.area_under_curve`), or over the person's time in an env with a
    time budget (:class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`;
    :func:`~prefgym.stats.area_under_time_curve`)."""
    choice(measure, "measure", MEASURES)  # the (S, T + 1) curves, not per-query arrays
    return curve_areas(getattr(result, measure), result.person_seconds,
                       getattr(env.unwrapped, "time_budget", None))
