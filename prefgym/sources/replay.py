"""Replaying a trajectory from its record, and rendering it to a GIF or MP4 clip.

A record (``pool.metadata[i]``) holds the env id and kwargs, the reset seed, the horizon and
either the recorded actions or the built-in behaviour policy that generated them (re-run
with the same seed, it regenerates them exactly). A built-in domain's record also holds its
``raw_features`` and the library versions it was built with: a replay that does not reproduce
them bit for bit is an error that says which version to install (or that the pool must be
rebuilt), never a clip of a different trajectory.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from prefgym.sources.build import RECIPE_VERSION
from prefgym.sources.rollout import FeatureFn, Probe, Rollout, make_env, run_episode
from prefgym.sources.versions import needs, version_changes
from prefgym.trajectories import TrajectorySet

_CLIP_SUFFIXES = (".gif", ".mp4")


def _headless() -> None:
    """Render without a display: EGL for MuJoCo, pygame-ce's ``offscreen`` SDL driver (never a
    window; with the ``dummy`` driver highway-env renders black frames)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")


def _check_record(record: Any) -> Mapping[str, Any]:
    if not isinstance(record, Mapping):
        raise TypeError(f"record: expected a dict (pool.metadata[i]), got {type(record).__name__}")
    missing = {"env", "seed", "horizon"} - set(record)
    if missing:
        raise ValueError(f"record: not a replay record (missing {sorted(missing)})")
    if "actions" not in record and "domain" not in record:
        raise ValueError("record: has neither recorded actions nor a built-in behaviour policy")
    return record


def _pool_info(record: Mapping[str, Any]) -> Mapping[str, Any]:
    pool = record.get("pool")
    return pool if isinstance(pool, Mapping) else {}


def _version_changes(record: Mapping[str, Any]) -> list[tuple[str, str, str | None]]:
    return version_changes(_pool_info(record).get("versions", {}))


def _check_reproduced(record: Mapping[str, Any], raw: np.ndarray) -> None:
    """Raise unless ``raw`` (d,) is bit for bit the record's ``raw_features``, saying why."""
    expected = np.asarray(record["raw_features"], dtype=np.float64)
    if np.array_equal(raw, expected):
        return
    gap = (f"largest difference {np.max(np.abs(raw - expected)):.3g}"
           if raw.shape == expected.shape else f"{raw.size} values, not {expected.size}")
    what = f"record: the replayed raw features differ from its raw_features ({gap})"
    pool = _pool_info(record)
    rebuild = f"rebuild the pool: {pool.get('command', 'prefgym build-pool ' + record['domain'])}"
    if pool.get("recipe_version", RECIPE_VERSION) != RECIPE_VERSION:
        raise ValueError(f"{what}; it was built by feature recipe {pool.get('recipe_version')} "
                         f"and this prefgym computes recipe {RECIPE_VERSION}; {rebuild}")
    changes = _version_changes(record)
    if changes:
        raise ValueError(f"{what}; {needs(changes)}")
    if "versions" not in pool:
        raise ValueError(f"{what}; it does not record the library versions it was built with; "
                         f"{rebuild}")
    listed = ", ".join(f"{p} {v}" for p, v in pool["versions"].items())
    raise ValueError(f"{what} under the library versions it was built with ({listed}): the "
                     "record was altered or this simulator is not deterministic here")


def _replay(record: Mapping[str, Any], features: FeatureFn | None, probe: Probe | None,
            render_mode: str | None = None, frames: list | None = None
            ) -> tuple[Rollout, np.ndarray | None]:
    policy = None
    check = False
    if "domain" in record:
        from prefgym.sources.domains import get_domain

        domain = get_domain(record["domain"])
        check = features is None and "raw_features" in record
        features = features or domain.features
        probe = probe or domain.probe
        if "actions" not in record:
            spec = record["policy"]
            policy = domain.policies[spec["name"]](**spec["params"])
    try:
        env = make_env(record["env"], record.get("env_kwargs"), render_mode)
    except ValueError as error:
        changes = _version_changes(record)
        raise ValueError(f"{str(error).rstrip('.')}; {needs(changes)}" if changes
                         else str(error)) from error
    try:
        on_step = (lambda e: frames.append(np.array(e.render()))) if frames is not None else None
        rollout = run_episode(env, int(record["horizon"]), int(record["seed"]), policy, probe,
                              record.get("actions"), on_step)
    finally:
        env.close()
    raw = None if features is None else np.asarray(features(rollout), dtype=np.float64)
    if check:
        _check_reproduced(record, raw)
    return rollout, raw


