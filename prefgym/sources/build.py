"""Turning rollouts into TrajectorySets: per-trajectory seeds, shards, workers, progress, cache.

Two entry points share one engine (trajectories in fixed shards, each shard one task for
:func:`prefgym._backends.run_tasks`: this process, local processes or Ray):

- :func:`rollout_pool` for *your* env, feature function and policy (records the actions);
- :func:`build_pool` for a built-in domain (records the behaviour policy and its seed, which
  regenerate the actions exactly, so bundled pools stay small), standardised and cached;
  each finished shard is kept on disk, so a killed build resumes.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import pickle
import shutil
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from prefgym._backends import check_backend, run_tasks
from prefgym._files import lock_file, recipe_digest, replaced_atomically
from prefgym._validation import (
    as_feature_matrix,
    as_feature_names,
    boolean,
    positive_int,
    renamed,
)
from prefgym.sources.domains import DOMAIN_NAMES, Domain, get_domain
from prefgym.sources.rollout import (
    FeatureFn,
    Policy,
    Probe,
    encode_action,
    feature_values,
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
    actions: bool  # send every action back (records that store them)


@dataclass(frozen=True)
class _Result:
    raw: np.ndarray
    actions: list[Any] | None
    steps: int


_Item = tuple[int, str, dict[str, Any]]  # (reset seed, policy name, policy params)
_MAX_SHARD = 250  # trajectories per shard: a kill loses at most this much work per worker


def _shards(n: int) -> list[range]:
    """The split of trajectories 0 … n−1 into shards of at most ``_MAX_SHARD`` (about 64
    shards for small pools). It depends on ``n`` alone, so any number of workers, either
    backend and a resumed run all roll out the same shards."""
    size = min(_MAX_SHARD, -(-n // 64))
    return [range(start, min(start + size, n)) for start in range(0, n, size)]


def _run_shard(recipe: _Recipe, index: int, items: Sequence[_Item],
               env: gym.Env | None = None) -> tuple[int, list[_Result]]:
    """Roll out shard ``index``'s items one after another in one env (made here unless
    given): ``(index, one result per item)``."""
    own = env is None
    env = make_env(recipe.env_id, recipe.env_kwargs) if own else env
    results = []
    try:
        for seed, name, params in items:
            policy = recipe.policies[name](**params)
            rollout = run_episode(env, recipe.horizon, seed, policy, recipe.probe)
            raw = feature_values(recipe.features, rollout)
            actions = ([encode_action(a, env.action_space) for a in rollout.actions]
                       if recipe.actions else None)
            results.append(_Result(raw, actions, len(rollout)))
    finally:
        if own:
            env.close()
    return index, results


def _roll_out(recipe: _Recipe, items: Sequence[_Item], todo: Sequence[int], workers: int,
              backend: str = "local", ray_address: str | None = None,
              env: gym.Env | None = None) -> Iterator[tuple[int, list[_Result]]]:
    """The shards ``todo`` of :func:`_shards`, ``(index, results)`` as each finishes."""
    shards = _shards(len(items))
    tasks = [(recipe, k, [items[i] for i in shards[k]], env) for k in todo]
    return run_tasks(_run_shard, tasks, workers, backend, ray_address)


def _shard_path(work: Path, index: int) -> Path:
    return work / f"shard-{index:06d}.npz"


def _write_shard(path: Path, results: list[_Result]) -> None:
    """One finished shard: ``raw`` (S, d), ``steps`` (S,) and the actions as UTF-8 JSON."""
    arrays = {"raw": np.stack([r.raw for r in results]),
              "steps": np.array([r.steps for r in results])}
    if results[0].actions is not None:
        text = json.dumps([r.actions for r in results])
        arrays["actions"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    with replaced_atomically(path) as temporary, temporary.open("wb") as handle:
        np.savez(handle, **arrays)


def _read_shard(path: Path, size: int) -> list[_Result]:
    try:
        with np.load(path, allow_pickle=False) as data:
            raw, steps = data["raw"], data["steps"]
            actions = (json.loads(data["actions"].tobytes().decode("utf-8"))
                       if "actions" in data.files else [None] * size)
    except Exception as error:  # zipfile, zlib and numpy each raise their own
        raise ValueError(f"work: the shard {str(path)!r} cannot be read ({error}); delete it "
                         "and run again to roll it out again") from None
    if not len(raw) == len(steps) == len(actions) == size:
        raise ValueError(f"work: the shard {str(path)!r} holds {len(raw)} trajectories, "
                         f"expected {size}; delete it and run again")
    return [_Result(r, a, int(t)) for r, a, t in zip(raw, actions, steps, strict=True)]


def _build_shards(recipe: _Recipe, items: Sequence[_Item], work: Path | None, workers: int,
                  backend: str, ray_address: str | None, progress: bool, label: str,
                  env: gym.Env | None = None) -> list[_Result]:
    """Every trajectory's result, in order. With a ``work`` folder: roll out every shard it
    lacks, writing each as it finishes, then read them all back from it; without, keep the
    shards in memory (nothing on disk, nothing to resume)."""
    shards = _shards(len(items))
    todo = [k for k in range(len(shards)) if work is None or not _shard_path(work, k).is_file()]
    done = len(items) - sum(len(shards[k]) for k in todo)
    kept: dict[int, list[_Result]] = {}
    runner = _roll_out(recipe, items, todo, workers, backend, ray_address, env)
    with tqdm(total=len(items), initial=done, desc=label, unit="traj",
              disable=not progress) as bar, contextlib.closing(runner):
        for index, results in runner:
            if work is None:
                kept[index] = results
            else:
                try:
                    _write_shard(_shard_path(work, index), results)
                except OSError as error:
                    raise _unwritable(_shard_path(work, index), error) from None
            bar.update(len(results))
    if work is None:
        return [r for k in range(len(shards)) for r in kept[k]]
    return [r for k, shard in enumerate(shards)
            for r in _read_shard(_shard_path(work, k), len(shard))]


def _check_raw(results: list[_Result], names: Sequence[str]) -> np.ndarray:
    shapes = sorted({r.raw.shape for r in results})
    if shapes != [(len(names),)]:  # a scalar, a matrix, or a length that varies
        raise ValueError(f"features: expected {len(names)} features per trajectory (shape "
                         f"({len(names)},)), got shape {', '.join(map(str, shapes))}")
    raw = np.stack([r.raw for r in results])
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
    raw = as_feature_matrix(raw, "raw")  # a list was "'list' object has no attribute 'mean'"
    mean = raw.mean(axis=0)
    constant = np.ptp(raw, axis=0) == 0  # its std is rounding (~1e-17), not 0
    scale = np.where(constant, 1.0, raw.std(axis=0))
    return np.where(constant, 0.0, (raw - mean) / scale), mean, scale


def _registered_limit(env_id: str) -> int | None:
    """``max_episode_steps`` of a registered Gymnasium id, or None (unregistered, no limit)."""
    try:
        return gym.spec(env_id).max_episode_steps
    except (gym.error.Error, ImportError, ValueError):  # not registered (here)
        return None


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
        An env id (made with ``env_kwargs``) or an env instance (then ``workers`` must be 1
        and its spec, if it has one, gives the id and kwargs the records keep, with its
        ``max_episode_steps`` where that is not the registered one).
    features : callable
        ``features(rollout) -> array of shape (d,)`` over a :class:`~prefgym.sources.Rollout`.
    n, horizon : int
        Number of trajectories and maximum steps per trajectory.
    policy : callable
        ``policy(observation, env, rng) -> action``; random by default. With ``workers > 1``
        it, ``features`` and ``probe`` must be picklable (module-level functions).
    seed : int
        Pool seed; trajectory i is reset with seed ``trajectory_seeds(seed, n)[i]``.
    feature_names : sequence of str, optional
        One name per feature (default ``f0``, ``f1``, …).
    probe : callable, optional
        ``probe(env) -> dict``, called after ``reset`` and after every ``step``; its values
        arrive stacked in ``rollout.states`` (shape ``(T + 1, ...)``).
    env_kwargs : mapping, optional
        Keyword arguments of ``gym.make`` for an env id (not for an env instance).
    workers : int
        Local processes; the pool does not depend on their number.
    progress : bool
        Show a progress bar.

    Returns
    -------
    TrajectorySet
        Raw (unstandardised) features, shape (n, d); metadata[i] is the replay record
        ``{"env", "env_kwargs", "seed", "horizon", "actions"}``.
    """
    n, horizon, workers = (positive_int(n, "n"), positive_int(horizon, "horizon"),
                           positive_int(workers, "workers"))
    seed = positive_int(seed, "seed", minimum=0)
    progress = boolean(progress, "progress")
    if not callable(features):
        raise TypeError("features: expected a callable features(rollout) -> array")
    if not callable(policy):
        raise TypeError("policy: expected a callable policy(observation, env, rng) -> action")
    if probe is not None and not callable(probe):
        raise TypeError("probe: expected a callable probe(env) -> dict, or None")
    # as a list: an array's truth value was ambiguous, after the rollouts, and a generator
    # was used up by the check
    feature_names = as_feature_names(feature_names)
    if env_kwargs is not None and not isinstance(env_kwargs, Mapping):  # was dict()'s error
        raise TypeError(f"env_kwargs: expected a dict of keyword arguments or None, got "
                        f"{type(env_kwargs).__name__}")
    if isinstance(env, gym.Env):
        if workers != 1:
            raise ValueError("workers: an env instance can only be rolled out in one process; "
                             "pass its id to use several")
        if env_kwargs:
            raise ValueError("env_kwargs: an env instance is already made; pass its id to "
                             "make it with these kwargs")
        # the spec's kwargs are what it was made with: replay makes it again from them
        if env.spec is None or env.spec.additional_wrappers:
            made = ("was not made by gym.make" if env.spec is None else
                    f"is wrapped in {', '.join(w.name for w in env.spec.additional_wrappers)}")
            raise ValueError(f"env: this instance {made}, and replays remake an env from its "
                             f"id and kwargs alone (they would step another env); pass the "
                             f"id of an env made with the wrappers")
        env_id = env.spec.id
        kwargs = copy.deepcopy(dict(env.spec.kwargs))
        # and its own step limit (gym.make(id, max_episode_steps=...), a TimeLimit), which
        # the spec keeps apart: a replay under the registered one ran another number of steps
        if env.spec.max_episode_steps != _registered_limit(env_id):
            kwargs["max_episode_steps"] = env.spec.max_episode_steps
        instance: gym.Env | None = env
    elif isinstance(env, str):
        env_id, instance = env, None
        kwargs = copy.deepcopy(dict(env_kwargs or {}))
    else:
        raise TypeError(f"env: expected an env id or a gymnasium.Env, got {type(env).__name__}")
    if workers > 1:
        for name, value in (("features", features), ("policy", policy), ("probe", probe)):
            _check_picklable(value, name)
    recipe = _Recipe(env_id, kwargs, horizon, features, {"policy": _Fixed(policy)}, probe,
                     actions=True)
    seeds = trajectory_seeds(seed, n)
    items = [(s, "policy", {}) for s in seeds]
    try:
        results = _build_shards(recipe, items, None, workers, "local", None, progress,
                                "rollouts", instance)
    except ValueError as error:  # make_env's "env_id: …" is this function's env
        raise renamed(error, "env_id", "env") from None
    raw = _check_raw(results, feature_names or [f"f{j}" for j in range(results[0].raw.size)])
    records = [{"env": env_id, "env_kwargs": kwargs, "seed": s, "horizon": horizon,
                "actions": r.actions} for s, r in zip(seeds, results, strict=True)]
    return TrajectorySet(raw, records, feature_names)


