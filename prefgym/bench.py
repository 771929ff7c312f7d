"""Figures for ``prefgym bench``: how fast the engine is, and how fast it learns.

- :func:`speed` — time to choose one mutual-information query over *all* slates of a pool
  (fast path next to the log-space path, same run), over a 100,000 and a 500,000-trajectory
  pool by search (next to 1,000 random pairs), belief-update times (one BLAS thread and
  the default, under load), env steps (one env and the native vector env next to the sync
  one), and peak memory (in fresh processes).
- :func:`search_quality` — the large-pool search against exhaustive search on beliefs taken
  from real episodes.
- :func:`efficiency` — alignment of acquisition functions on synthetic pools (through the
  compare harness).
- :func:`belief_accuracy` — how far each belief's mean is from the exact posterior mean
  (a grid over the circle, d = 2), and its time per answer.
- :func:`nonlinear_speed` — one answer and one mutual-information choice among 10,000
  candidate pairs with the Gaussian-process and ensemble beliefs, next to particles (and
  the same choice by ranking error reduction).

Each returns plain records (dicts) so the CLI can print them as JSON lines and a table.
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from prefgym import acquisition as acq
from prefgym import fast_scores
from prefgym.beliefs import MCMCBelief, ParticleBelief, sample_unit_sphere
from prefgym.candidates import all_subsets, random_subsets
from prefgym.optimizer import QueryOptimizer
from prefgym.queries import FullRanking, Preference, Query, WeakComparison
from prefgym.search import focused_slates
from prefgym.stats import bootstrap_half_width, marks_within
from prefgym.trajectories import TrajectorySet
from prefgym.users import SoftmaxUser

_PEAK_MEMORY_SCRIPT = """
import json, resource, numpy as np
import prefgym
from prefgym.bench import _selection_case
prefgym.limit_threads()
_selection_case({pool_size}, {num_samples}, np.random.default_rng(0), dim={dim})()
print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
"""

_UNDER_LOAD_SCRIPT = """
import json, numpy as np
from prefgym.bench import _answered_belief, _update_seconds
from prefgym.queries import Preference, Query
rng = np.random.default_rng(0)
belief, pool, user = _answered_belief({num_answers}, 1000, rng)
query = Query.from_pool(Preference(2), [0, 1], pool)
answer = user.respond(query, rng)
times = {{}}
for label, update in (("default_threads_ms", type(belief).update.__wrapped__),
                      ("one_thread_ms", type(belief).update)):
    runs = _update_seconds(update, belief, query, answer, 1.0, {repeats})
    times[label] = [round(1e3 * min(runs), 2), round(1e3 * max(runs), 2)]
print(json.dumps(times))
"""

_BUSY_SCRIPT = """
import time, numpy as np
a = np.random.default_rng(0).random((400, 400))
end = time.time() + {seconds}
while time.time() < end:
    a @ a
"""


def _selection_case(pool_size: int, num_samples: int, rng: np.random.Generator,
                    dim: int = 4, **options: Any):
    """A zero-argument callable that selects one MI query of a random pool (all pairs by
    default; ``options`` go to :class:`QueryOptimizer`)."""
    pool = TrajectorySet(rng.standard_normal((pool_size, dim)))
    belief = ParticleBelief(dim, num_samples, rng=rng)
    optimizer = QueryOptimizer("mutual_information", **options)
    return lambda: optimizer.select(belief, pool, rng)


def _peak_rss_mib(pool_size: int, num_samples: int, dim: int) -> float:
    """Peak RSS (MiB) of a fresh process choosing one MI pair of a random pool."""
    script = _PEAK_MEMORY_SCRIPT.format(pool_size=pool_size, num_samples=num_samples, dim=dim)
    output = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            check=True).stdout
    return round(json.loads(output.strip().splitlines()[-1]), 1)


def _best_of(function, repeats: int, *args: Any) -> float:
    """The shortest of ``repeats`` runs of ``function(*args)``, in seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function(*args)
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


