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

from prefgym.evaluation import evaluate
from prefgym.learned.agent import load_policy
from prefgym.learned.training import area_under_curve
from prefgym.policies import make

#: Test episodes use seeds from here on (validation: 10_000 …; training: the run's seed …).
TEST_SEED = 20_000
BASELINES = ("mutual_information", "volume_removal", "random")


def _half_width(values: np.ndarray) -> float:
    return float(1.96 * values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0


def auc_table(model: str, env_id: str, seeds: int = 20, **env_options: Any) -> list[dict[str, Any]]:
    """The learned policy at ``model`` and the baselines on ``seeds`` test episodes.

    Every policy chooses among the same candidates: the env's (``num_candidates`` random
    slates per step, or every slate with ``num_candidates=None``).

    Returns
    -------
    list of dict
        Per policy: ``policy``, ``auc``, ``auc_ci95``, ``auc_minus_mi``, ``minus_mi_ci95``
        (paired: same seeds, so the same people and pools), ``alignment@T`` (T = budget)
        and ``ms_per_query``.
    """
    if not isinstance(seeds, int) or seeds < 2:
        raise ValueError(f"seeds: expected an integer >= 2, got {seeds!r}")
    env = gym.make(env_id, **env_options)
    seed_list = list(range(TEST_SEED, TEST_SEED + seeds))
    policies = {"learned": load_policy(model)}
    policies.update({name: make(name, over="candidates") for name in BASELINES})
    results = {label: evaluate(policy, env, seed_list) for label, policy in policies.items()}
    reference = area_under_curve(results["mutual_information"].alignment)
    rows = []
    for label, result in results.items():
        auc = area_under_curve(result.alignment)
        rows.append({
            "policy": label, "candidates": env.unwrapped.num_candidates,
            "auc": round(float(auc.mean()), 4), "auc_ci95": round(_half_width(auc), 4),
            "auc_minus_mi": round(float((auc - reference).mean()), 4),
            "minus_mi_ci95": round(_half_width(auc - reference), 4),
            f"alignment@{env.unwrapped.budget}": round(float(result.alignment[:, -1].mean()), 4),
            "ms_per_query": round(1e3 * float(result.seconds.mean()), 3),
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
                "mutual_information": make("mutual_information", over="candidates")}
    times = {label: float(evaluate(policy, env, seeds).seconds.mean())
             for label, policy in policies.items()}
    return [{"policy": label, "candidates": env.unwrapped.num_candidates,
             "ms_per_query": round(1e3 * seconds, 2),
             "speedup": round(times["mutual_information"] / seconds, 1)}
            for label, seconds in times.items()]