def _check_picklable(value: Any, name: str) -> None:
    """A TypeError naming ``name`` unless ``value`` pickles, as it must to reach a worker."""
    try:
        pickle.dumps(value)
    except (pickle.PicklingError, AttributeError, TypeError) as error:
        raise TypeError(f"{name}: with workers > 1 it is sent to other processes and must "
                        f"pickle: pass a module-level function, not a lambda or a local one "
                        f"({error})") from None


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


def rebuild_command(domain: str, n: int, horizon: int, seed: int,
                    store_actions: bool = False) -> str:
    """The ``prefgym build-pool`` command line that rebuilds a pool exactly."""
    return (f"prefgym build-pool {domain} --pool-size {n} --horizon {horizon} --seed {seed}"
            + (" --store-actions" if store_actions else ""))


def build_pool(
    domain: str | Domain,
    n: int = 1000,
    horizon: int | None = None,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    cache: bool = True,
    store_actions: bool = False,
    *,
    backend: str = "local",
    ray_address: str | None = None,
) -> TrajectorySet:
    """Roll out a built-in domain into a standardised :class:`TrajectorySet`.

    The trajectories are rolled out in shards (at most 250 each); with ``cache``, each
    finished shard is written at once to a work folder beside the cache entry
    (``<cache entry>.work/``), so a build that is killed resumes where it stopped when it
    is run again with the same arguments. Once every shard exists the pool is assembled
    and saved in the cache, and the work folder removed.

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
        Local processes to roll out in; for ``backend="ray"``, the CPUs of a Ray instance
        started here. The pool does not depend on it, on the backend, or on being resumed.
    progress : bool
        Show a tqdm progress bar (a resumed build starts at the trajectories already done).
    cache : bool
        Read/write the pool under :func:`cache_dir`, keyed by a hash of the full recipe and
        the installed versions of the domain's packages; a second build of the same pool
        waits for the first and reads its result. Without it nothing is kept on disk and a
        killed build starts again from zero. A :class:`Domain` of your own is never cached:
        its functions are not part of the key (nor can its records be replayed by name).
    store_actions : bool
        Also store every action in the records (large; replay does not need them).
    backend : str
        ``"local"`` (processes on this machine) or ``"ray"`` (a Ray cluster: shards run as
        Ray tasks and come back here to be written).
    ray_address : str, optional
        An existing Ray cluster (``backend="ray"`` only); default starts a local one.

    Returns
    -------
    TrajectorySet
        Features standardised per column, shape (n, d). ``metadata[i]`` is the replay record
        ``{"domain", "env", "env_kwargs", "seed", "horizon", "policy": {"name", "params"},
        "steps", "raw_features", "pool": {"mean", "scale", "command", "recipe_version",
        "versions"}}``; ``env`` is the id actually made (see
        :data:`~prefgym.sources.rollout.PETTINGZOO_TWINS`) and ``versions`` the installed
        versions of ``Domain.packages``. The ``pool`` dict is one object shared by every
        record (saved once).
    """
    n = positive_int(n, "n")
    progress, cache, store_actions = (boolean(progress, "progress"), boolean(cache, "cache"),
                                      boolean(store_actions, "store_actions"))
    workers = check_backend(workers, backend, ray_address)
    if horizon is not None:
        horizon = positive_int(horizon, "horizon")
    seed = positive_int(seed, "seed", minimum=0)  # "x" or None a TypeError, as rollout_pool's
    spec = domain if isinstance(domain, Domain) else get_domain(domain)
    cache = cache and spec.name in DOMAIN_NAMES and spec == get_domain(spec.name)
    horizon = spec.horizon if horizon is None else horizon
    env_id, versions = resolve_env_id(spec.env_id), installed_versions(spec.packages)
    limit = spec.max_horizon or _registered_limit(env_id)
    if limit is not None and horizon > limit:  # 1 − t_crash / horizon would mean another thing
        raise ValueError(f"horizon: {spec.name} episodes end after at most {limit} steps; "
                         f"expected a horizon of at most {limit}, got {horizon}")
    env_kwargs = copy.deepcopy(spec.env_kwargs)  # the records' own: editing one spares the domain
    recipe_key = {"domain": spec.name, "env": env_id, "env_kwargs": env_kwargs,
                  "n": n, "horizon": horizon, "seed": seed, "actions": store_actions,
                  "recipe_version": RECIPE_VERSION, "versions": versions}
    digest = recipe_digest(recipe_key)
    path = cache_dir() / f"{spec.name}-{digest}.npz"
    with _building(path if cache else None, progress) as work:
        if cache and path.is_file():  # built before, or by the build this one waited for
            try:
                return TrajectorySet.load(path)
            except ValueError as error:  # a damaged entry would fail every later build too
                raise ValueError(f"cache: {error.args[0].removeprefix('path: ')}; delete it "
                                 f"to build the pool again, or build with --no-cache "
                                 f"(cache=False)") from None
        seeds = trajectory_seeds(seed, n)
        items = [(s, *spec.sample_policy(np.random.default_rng([s, 2]))) for s in seeds]
        recipe = _Recipe(env_id, env_kwargs, horizon, spec.features, spec.policies, spec.probe,
                         actions=store_actions)
        results = _build_shards(recipe, items, work, workers, backend, ray_address, progress,
                                spec.name)
        raw = _check_raw(results, spec.feature_names)
        features, mean, scale = standardise(raw)
        pool_info = {"mean": mean.tolist(), "scale": scale.tolist(),
                     "command": rebuild_command(spec.name, n, horizon, seed, store_actions),
                     "recipe_version": RECIPE_VERSION, "versions": versions}
        records = []
        for (s, name, params), result in zip(items, results, strict=True):
            record = {"domain": spec.name, "env": env_id, "env_kwargs": env_kwargs,
                      "seed": s, "horizon": horizon, "policy": {"name": name, "params": params},
                      "steps": result.steps, "raw_features": result.raw.tolist(),
                      "pool": pool_info}
            if store_actions:
                record["actions"] = result.actions
            records.append(record)
        pool = TrajectorySet(features, records, spec.feature_names)
        if cache:
            try:
                pool.save(path)
            except OSError as error:
                raise _unwritable(path, error) from None
    return pool