def _update_seconds(update: Any, belief: ParticleBelief, query: Query, answer: Any,
                    threshold: float, repeats: int) -> list[float]:
    """Seconds of ``repeats`` runs of ``update(copy, query, answer)``, each on a fresh copy
    of ``belief`` with ``ess_threshold`` = ``threshold`` (0: never resample; 1: always)."""
    times = []
    for _ in range(repeats):
        fresh = copy.deepcopy(belief)
        fresh.ess_threshold = threshold
        start = time.perf_counter()
        update(fresh, query, answer)
        times.append(time.perf_counter() - start)
    return times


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


_EXHAUSTIVE_CASES = (  # (query type, N, target seconds or None): the issue's, or none set
    (Preference(2), 1000, 0.2), (WeakComparison(), 1000, None), (Preference(3), 200, None),
    (FullRanking(3), 200, None))


def exhaustive_speed(cases: Sequence[tuple] = _EXHAUSTIVE_CASES, num_samples: int = 100,
                     repeats: int = 3) -> list[dict[str, Any]]:
    """Seconds to score every slate of a random pool (d = 4, M = ``num_samples``) and pick
    the best: the default fast path (float32, top 100 re-scored exactly), float64, and the
    log-space path of :mod:`prefgym.acquisition` (the plain-numpy baseline), same run."""
    rng = np.random.default_rng(0)
    records = []
    for kind, pool_size, target in cases:
        pool = TrajectorySet(rng.standard_normal((pool_size, 4)))
        belief = ParticleBelief(4, num_samples, rng=rng)
        slates = all_subsets(pool_size, kind.size)
        utilities = belief.utilities(pool.features)
        ways = {f"{precision}_s": QueryOptimizer(query_type=kind, precision=precision)
                for precision in ("float32", "float64")}
        timings = {label: _best_of(optimizer.select, repeats, belief, pool, rng)
                   for label, optimizer in ways.items()}
        timings["log_space_s"] = _best_of(
            acq.block_scores, 1 if len(slates) > 10**6 else repeats, "mutual_information",
            slates, utilities, belief.weights, kind, belief.delta, rng)
        record = {"bench": "exhaustive", "query_type": repr(kind), "pool_size": pool_size,
                  "num_samples": num_samples, "slates": len(slates),
                  **{k: round(v, 4) for k, v in timings.items()},
                  "speedup": round(timings["log_space_s"] / timings["float32_s"], 1)}
        if target is not None:
            record["target_s"] = target
        records.append(record)
    return records


def search_speed(pool_sizes: Sequence[int] = (100_000, 500_000), dim: int = 8,
                 num_samples: int = 100, peak_memory: bool = True) -> list[dict[str, Any]]:
    """Seconds to choose one MI pair of a random pool of N × ``dim`` by the large-pool search
    (the first call, then a repeat), next to the same run's best of 1,000 random pairs, the
    env's focused candidate list (``focus_candidates=64``: every pair of the 64 least
    certain trajectories, :func:`~prefgym.search.focused_slates`; its draw in ms and its best
    MI) and the exhaustive time extrapolated from the same run's µs per pair; target ≤ 1 s."""
    rng = np.random.default_rng(0)
    per_pair = exhaustive_speed(cases=((Preference(2), 1000, None),), repeats=1)[0]
    us_per_pair = per_pair["float32_s"] / per_pair["slates"] * 1e6
    records = []
    for pool_size in pool_sizes:
        pool = TrajectorySet(rng.standard_normal((pool_size, dim)))
        belief = ParticleBelief(dim, num_samples, rng=rng)
        searched, randomly = QueryOptimizer(), QueryOptimizer(num_candidates=1000)
        first = _best_of(searched.select, 1, belief, pool, rng)
        repeat = _best_of(searched.select, 1, belief, pool, rng)
        random_seconds = _best_of(randomly.select, 1, belief, pool, rng)
        focus = (belief.utilities, pool.features, belief.weights, 2, 4096, 64,
                 np.empty(0, dtype=np.int64), np.random.default_rng(1))
        focused_seconds = _best_of(focused_slates, 3, *focus)
        focused_mi = searched.scores(belief, pool, focused_slates(*focus)).max()
        record = {"bench": "search", "pool_size": pool_size, "dim": dim,
                  "num_samples": num_samples, "first_s": round(first, 3),
                  "repeat_s": round(repeat, 3), "target_s": 1.0,
                  "mi": round(float(searched.select(belief, pool, rng).scores[0]), 4),
                  "random_1000_s": round(random_seconds, 3),
                  "random_1000_mi": round(float(randomly.select(belief, pool, rng).scores[0]), 4),
                  "focused_64_ms": round(1e3 * focused_seconds, 1),
                  "focused_64_mi": round(float(focused_mi), 4),
                  "exhaustive_s_extrapolated": round(
                      math.comb(pool_size, 2) * us_per_pair / 1e6)}
        if peak_memory:
            record["peak_rss_mib"] = _peak_rss_mib(pool_size, num_samples, dim)
        records.append(record)
    return records


