"""Turning rollouts into TrajectorySets: per-trajectory seeds, processes, progress, cache.

Two entry points share one engine:

- :func:`rollout_pool` for *your* env, feature function and policy (records the actions);
- :func:`build_pool` for a built-in domain (records the behaviour policy and its seed, which
  regenerate the actions exactly, so bundled pools stay small), standardised and cached.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from prefgym._validation import positive_int
from prefgym.sources.domains import Domain, get_domain
from prefgym.sources.rollout import (
    FeatureFn,
    Policy,
    Probe,
    encode_action,
    make_env,
    resolve_env_id,
    run_episode,
    trajectory_seeds,
    uniform_random,
)
from prefgym.stats import installed_versions
from prefgym.trajectories import TrajectorySet

RECIPE_VERSION = 1  # bump when a feature function or behaviour mix changes


@dataclass(frozen=True)
class _Recipe:
    """Everything a worker process needs to roll out trajectories (must pickle)."""

    env_id: str
    env_kwargs: Mapping[str, Any]
    horizon: int
    features: FeatureFn
    policies: Mapping[str, Callable[..., Policy]]
    probe: Probe | None


@dataclass(frozen=True)
class _Result:
    raw: np.ndarray
    actions: list[Any]
    steps: int


def _run_items(recipe: _Recipe, items: Sequence[tuple[int, str, dict[str, Any]]],
               env: gym.Env | None = None) -> list[_Result]:
    """Roll out ``(seed, policy name, policy params)`` items in one env."""
    own = env is None
    env = make_env(recipe.env_id, recipe.env_kwargs) if own else env
    results = []
    try:
        for seed, name, params in items:
            policy = recipe.policies[name](**params)
            rollout = run_episode(env, recipe.horizon, seed, policy, recipe.probe)
            raw = np.asarray(recipe.features(rollout), dtype=np.float64)
            actions = [encode_action(a, env.action_space) for a in rollout.actions]
            results.append(_Result(raw, actions, len(rollout)))
    finally:
        if own:
            env.close()
    return results


def _collect(recipe: _Recipe, items: list[tuple[int, str, dict[str, Any]]], workers: int,
             progress: bool, env: gym.Env | None = None, label: str = "rollouts"
             ) -> list[_Result]:
    """Run all items, in order, over ``workers`` processes with a progress bar."""
    bar = tqdm(total=len(items), desc=label, unit="traj", disable=not progress)
    if workers == 1 or env is not None:
        results = []
        for item in items:
            results.extend(_run_items(recipe, [item], env))
            bar.update()
        bar.close()
        return results
    size = max(1, min(25, len(items) // (4 * workers)))  # trajectories per worker task
    chunks = [items[i:i + size] for i in range(0, len(items), size)]
    done: dict[int, list[_Result]] = {}
    with ProcessPoolExecutor(workers, mp_context=get_context("fork")) as pool:
        futures = {pool.submit(_run_items, recipe, chunk): k for k, chunk in enumerate(chunks)}
        for future in as_completed(futures):
            done[futures[future]] = future.result()
            bar.update(len(done[futures[future]]))
    bar.close()
    return [r for k in range(len(chunks)) for r in done[k]]


def _check_raw(results: list[_Result], names: Sequence[str]) -> np.ndarray:
    raw = np.stack([r.raw for r in results])
    if raw.ndim != 2 or raw.shape[1] != len(names):
        raise ValueError(f"features: expected {len(names)} features per trajectory, "
                         f"got shape {raw.shape[1:]}")
    if not np.all(np.isfinite(raw)):
        raise ValueError("features: the feature function returned NaN or infinite values")
    return raw


def standardise(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre and scale feature columns.

    Parameters
    ----------
    raw : ndarray, shape (N, d)

    Returns
    -------
    features : ndarray, shape (N, d)
        ``(raw - mean) / scale``.
    mean, scale : ndarray, shape (d,)
        Column means and standard deviations (1 where a column is constant).
    """
    mean = raw.mean(axis=0)
    scale = raw.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return (raw - mean) / scale, mean, scale


def rollout_pool(
    env: str | gym.Env,
    features: FeatureFn,
    n: int,
    horizon: int,
    policy: Policy = uniform_random,
    seed: int = 0,
    feature_names: Sequence[str] | None = None,
    probe: Probe | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    workers: int = 1,
    progress: bool = False,
) -> TrajectorySet:
    """Roll out ``n`` trajectories of your own env into a :class:`TrajectorySet`.

    Parameters
    ----------
    env : str or gymnasium.Env
        An env id (made with ``env_kwargs``) or an env instance (then ``workers`` must be 1).
    features : callable
        ``features(rollout) -> array of shape (d,)`` over a :class:`~prefgym.sources.Rollout`.
    n, horizon : int
        Number of trajectories and maximum steps per trajectory.
    policy : callable
        ``policy(observation, env, rng) -> action``; random by default. With ``workers > 1``
        it, ``features`` and ``probe`` must be picklable (module-level functions).
    seed : int
        Pool seed; trajectory i is reset with seed ``trajectory_seeds(seed, n)[i]``.

    Returns
    -------
    TrajectorySet
        Raw (unstandardised) features, shape (n, d); metadata[i] is the replay record
        ``{"env", "env_kwargs", "seed", "horizon", "actions"}``.
    """
    n, horizon, workers = (positive_int(n, "n"), positive_int(horizon, "horizon"),
                           positive_int(workers, "workers"))
    if not callable(features):
        raise TypeError("features: expected a callable features(rollout) -> array")
    if isinstance(env, gym.Env):
        if workers != 1:
            raise ValueError("workers: an env instance can only be rolled out in one process; "
                             "pass its id to use several")
        env_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        instance: gym.Env | None = env
    elif isinstance(env, str):
        env_id, instance = env, None
    else:
        raise TypeError(f"env: expected an env id or a gymnasium.Env, got {type(env).__name__}")
    kwargs = dict(env_kwargs or {})
    recipe = _Recipe(env_id, kwargs, horizon, features, {"policy": _Fixed(policy)}, probe)
    seeds = trajectory_seeds(seed, n)
    results = _collect(recipe, [(s, "policy", {}) for s in seeds], workers, progress, instance)
    raw = _check_raw(results, feature_names or [f"f{j}" for j in range(len(results[0].raw))])
    records = [{"env": env_id, "env_kwargs": kwargs, "seed": s, "horizon": horizon,
                "actions": r.actions} for s, r in zip(seeds, results, strict=True)]
    return TrajectorySet(raw, records, feature_names)