def _unwritable(path: Path, error: OSError) -> ValueError:
    """The error of a cache file the disk refuses (a full disk): it is as it was, and every
    finished shard is kept."""
    return ValueError(f"cache: cannot write {str(path)!r} ({error.strerror}); the finished "
                      "shards are kept: once it can be written, run the same command again "
                      "to go on")


@contextlib.contextmanager
def _building(path: Path | None, progress: bool) -> Iterator[Path | None]:
    """The build of the cache entry ``path``, held alone: an exclusive lock on
    ``<entry>.lock`` (a second build of the same pool waits for it), and its work folder
    ``<entry>.work`` (created if absent); both are removed once the entry exists. None: no
    cache, no folder."""
    if path is None:
        yield None
        return
    work, lock = path.with_suffix(".work"), path.with_suffix(".lock")
    try:
        work.mkdir(parents=True, exist_ok=True)
        handle = lock.open("a")
    except OSError as error:
        raise ValueError(f"cache: cannot create the work folder {str(work)!r} "
                         f"({error.strerror}); set PREFGYM_CACHE_DIR or build without the "
                         "cache") from None
    with handle:
        if not lock_file(handle):
            if progress:
                print(f"prefgym: waiting for another build of this pool ({path.name})",
                      file=sys.stderr, flush=True)
            lock_file(handle, wait=True)
        try:
            yield work
        finally:
            if path.is_file():  # done (or done before: a kill after the save left it)
                shutil.rmtree(work, ignore_errors=True)
                # the lock has done its work: whoever opens it next finds the entry
                lock.unlink(missing_ok=True)