def update_under_load(num_answers: int = 100, repeats: int = 7) -> dict[str, Any]:
    """A ParticleBelief (M = 1000, ``num_answers`` answers) takes one more with resampling
    and moves, in a fresh process with BLAS's default threads, while another process
    multiplies matrices: ``update`` (one BLAS thread, prefgym's default) next to the same
    update with the default threads. [best, worst] ms of ``repeats``."""
    busy = subprocess.Popen([sys.executable, "-c", _BUSY_SCRIPT.format(seconds=60)])
    try:
        time.sleep(0.5)
        script = _UNDER_LOAD_SCRIPT.format(num_answers=num_answers, repeats=repeats)
        output = subprocess.run([sys.executable, "-c", script], capture_output=True,
                                text=True, check=True).stdout
    finally:
        busy.kill()
        busy.wait()
    return {"bench": "threads", "belief": "particles", "num_samples": 1000,
            "answers": num_answers, **json.loads(output.strip().splitlines()[-1])}


def vector_steps_per_second(envs: Any, num_steps: int, seed: int = 0) -> tuple[float, float]:
    """Env steps per wall-clock second and per CPU second of this process of a vector env
    ``envs`` taking random legal actions (about ``num_steps`` steps, autoresets included),
    after a one-episode warm-up."""
    batches = max(1, num_steps // envs.num_envs)
    rng = np.random.default_rng(seed)
    observation, _ = envs.reset(seed=seed)
    for batch in range(31 + batches):  # 31: one episode of the default budget, a reset
        if batch == 31:
            start, cpu = time.perf_counter(), time.process_time()
        mask = observation["action_mask"]
        observation = envs.step((rng.random(mask.shape) * mask).argmax(axis=1))[0]
    steps = batches * envs.num_envs
    return steps / (time.perf_counter() - start), steps / (time.process_time() - cpu)


def vector_env_speed(num_envs: int = 16, num_steps: int = 4800, num_candidates: int = 64,
                     env_id: str = "prefgym/Synthetic-v0", seed: int = 0) -> dict[str, Any]:
    """Env steps per second of ``gym.make_vec(env_id, num_envs, "vector_entry_point")`` and,
    in the same run, of ``vectorization_mode="sync"`` (E single envs stepped in a loop):
    random legal actions after a one-episode warm-up, autoresets included. Rates per
    wall-clock second and per CPU second of this process (less disturbed by a shared
    machine); target ≥ 20,000 steps/s at E = 16."""
    import gymnasium as gym

    rates = {}
    for mode in ("vector_entry_point", "sync"):
        envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode,
                            num_candidates=num_candidates)
        rates[mode] = vector_steps_per_second(envs, num_steps, seed)
        envs.close()
    (vector, vector_cpu), (sync, sync_cpu) = rates["vector_entry_point"], rates["sync"]
    return {"bench": "vector_env", "env_id": env_id, "num_envs": num_envs,
            "num_candidates": num_candidates, "steps_per_s": round(vector),
            "steps_per_cpu_s": round(vector_cpu), "sync_steps_per_s": round(sync),
            "sync_steps_per_cpu_s": round(sync_cpu), "ratio": round(vector / sync, 2),
            "target_steps_per_s": 20_000, "load_average": round(os.getloadavg()[0], 2)}


