"""Figures for ``prefgym bench``: how fast the engine is, and how fast it learns.

- :func:`speed` — time to choose one mutual-information pair over *all* pairs of a pool,
  belief-update times, and the peak memory of the largest case (in a fresh process).
- :func:`efficiency` — alignment of acquisition functions on synthetic pools (through the
  compare harness).
- :func:`belief_accuracy` — how far each belief's mean is from the exact posterior mean
  (a grid over the circle, d = 2), and its time per answer.

Each returns plain records (dicts) so the CLI can print them as JSON lines and a table.
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from prefgym.beliefs import MCMCBelief, ParticleBelief, sample_unit_sphere
from prefgym.optimizer import QueryOptimizer
from prefgym.queries import FullRanking, Preference, Query, WeakComparison
from prefgym.stats import MARKS, bootstrap_mean
from prefgym.trajectories import TrajectorySet
from prefgym.users import SoftmaxUser

_PEAK_MEMORY_SCRIPT = """
import json, resource, numpy as np
import prefgym
from prefgym.bench import _selection_case
prefgym.limit_threads()
_selection_case({pool_size}, {num_samples}, np.random.default_rng(0))()
print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
"""


def _selection_case(pool_size: int, num_samples: int, rng: np.random.Generator):
    """A zero-argument callable that selects one MI pair over all pairs of a random pool."""
    pool = TrajectorySet(rng.standard_normal((pool_size, 4)))
    belief = ParticleBelief(4, num_samples, rng=rng)
    optimizer = QueryOptimizer("mutual_information")
    return lambda: optimizer.select(belief, pool, rng)


def _best_of(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def _answered_belief(num_answers: int, num_samples: int, rng: np.random.Generator):
    pool = TrajectorySet(rng.standard_normal((1000, 4)))
    user = SoftmaxUser(sample_unit_sphere(1, 4, rng)[0])
    belief = ParticleBelief(4, num_samples, rng=rng)
    for _ in range(num_answers):
        query = Query.from_pool(Preference(2), rng.choice(1000, 2, replace=False), pool)
        belief.update(query, user.respond(query, rng))
    return belief, pool, user


def env_speed(
    env_id: str = "prefgym/Synthetic-v0", num_steps: int = 6000, num_candidates: int = 64
) -> dict[str, Any]:
    """Steps per second of ``gym.make(env_id)`` with random actions, resets included."""
    import gymnasium as gym

    env = gym.make(env_id, num_candidates=num_candidates)
    env.action_space.seed(0)
    env.reset(seed=0)
    start, episodes = time.perf_counter(), 1
    for _ in range(num_steps):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset(seed=episodes)
            episodes += 1
    seconds = time.perf_counter() - start
    base = env.unwrapped
    return {"bench": "env", "env_id": env_id, "num_candidates": num_candidates,
            "belief": base.config["belief"], "num_samples": base.num_samples,
            "steps": num_steps, "steps_per_s": round(num_steps / seconds, 1)}


def speed(
    pool_sizes: Sequence[int] = (200, 1000),
    sample_counts: Sequence[int] = (100, 1000),
    answer_counts: Sequence[int] = (10, 30, 100),
    repeats: int = 3,
    peak_memory: bool = True,
    env_steps: int = 6000,
) -> list[dict[str, Any]]:
    """Timing records.

    ``select`` records: seconds to choose one mutual-information pair over all C(N, 2)
    pairs (best of ``repeats``; one run when over 2 s). ``update`` records: a ParticleBelief
    (M = 1000) that already holds n answers takes one more — ``reweight_ms`` without
    resampling, ``resample_move_ms`` when the answer triggers resampling and the MH moves
    over all n + 1 answers (the worst case). ``memory``: peak RSS of a fresh process doing
    the largest selection. ``env``: steps per second of Synthetic-v0 (:func:`env_speed`).
    """
    rng = np.random.default_rng(0)
    records: list[dict[str, Any]] = []
    for pool_size in pool_sizes:
        for num_samples in sample_counts:
            select = _selection_case(pool_size, num_samples, rng)
            first = _best_of(select, 1)
            seconds = first if first > 2 else min(first, _best_of(select, repeats))
            pairs = pool_size * (pool_size - 1) // 2
            records.append({"bench": "select", "acquisition": "mutual_information",
                            "pool_size": pool_size, "num_samples": num_samples, "pairs": pairs,
                            "seconds": round(seconds, 4),
                            "us_per_pair": round(seconds / pairs * 1e6, 3)})
    for num_answers in answer_counts:
        belief, pool, user = _answered_belief(num_answers, 1000, rng)
        query = Query.from_pool(Preference(2), [0, 1], pool)
        answer = user.respond(query, rng)
        timings = {}
        for label, threshold in (("reweight_ms", 0.0), ("resample_move_ms", 1.0)):
            times = []
            for _ in range(repeats):
                fresh = copy.deepcopy(belief)
                fresh.ess_threshold = threshold  # 0: never resample; 1: always resample
                start = time.perf_counter()
                fresh.update(query, answer)
                times.append(time.perf_counter() - start)
            timings[label] = round(min(times) * 1e3, 3)
        records.append({"bench": "update", "belief": "particles", "num_samples": 1000,
                        "answers": num_answers, **timings})
    records.append(env_speed(num_steps=env_steps))
    if peak_memory:
        pool_size, num_samples = max(pool_sizes), max(sample_counts)
        script = _PEAK_MEMORY_SCRIPT.format(pool_size=pool_size, num_samples=num_samples)
        output = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                                check=True).stdout
        records.append({"bench": "memory", "pool_size": pool_size, "num_samples": num_samples,
                        "peak_rss_mib": round(json.loads(output.strip().splitlines()[-1]), 1)})
    return records


def efficiency(
    acquisitions: Iterable[str] = ("mutual_information", "volume_removal", "random"),
    seeds: int = 20,
    num_queries: int = 30,
    pool_size: int = 200,
    dim: int = 4,
    num_samples: int = 200,
    beta: float = 1.0,
    workers: int = 1,
) -> list[dict[str, Any]]:
    """Alignment after 10/20/30 queries on synthetic pools, one record per acquisition.

    Seed s draws a pool Φ ~ N(0, I) of ``pool_size`` × ``dim``, w* uniform on the sphere and
    a β-softmax person; every acquisition meets the same pools, people and answer noise and
    scores all pairs, with a ParticleBelief of ``num_samples``. Runs through
    :func:`prefgym.benchmark.compare`; intervals are 95 % bootstrap intervals.
    """
    from prefgym.benchmark import CompareConfig, compare
    from prefgym.report import group_episodes

    config = CompareConfig(
        envs=("prefgym/Synthetic-v0",), policies=tuple(acquisitions), seeds=seeds,
        budget=num_queries, num_candidates=None,
        env_options={"resample_pool": True, "pool_size": pool_size, "dim": dim,
                     "num_samples": num_samples, "beta": beta})
    groups = group_episodes(compare(config, workers=workers, progress=False))
    records = []
    for name in config.policies:
        curves = np.array([e["alignment"] for e in groups[config.envs[0], name]])
        mean, low, high = bootstrap_mean(curves)
        record: dict[str, Any] = {"bench": "efficiency", "acquisition": name, "seeds": seeds}
        for mark in sorted({m for m in (*MARKS, num_queries) if m <= num_queries}):
            record[f"alignment@{mark}"] = round(float(mean[mark]), 3)
            record[f"ci95@{mark}"] = round(float(high[mark] - low[mark]) / 2, 3)
        records.append(record)
    return records


def _exact_mean_angle(answers: Sequence[tuple[Query, Any]], delta: float, num: int = 7200
                      ) -> float:
    """The exact posterior mean direction (radians) in d = 2 (uniform prior, β = 1), by a grid."""
    theta = np.linspace(0.0, 2 * np.pi, num, endpoint=False)
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    log_posterior = np.zeros(num)
    for query, answer in answers:
        log_p = query.query_type.log_likelihoods(circle @ query.features.T, delta)
        log_posterior += log_p[:, query.query_type.response_index(answer)]
    posterior = np.exp(log_posterior - log_posterior.max())
    return float(np.arctan2(posterior @ circle[:, 1], posterior @ circle[:, 0]))


_BELIEFS = {
    "particles": lambda seed: ParticleBelief(2, 1000, delta=0.5, rng=seed),
    "mcmc": lambda seed: MCMCBelief(2, delta=0.5, rng=seed),
    "mcmc_aprel": lambda seed: MCMCBelief.aprel(2, delta=0.5, rng=seed),
}


def belief_accuracy(problems: int = 10, num_answers: int = 15) -> list[dict[str, Any]]:
    """Angle between each belief's mean and the exact posterior mean, d = 2.

    Problem s of each query type (best-of-2, best-of-3, weak, ranking of 3) draws a 60 × 2
    pool (1.5·N(0, I)), a random w* and ``num_answers`` answers of a β = 1, δ = 0.5 person
    to random queries, with seed 100 + s; every belief (``particles``: M = 1000; ``mcmc``:
    the defaults; ``mcmc_aprel``: APReL's settings) sees the same answers.

    Returns
    -------
    list of dict
        Per belief: mean and worst angle (degrees) over the problems, ms per answer.
    """
    kinds = (Preference(2), Preference(3), WeakComparison(), FullRanking(3))
    gaps: dict[str, list[float]] = {name: [] for name in _BELIEFS}
    seconds: dict[str, float] = dict.fromkeys(_BELIEFS, 0.0)
    for kind in kinds:
        for seed in range(100, 100 + problems):
            rng = np.random.default_rng(seed)
            pool = TrajectorySet(1.5 * rng.standard_normal((60, 2)))
            user = SoftmaxUser(sample_unit_sphere(1, 2, rng)[0], beta=1.0, delta=0.5)
            answers = []
            for _ in range(num_answers):
                query = Query.from_pool(kind, rng.choice(60, kind.size, replace=False), pool)
                answers.append((query, user.respond(query, rng)))
            exact = _exact_mean_angle(answers, delta=0.5)
            for name, make in _BELIEFS.items():
                belief = make(seed)
                start = time.perf_counter()
                for query, answer in answers:
                    belief.update(query, answer)
                seconds[name] += time.perf_counter() - start
                angle = np.arctan2(belief.mean[1], belief.mean[0])
                gaps[name].append(abs(np.degrees(np.angle(np.exp(1j * (angle - exact))))))
    total = len(kinds) * problems * num_answers
    return [{"bench": "beliefs", "belief": name, "problems": len(gaps[name]),
             "answers": num_answers, "mean_deg": round(float(np.mean(gaps[name])), 2),
             "max_deg": round(float(np.max(gaps[name])), 2),
             "ms_per_answer": round(1e3 * seconds[name] / total, 2)} for name in _BELIEFS]