@dataclass(frozen=True)
class _Fixed:
    """A picklable factory that returns the same policy."""

    policy: Policy

    def __call__(self) -> Policy:
        return self.policy


def cache_dir() -> Path:
    """Where built pools are cached: ``$PREFGYM_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/prefgym/pools``, else ``~/.cache/prefgym/pools``."""
    if os.environ.get("PREFGYM_CACHE_DIR"):
        return Path(os.environ["PREFGYM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "prefgym" / "pools"


def rebuild_command(domain: str, n: int, horizon: int, seed: int) -> str:
    """The ``prefgym build-pool`` command line that rebuilds a pool exactly."""
    return f"prefgym build-pool {domain} --pool-size {n} --horizon {horizon} --seed {seed}"


def build_pool(
    domain: str | Domain,
    n: int = 1000,
    horizon: int | None = None,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    cache: bool = True,
    store_actions: bool = False,
) -> TrajectorySet:
    """Roll out a built-in domain into a standardised :class:`TrajectorySet`.

    Parameters
    ----------
    domain : str or Domain
        A name from :data:`prefgym.sources.DOMAIN_NAMES` (or a :class:`Domain`).
    n : int
        Number of trajectories.
    horizon : int, optional
        Steps per trajectory (the domain's default if omitted).
    seed : int
        Pool seed: fixes every trajectory's reset seed and behaviour policy.
    workers : int
        Processes to roll out in (the result does not depend on it).
    progress : bool
        Show a tqdm progress bar.
    cache : bool
        Read/write the pool under :func:`cache_dir`, keyed by a hash of the full recipe and
        the installed versions of the domain's packages.
    store_actions : bool
        Also store every action in the records (large; replay does not need them).

    Returns
    -------
    TrajectorySet
        Features standardised per column, shape (n, d). ``metadata[i]`` is the replay record
        ``{"domain", "env", "env_kwargs", "seed", "horizon", "policy": {"name", "params"},
        "steps", "raw_features", "pool": {"mean", "scale", "command", "recipe_version",
        "versions"}}``; ``env`` is the id actually made (see
        :data:`~prefgym.sources.rollout.PETTINGZOO_TWINS`) and ``versions`` the installed
        versions of ``Domain.packages``.
    """
    spec = domain if isinstance(domain, Domain) else get_domain(domain)
    n, workers = positive_int(n, "n"), positive_int(workers, "workers")
    horizon = spec.horizon if horizon is None else positive_int(horizon, "horizon")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    env_id, versions = resolve_env_id(spec.env_id), installed_versions(spec.packages)
    recipe_key = {"domain": spec.name, "env": env_id, "env_kwargs": spec.env_kwargs,
                  "n": n, "horizon": horizon, "seed": int(seed), "actions": store_actions,
                  "recipe_version": RECIPE_VERSION, "versions": versions}
    digest = hashlib.sha256(json.dumps(recipe_key, sort_keys=True).encode()).hexdigest()[:16]
    path = cache_dir() / f"{spec.name}-{digest}.npz"
    if cache and path.is_file():
        return TrajectorySet.load(path)
    seeds = trajectory_seeds(int(seed), n)
    items = [(s, *spec.sample_policy(np.random.default_rng([s, 2]))) for s in seeds]
    recipe = _Recipe(env_id, spec.env_kwargs, horizon, spec.features, spec.policies, spec.probe)
    results = _collect(recipe, items, workers, progress, label=spec.name)
    raw = _check_raw(results, spec.feature_names)
    features, mean, scale = standardise(raw)
    pool_info = {"mean": mean.tolist(), "scale": scale.tolist(),
                 "command": rebuild_command(spec.name, n, horizon, int(seed)),
                 "recipe_version": RECIPE_VERSION, "versions": versions}
    records = []
    for (s, name, params), result in zip(items, results, strict=True):
        record = {"domain": spec.name, "env": env_id, "env_kwargs": spec.env_kwargs,
                  "seed": s, "horizon": horizon, "policy": {"name": name, "params": params},
                  "steps": result.steps, "raw_features": result.raw.tolist(), "pool": pool_info}
        if store_actions:
            record["actions"] = result.actions
        records.append(record)
    pool = TrajectorySet(features, records, spec.feature_names)
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(path.stem + f".{os.getpid()}.tmp.npz")
        pool.save(temporary)
        temporary.replace(path)
    return pool