def replay(record: Mapping[str, Any], features: FeatureFn | None = None,
           probe: Probe | None = None) -> tuple[Rollout, np.ndarray | None]:
    """Re-run one trajectory from its record.

    Parameters
    ----------
    record : dict
        ``pool.metadata[i]`` of a pool from :func:`~prefgym.sources.build_pool` or
        :func:`~prefgym.sources.rollout_pool`.
    features, probe : callable, optional
        The feature function (and probe) to apply; a built-in domain's by default, and then
        the replayed raw features must equal ``record["raw_features"]`` bit for bit.

    Returns
    -------
    rollout : Rollout
    raw_features : ndarray of shape (d,), or None without a feature function
        Unstandardised, comparable with ``record["raw_features"]``; a built-in pool's
        standardised row is ``(raw − record["pool"]["mean"]) / record["pool"]["scale"]``.

    Raises
    ------
    ValueError
        When the env cannot be made, or a built-in domain's replay does not reproduce the
        record: naming the recorded and installed versions of the packages that differ and
        the ``pip install`` that restores them (or the rebuild command when no version
        explains it).
    """
    return _replay(_check_record(record), features, probe)


def render_frames(record: Mapping[str, Any]) -> list[np.ndarray]:
    """The ``rgb_array`` frames (H×W×3 uint8) of a replayed trajectory, reset frame first
    (a built-in domain's trajectory must reproduce its record, as in :func:`replay`)."""
    record = _check_record(record)
    if "raw_features" in record:
        replay(record)  # a version mismatch fails in a fraction of the time rendering takes
    _headless()
    frames: list[np.ndarray] = []
    _replay(record, None, None, "rgb_array", frames)
    return [f.astype(np.uint8) for f in frames if f.ndim == 3]


def save_clip(frames: list[np.ndarray], path: str | Path, fps: int = 15) -> Path:
    """Write frames to ``path`` (``.gif`` or ``.mp4``, chosen by the suffix) with imageio."""
    path = Path(path)
    if path.suffix.lower() not in _CLIP_SUFFIXES:
        raise ValueError(f"path: expected a .gif or .mp4 file name, got {str(path)!r}")
    if not frames:
        raise ValueError("frames: nothing to write (the env rendered no frames)")
    import imageio.v2 as imageio

    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
    return path


def render_clip(record: Mapping[str, Any], path: str | Path, fps: int = 15) -> tuple[Path, int]:
    """Replay a trajectory and save it as a clip; returns the path and the frame count."""
    path = Path(path)
    if path.suffix.lower() not in _CLIP_SUFFIXES:
        raise ValueError(f"output: expected a .gif or .mp4 file name, got {str(path)!r}")
    frames = render_frames(record)
    return save_clip(frames, path, fps), len(frames)


def resolve_pool(name: str) -> TrajectorySet:
    """A pool from a bundled pool name (``driver``), an env id (``prefgym/Driver-v0``) or a
    ``.npz`` path."""
    from prefgym.sources.pools import BUNDLED_POOLS, load_pool

    if name.endswith(".npz"):
        return TrajectorySet.load(name)
    stem = name.removeprefix("prefgym/").rsplit("-v", 1)[0]
    if name.startswith("prefgym/") and stem in BUNDLED_POOLS:
        return load_pool(BUNDLED_POOLS[stem])
    if name in BUNDLED_POOLS.values():
        return load_pool(name)
    ids = [f"prefgym/{s}-v0" for s in BUNDLED_POOLS]
    raise ValueError(f"pool: {name!r} is not a .npz file, a bundled pool "
                     f"({', '.join(BUNDLED_POOLS.values())}) or an env id ({', '.join(ids)})")
