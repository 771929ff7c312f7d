"""Replaying a trajectory from its record, and rendering it to a GIF or MP4 clip.

A record (``pool.metadata[i]``) holds the env id and kwargs, the reset seed, the horizon and
either the recorded actions or the built-in behaviour policy that generated them (re-run
with the same seed, it regenerates them exactly).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from prefgym.sources.rollout import FeatureFn, Probe, Rollout, make_env, run_episode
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


def _replay(record: Mapping[str, Any], features: FeatureFn | None, probe: Probe | None,
            render_mode: str | None = None, frames: list | None = None
            ) -> tuple[Rollout, np.ndarray | None]:
    policy = None
    if "domain" in record:
        from prefgym.sources.domains import get_domain

        domain = get_domain(record["domain"])
        features = features or domain.features
        probe = probe or domain.probe
        if "actions" not in record:
            spec = record["policy"]
            policy = domain.policies[spec["name"]](**spec["params"])
    env = make_env(record["env"], record.get("env_kwargs"), render_mode)
    try:
        on_step = (lambda e: frames.append(np.array(e.render()))) if frames is not None else None
        rollout = run_episode(env, int(record["horizon"]), int(record["seed"]), policy, probe,
                              record.get("actions"), on_step)
    finally:
        env.close()
    raw = None if features is None else np.asarray(features(rollout), dtype=np.float64)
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
        The feature function (and probe) to apply; a built-in domain's by default.

    Returns
    -------
    rollout : Rollout
    raw_features : ndarray of shape (d,), or None without a feature function
        Unstandardised, comparable with ``record["raw_features"]``; a built-in pool's
        standardised row is ``(raw − record["pool"]["mean"]) / record["pool"]["scale"]``.
    """
    return _replay(_check_record(record), features, probe)


def render_frames(record: Mapping[str, Any]) -> list[np.ndarray]:
    """The ``rgb_array`` frames (H×W×3 uint8) of a replayed trajectory, reset frame first."""
    _headless()
    frames: list[np.ndarray] = []
    _replay(_check_record(record), None, None, "rgb_array", frames)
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
