"""The numbers of ``docs/learned.md``: a learned policy against the baselines.

:func:`auc_table` — area under the alignment curve on held-out test seeds (seeds
``TEST_SEED …``, never used in training or validation), with 95% intervals and the paired
difference to mutual information; every policy chooses among the same candidates.
:func:`decision_times` — seconds per decision when every pair of a pool is a candidate.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from prefgym.baselines import BaselinePolicy
from prefgym.benchmark import CompareConfig, compare
from prefgym.envs import QuerySelectionEnv
from prefgym.evaluation import evaluate
from prefgym.learned import load_policy
from prefgym.report import group_episodes
from prefgym.stats import area_under_curve, bootstrap_mean, paired_difference

#: Test episodes use seeds from here on (validation: 10_000 …; training: the run's seed …).
TEST_SEED = 20_000
BASELINES = ("mutual_information", "volume_removal", "random")


def auc_table(model: str, env_id: str, seeds: int = 20, **env_options: Any) -> list[dict[str, Any]]:
    """The learned policy at ``model`` and the baselines on ``seeds`` test episodes.

    Every policy chooses among the same candidates: the env's (``num_candidates`` random
    slates per step, or every slate with ``num_candidates=None``). Runs through
    :func:`prefgym.benchmark.compare`.

    Returns
    -------
    list of dict
        Per policy: ``policy``, ``auc`` and its 95 % bootstrap half-width ``auc_ci95``,
        ``auc_minus_mi`` and ``minus_mi_ci95`` (paired by seed: the same people, pools and
        answer noise), ``alignment@T`` (T = budget) and ``ms_per_query``.
    """
    if not isinstance(seeds, int) or seeds < 2:
        raise ValueError(f"seeds: expected an integer >= 2, got {seeds!r}")
    load_policy(model)  # a clear error before any episode runs
    options = {**QuerySelectionEnv.default_config(), **env_options}
    num_candidates, budget = options.pop("num_candidates"), options.pop("budget")
    options = {k: v for k, v in options.items() if k in env_options}
    learned = f"ppo:{model}"
    config = CompareConfig(envs=(env_id,), policies=(learned, *BASELINES), seeds=seeds,
                           first_seed=TEST_SEED, budget=budget,
                           num_candidates=num_candidates, action_mode="candidates",
                           env_options=options)
    groups = group_episodes(compare(config, progress=False))
    curves = {name: np.array([e["alignment"] for e in groups[env_id, name, "particles"]])
              for name in config.policies}
    reference = area_under_curve(curves["mutual_information"])
    rows = []
    for name, curve in curves.items():
        auc = area_under_curve(curve)
        _, low, high = bootstrap_mean(auc)
        difference, below, above = paired_difference(auc, reference)
        seconds = [np.mean(e["seconds"]) for e in groups[env_id, name, "particles"]]
        rows.append({
            "policy": "learned" if name == learned else name,
            "candidates": "all" if num_candidates is None else num_candidates,
            "auc": round(float(auc.mean()), 4), "auc_ci95": round((high - low) / 2, 4),
            "auc_minus_mi": round(difference, 4), "minus_mi_ci95": round((above - below) / 2, 4),
            f"alignment@{config.budget}": round(float(curve[:, -1].mean()), 4),
            "ms_per_query": round(1e3 * float(np.mean(seconds)), 3),
        })
    return rows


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
    if not isinstance(queries, int) or queries < 1:
        raise ValueError(f"queries: expected a positive integer, got {queries!r}")
    env = gym.make(env_id, num_candidates=None, budget=queries, **env_options)
    policies = {"learned": load_policy(model),
                "mutual_information": BaselinePolicy("mutual_information")}
    times = {label: float(evaluate(policy, env, seeds).seconds.mean())
             for label, policy in policies.items()}
    return [{"policy": label, "candidates": env.unwrapped.num_candidates,
             "ms_per_query": round(1e3 * seconds, 2),
             "speedup": round(times["mutual_information"] / seconds, 1)}
            for label, seconds in times.items()]
