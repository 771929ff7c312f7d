"""The numbers of ``docs/learned.md``: a learned policy against the baselines.

:func:`auc_table` — area under the alignment curve on held-out test seeds (seeds
``TEST_SEED …``, never used in training or validation), with 95% intervals and the paired
difference to the best of the setting's baselines (:func:`setting_baselines`); every policy
chooses among the same candidates.
:func:`decision_times` — seconds per decision when every pair of a pool is a candidate.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from prefgym._validation import positive_int, renamed
from prefgym.baselines import BaselinePolicy, baseline_name, per_second_name
from prefgym.batch import BATCH_METHODS
from prefgym.benchmark import CONFIG_OPTIONS, CompareConfig, compare
from prefgym.envs import QuerySelectionEnv
from prefgym.envs.query_kinds_env import QueryKindsEnv
from prefgym.envs.registration import check_env_id
from prefgym.evaluation import evaluate, rating_measure
from prefgym.learned import candidate_env_options, load_policy
from prefgym.learned.seeds import IMITATION_SEED, TEST_SEED
from prefgym.report import curves, group_episodes, mean_asked, queries_asked, record_areas
from prefgym.stats import against_best, bootstrap_half_width, half_width


def setting_baselines(env: QuerySelectionEnv) -> tuple[str, ...]:
    """The built-in baselines a learned policy is measured against in ``env``'s setting,
    by :func:`prefgym.policies.make` name: greedy information per second and each fixed
    kind (several kinds of question, :class:`QueryKindsEnv`); mutual information with
    every batch method (batches); otherwise mutual information — also knowing the skip
    model when the person skips near-ties —, volume removal and random."""
    if not isinstance(env, QuerySelectionEnv):  # None was "has no attribute 'batch_size'"
        raise TypeError(f"env: expected a QuerySelectionEnv (gym.make(...).unwrapped), got "
                        f"{type(env).__name__}")
    if isinstance(env, QueryKindsEnv):
        return (per_second_name(), *(per_second_name(kind.name) for kind in env.kinds))
    if env.batch_size > 1:
        return (*(baseline_name("mutual_information", method) for method in BATCH_METHODS),
                "random")
    skips = (env.config["teacher"] or {}).get("skip_ties", 0.0)
    aware = (baseline_name("mutual_information", skip_ties=skips),) if skips else ()
    return ("mutual_information", *aware, "volume_removal", "random")


def auc_table(model: str, env_id: str, seeds: int = 20, **env_options: Any) -> list[dict[str, Any]]:
    """The learned policy at ``model`` and its setting's baselines
    (:func:`setting_baselines`) on ``seeds`` test episodes.

    Every policy chooses among the same candidates: the env's (``num_candidates`` random
    slates per step, or every slate with ``num_candidates=None``). Runs through
    :func:`prefgym.benchmark.compare`. AUC is the area under the alignment curve (Kendall
    τ's for a non-linear person or belief: ``measure``) over the queries, or over the
    person's time in an env with a time budget.

    Returns
    -------
    list of dict
        Per policy: ``policy``, ``auc`` and its 95 % bootstrap half-width ``auc_ci95``,
        ``minus_best`` and ``minus_best_ci95`` (against the baseline with the highest mean
        AUC, named in ``best``; paired by seed: the same people, pools and answer noise),
        ``alignment_final`` (``kendall_tau_final``), ``queries`` (mean per episode) and
        ``ms_per_query``.
    """
    if positive_int(seeds, "seeds", minimum=2) > IMITATION_SEED - TEST_SEED:
        raise ValueError(f"seeds: expected at most {IMITATION_SEED - TEST_SEED}, so that the "
                         f"test never plays the imitation episodes (seeds {IMITATION_SEED} "
                         f"…), got {seeds}")
    check_env_id(env_id, "env_id")
    candidate_env_options(env_options)  # action_mode='slates' was played as candidates
    _learned_policy(model)  # a clear error before any episode runs
    probe = gym.make(env_id, **{**env_options, "action_mode": "candidates"}).unwrapped
    baselines = setting_baselines(probe)
    own = {k: env_options[k] for k in ("query_type", "query_size", "person") if k in env_options}
    learned = f"ppo:{model}"
    belief = env_options.get("belief", "particles")
    config = CompareConfig(envs=(env_id,), policies=(learned, *baselines), seeds=seeds,
                           first_seed=TEST_SEED, budget=probe.budget,
                           batch_size=probe.batch_size,
                           num_candidates=env_options.get("num_candidates", probe.num_candidates),
                           action_mode="candidates", beliefs=(belief,), **own,
                           env_options={k: v for k, v in env_options.items()
                                        if k not in CONFIG_OPTIONS})
    try:
        episodes = compare(config, progress=False)
    except ValueError as error:  # compare names the policy it cannot run by its argument
        if not str(error).startswith(f"policies: {learned!r} "):
            raise
        raise renamed(error, "policies", "model") from None
    groups = group_episodes(episodes)
    records = {name: groups[env_id, name, belief] for name in config.policies}
    measure = rating_measure(probe)  # alignment's area, or τ's where alignment does not apply
    areas = {name: record_areas(group, measure) for name, group in records.items()}
    best, differences = against_best(areas, baselines)
    rows = []
    for name, group in records.items():
        difference, below, above = differences[name]
        rows.append({
            "policy": "learned" if name == learned else name,
            "candidates": "all" if config.num_candidates is None else config.num_candidates,
            "measure": measure, "auc": round(float(areas[name].mean()), 4),
            "auc_ci95": round(float(bootstrap_half_width(areas[name])), 4),
            "minus_best": round(difference, 4),
            "minus_best_ci95": round(half_width(below, above), 4), "best": best,
            f"{measure}_final": round(float(curves(group, measure)[:, -1].mean()), 4),
            "queries": round(float(np.mean([queries_asked(r) for r in group])), 1),
            "ms_per_query": round(1e3 * float(np.mean([mean_asked(r, "seconds")
                                                       for r in group])), 3),
        })
    return rows


def _learned_policy(model: Any) -> Any:
    """``load_policy(model)``, its errors naming ``model`` (this module's argument; the
    loader calls it ``path``)."""
    try:
        return load_policy(model)
    except (TypeError, ValueError) as error:
        raise renamed(error, "path", "model") from None


def decision_times(
    model: str, env_id: str = "prefgym/Driver-v0", queries: int = 5, seeds: int = 2,
    **env_options: Any,
) -> list[dict[str, Any]]:
    """Seconds per decision of the learned policy and of mutual information when every
    K-subset of the pool is a candidate (``num_candidates=None``).

    Returns
    -------
    list of dict
        Per policy: ``policy``, ``candidates``, ``ms_per_query`` (mean over ``seeds`` ×
        ``queries`` decisions) and ``speedup`` relative to mutual information.
    """
    positive_int(queries, "queries")
    check_env_id(env_id, "env_id")
    try:
        env = gym.make(env_id, num_candidates=None, budget=queries, **env_options)
    except ValueError as error:  # num_candidates is this function's, not the caller's
        if not str(error).startswith("num_candidates: "):
            raise
        raise ValueError(f"env_id: timing makes every K-subset of the pool a candidate, which "
                         f"{env_id} cannot ({str(error).removeprefix('num_candidates: ')})"
                         ) from None
    policies = {"learned": _learned_policy(model),
                "mutual_information": BaselinePolicy("mutual_information")}
    times = {label: float(evaluate(policy, env, seeds).seconds.mean())
             for label, policy in policies.items()}
    return [{"policy": label, "candidates": env.unwrapped.num_candidates,
             "ms_per_query": round(1e3 * seconds, 2),
             "speedup": round(times["mutual_information"] / seconds, 1)}
            for label, seconds in times.items()]