def speed(
    pool_sizes: Sequence[int] = (200, 1000),
    sample_counts: Sequence[int] = (100, 1000),
    answer_counts: Sequence[int] = (10, 30, 100),
    repeats: int = 3,
    peak_memory: bool = True,
    env_steps: int = 6000,
    search_sizes: Sequence[int] = (100_000, 500_000),
    exhaustive: bool = True,
    under_load: bool = True,
    vector_steps: int = 4800,
) -> list[dict[str, Any]]:
    """Timing records.

    ``select`` records: seconds to choose one mutual-information pair over all C(N, 2)
    pairs (best of ``repeats``; one run when over 2 s). ``update`` records: a ParticleBelief
    (M = 1000) that already holds n answers takes one more — ``reweight_ms`` without
    resampling, ``resample_move_ms`` when the answer triggers resampling and the MH moves
    over all n + 1 answers (the worst case). ``memory``: peak RSS of a fresh process doing
    the largest selection. ``env``: steps per second of Synthetic-v0 (:func:`env_speed`).
    Then :func:`exhaustive_speed`, :func:`search_speed` (``search_sizes``; none: skipped),
    :func:`update_under_load` and :func:`vector_env_speed` (``vector_steps``; 0: skipped).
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
            times = _update_seconds(type(belief).update, belief, query, answer, threshold,
                                    repeats)
            timings[label] = round(min(times) * 1e3, 3)
        records.append({"bench": "update", "belief": "particles", "num_samples": 1000,
                        "answers": num_answers, **timings})
    records.append(env_speed(num_steps=env_steps))
    if peak_memory:
        pool_size, num_samples = max(pool_sizes), max(sample_counts)
        records.append({"bench": "memory", "pool_size": pool_size, "num_samples": num_samples,
                        "peak_rss_mib": _peak_rss_mib(pool_size, num_samples, 4)})
    if exhaustive:
        records.extend(exhaustive_speed(repeats=repeats))
    if search_sizes:
        records.extend(search_speed(search_sizes, peak_memory=peak_memory))
    if under_load:
        records.append(update_under_load())
    if vector_steps:
        records.append(vector_env_speed(num_steps=vector_steps))
    return records


def search_quality(episodes: int = 6, pool_size: int = 5000, num_samples: int = 100,
                   marks: Sequence[int] = (0, 5, 15, 30)) -> list[dict[str, Any]]:
    """The large-pool search's MI against the exhaustive best, on beliefs of real episodes.

    Episode s (seed s) draws a pool Φ ~ N(0, I) of ``pool_size`` × d (d = 4, 6, 8 in turn),
    a softmax person (β = 1, w* uniform on the sphere) and a ParticleBelief of
    ``num_samples``, then asks 30 MI queries (each the best of 5,000 random pairs); the
    belief after each of ``marks`` answers is one problem. For each: the exhaustive best over
    all C(N, 2) pairs (fast path, float64), the search's best (``QueryOptimizer(search=True)``)
    and the best of 1,000 random pairs, as fractions of the exhaustive best (asked pairs
    included everywhere).
    """
    if math.comb(pool_size, 2) <= max(marks):
        raise ValueError(f"pool_size: an episode asks {max(marks) + 1} different pairs; a "
                         f"pool of {pool_size} has {math.comb(pool_size, 2)}")
    kind = Preference(2)
    records = []
    for seed in range(episodes):
        rng = np.random.default_rng(seed)
        dim = (4, 6, 8)[seed % 3]
        pool = TrajectorySet(rng.standard_normal((pool_size, dim)))
        user = SoftmaxUser(sample_unit_sphere(1, dim, rng)[0])
        belief = ParticleBelief(dim, num_samples, rng=rng)
        asker = QueryOptimizer(num_candidates=5000)
        for answered in range(max(marks) + 1):
            if answered in marks:
                records.append(_search_problem(belief, pool, kind, seed, dim, answered))
            query = asker.select(belief, pool, rng).queries[0]
            belief.update(query, user.respond(query, rng))
    return records


def _search_problem(belief: ParticleBelief, pool: TrajectorySet, kind: Preference, seed: int,
                    dim: int, answered: int) -> dict[str, Any]:
    exp = fast_scores.exp_utilities(belief.utilities(pool.features), belief.weights,
                                    np.float64)
    best = 0.0
    for first in range(0, len(pool) - 1):  # one anchored pass per trajectory: no N² array
        best = max(best, float(fast_scores.anchored_scores(
            "mutual_information", kind, exp, np.array([first]), belief.delta)[first + 1:].max()))
    start = time.perf_counter()
    found = QueryOptimizer(search=True, exclude_asked=False).select(  # as the exhaustive
        belief, pool, np.random.default_rng(seed))
    seconds = time.perf_counter() - start
    random_pairs = random_subsets(len(pool), 2, 1000, np.random.default_rng(seed))
    random_best = fast_scores.scores("mutual_information", kind, exp, random_pairs,
                                     belief.delta).max()
    return {"bench": "search_quality", "seed": seed, "dim": dim, "answers": answered,
            "exhaustive_mi": round(best, 4), "search_fraction": round(found.scores[0] / best, 4),
            "random_1000_fraction": round(float(random_best) / best, 4),
            "search_s": round(seconds, 3)}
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
        curves = np.array([e["alignment"] for e in groups[config.envs[0], name, "particles"]])
        mean, half = curves.mean(axis=0), bootstrap_half_width(curves)
        record: dict[str, Any] = {"bench": "efficiency", "acquisition": name, "seeds": seeds}
        for mark in marks_within(num_queries):
            record[f"alignment@{mark}"] = round(float(mean[mark]), 3)
            record[f"ci95@{mark}"] = round(float(half[mark]), 3)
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


def nonlinear_speed(pool_size: int = 1000, num_candidates: int = 10_000, num_answers: int = 30,
                    repeats: int = 5, beliefs: Sequence[str] = ("particles", "gp", "ensemble"),
                    seed: int = 0) -> list[dict[str, Any]]:
    """Seconds for one more answer (the belief's update) and one MI query chosen among
    ``num_candidates`` random pairs, on a synthetic pool (N × 4), each belief (env
    defaults, :func:`prefgym.belief_factory.make_belief`) after ``num_answers`` answers of
    the ``"gp"`` person; best of ``repeats``, each from a copy of the answered belief.
    ``ranking_ms``: the same choice by ``ranking_error_reduction`` (same candidates)."""
    from prefgym.belief_factory import make_belief
    from prefgym.people import make_person

    rng = np.random.default_rng(seed)
    pool = TrajectorySet(rng.standard_normal((pool_size, 4)))
    person = make_person("gp", pool, rng)
    optimizer, ranking = (QueryOptimizer(name, query_type="preference",
                                         num_candidates=num_candidates)
                          for name in ("mutual_information", "ranking_error_reduction"))
    queries = [Query.from_pool(Preference(2), rng.choice(pool_size, 2, replace=False), pool)
               for _ in range(num_answers + 1)]
    answers = [person.respond(query, rng) for query in queries]
    records = []
    for name in beliefs:
        belief = make_belief(name, pool, rng=seed)
        for query, answer in zip(queries[:-1], answers[:-1], strict=True):
            belief.update(query, answer)
        updates, selections, rankings = [], [], []
        for repeat in range(repeats):
            fresh = copy.deepcopy(belief)
            start = time.perf_counter()
            fresh.update(queries[-1], answers[-1])
            middle = time.perf_counter()
            optimizer.select(fresh, pool, np.random.default_rng(repeat))
            end = time.perf_counter()
            ranking.select(fresh, pool, np.random.default_rng(repeat))
            updates.append(middle - start)
            selections.append(end - middle)
            rankings.append(time.perf_counter() - end)
        best = int(np.argmin(np.add(updates, selections)))
        records.append({"bench": "nonlinear", "belief": name, "num_samples": belief.num_samples,
                        "pool_size": pool_size, "candidates": num_candidates,
                        "answers": num_answers, "update_ms": round(1e3 * updates[best], 1),
                        "select_ms": round(1e3 * selections[best], 1),
                        "ranking_ms": round(1e3 * min(rankings), 1),
                        "total_s": round(updates[best] + selections[best], 3),
                        "target_s": 0.5 if name == "gp" else None})
    return records
