"""Replaying a trajectory from its record, and rendering it to a GIF or MP4 clip.

A record (``pool.metadata[i]``) holds the env id and kwargs, the reset seed, the horizon and
either the recorded actions or the built-in behaviour policy that generated them (re-run
with the same seed, it regenerates them exactly). A built-in domain's record also holds its
``raw_features`` and the library versions it was built with: a replay that does not reproduce
them (to :data:`REPLAY_TOLERANCE`) is an error that says which version to install (or that the
pool must be rebuilt), never a clip of a different trajectory.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from prefgym._files import unwritable
from prefgym._validation import as_path, is_integer, optional_callable, positive_int
from prefgym.sources.build import RECIPE_VERSION
from prefgym.sources.rollout import (
    FeatureFn,
    Probe,
    Rollout,
    feature_values,
    make_env,
    run_episode,
)
from prefgym.sources.versions import needs, version_changes

_CLIP_SUFFIXES = (".gif", ".mp4")

REPLAY_TOLERANCE = 1e-12
"""A replay reproduces its record when every raw feature is the recorded one, or within this
fraction of the pool's spread of that feature (``record["pool"]["scale"]``): rounding noise of
another simulator release (highway-env 1.12.2 against 1.12.1: 132 of the 1000 bundled driver
trajectories differ, by at most 4.2e-15 of the spread), never a different trajectory (a
record without its pool's spread must be reproduced bit for bit)."""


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
    for name, least in (("seed", 0), ("horizon", 1)):  # inf was an OverflowError, None int()'s
        value = record[name]
        if not is_integer(value) or value < least:
            raise ValueError(f"record: its {name} must be an integer ≥ {least}, got {value!r}")
    return record


def _pool_info(record: Mapping[str, Any]) -> Mapping[str, Any]:
    pool = record.get("pool")
    return pool if isinstance(pool, Mapping) else {}


def _version_changes(record: Mapping[str, Any]) -> list[tuple[str, str, str | None]]:
    return version_changes(_pool_info(record).get("versions", {}))


def _check_reproduced(record: Mapping[str, Any], raw: np.ndarray) -> None:
    """Raise unless ``raw`` (d,) is the record's ``raw_features`` (to
    :data:`REPLAY_TOLERANCE` of the pool's spread), saying why."""
    expected = np.asarray(record["raw_features"], dtype=np.float64)
    if np.array_equal(raw, expected):
        return
    pool = _pool_info(record)
    if raw.shape != expected.shape:
        gap = f"{raw.size} values, not {expected.size}"
    else:
        difference = np.abs(raw - expected)
        scale = np.asarray(pool.get("scale", np.zeros_like(expected)), np.float64)
        if scale.shape == expected.shape and np.all(difference <= REPLAY_TOLERANCE * scale):
            return
        gap = f"largest difference {np.max(difference):.3g}"
    what = f"record: the replayed raw features differ from its raw_features ({gap})"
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


def _make_env(record: Mapping[str, Any], render_mode: str | None) -> Any:
    try:
        return make_env(record["env"], record.get("env_kwargs"), render_mode)
    except ValueError as error:
        changes = _version_changes(record)
        raise ValueError(f"{str(error).rstrip('.')}; {needs(changes)}" if changes
                         else str(error)) from error


# Renderers (a GL context, a pygame surface) take longer to make than most clips take to draw,
# and a GL context belongs to the thread that made it: each thread keeps one rgb_array env per
# (env id, kwargs, size) and resets it for every clip. The raw-features check after each
# rendered replay makes sure a reused env still reproduces the record.
_RENDER_ENVS = threading.local()


def _render_env(record: Mapping[str, Any], size: int | None) -> Any:
    """This thread's rgb_array env for ``record``, made on first use and kept."""
    envs = _RENDER_ENVS.__dict__.setdefault("envs", {})
    key = (record["env"], json.dumps(record.get("env_kwargs") or {}, sort_keys=True), size)
    if key not in envs:
        _headless()
        env = _make_env(record, "rgb_array")
        _fast_mujoco(env, size)
        envs[key] = env
    return envs[key]


def _fast_mujoco(env: Any, size: int | None) -> None:
    """Draw a MuJoCo env without shadows, reflections or multisampling (in software GL they
    cost ~90 % of a frame: 138 → 12 ms for Swimmer at 480×480), at size×size pixels. Only
    visual fields of the model change, none the simulation reads."""
    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    if renderer is None:
        return
    model = env.unwrapped.model
    model.light_castshadow[:] = 0
    model.mat_reflectance[:] = 0
    model.vis.quality.offsamples = 0
    if size is not None:
        renderer.width = renderer.height = size
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, size)
        model.vis.global_.offheight = max(model.vis.global_.offheight, size)


def _shrink(frame: np.ndarray, size: int | None) -> np.ndarray:
    """``frame`` averaged over f×f blocks, f the smallest integer that leaves at most about
    size² pixels (unchanged without a size or when it is small enough)."""
    frame = np.asarray(frame, dtype=np.uint8)
    factor = 1 if size is None else int(np.ceil(np.sqrt(frame.shape[0] * frame.shape[1]) / size))
    if factor <= 1:
        return frame
    from PIL import Image

    return np.asarray(Image.fromarray(frame).reduce(factor))


class _Frames:
    """``on_step`` for :func:`run_episode`: keeps the frame after every ``stride``-th call,
    and with :meth:`finish` the last one."""

    def __init__(self, stride: int, size: int | None) -> None:
        self.stride, self.size = stride, size
        self.frames: list[np.ndarray] = []
        self._calls = 0

    def __call__(self, env: Any) -> None:
        if self._calls % self.stride == 0:
            self._keep(env)
        self._calls += 1

    def finish(self, env: Any) -> None:
        """Keep the final frame (a crash, a landing) where the stride skipped it."""
        if (self._calls - 1) % self.stride:
            self._keep(env)

    def _keep(self, env: Any) -> None:
        try:
            frame = env.render()
        except gym.error.DependencyNotInstalled as error:
            raise ValueError(f"record: rendering {env.spec.id if env.spec else 'it'} "
                             f"needs a package that is not installed: {error}") from error
        if frame is not None and np.ndim(frame) == 3:
            self.frames.append(_shrink(frame, self.size))


def _replay(record: Mapping[str, Any], features: FeatureFn | None, probe: Probe | None,
            frames: _Frames | None = None) -> tuple[Rollout, np.ndarray | None]:
    policy = None
    check = False
    if "domain" in record:
        from prefgym.sources.domains import get_domain

        domain = get_domain(record["domain"])
        check = features is None and "raw_features" in record
        features = features or domain.features
        probe = probe or domain.probe
        if "actions" not in record:
            spec = record.get("policy")
            if (not isinstance(spec, Mapping) or spec.get("name") not in domain.policies
                    or not isinstance(spec.get("params"), Mapping)):
                raise ValueError(f"record: its behaviour policy {spec!r} is not one of "
                                 f"{record['domain']}'s ({', '.join(domain.policies)}) with "
                                 f"params")
            policy = domain.policies[spec["name"]](**spec["params"])
    env = _make_env(record, None) if frames is None else _render_env(record, frames.size)
    try:
        rollout = run_episode(env, int(record["horizon"]), int(record["seed"]), policy, probe,
                              record.get("actions"), frames)
        if frames is not None:
            frames.finish(env)
    finally:
        if frames is None:
            env.close()
    raw = None if features is None else feature_values(features, rollout)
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
        the replayed raw features must be ``record["raw_features"]`` (to
        :data:`REPLAY_TOLERANCE`).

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
    optional_callable(features, "features")  # it failed after the replay
    optional_callable(probe, "probe")
    return _replay(_check_record(record), features, probe)


def render_frames(record: Mapping[str, Any], stride: int = 1,
                  size: int | None = None) -> list[np.ndarray]:
    """The ``rgb_array`` frames (H×W×3 uint8) of a replayed trajectory, reset frame first.

    Parameters
    ----------
    record : dict
        ``pool.metadata[i]``; a built-in domain's trajectory must reproduce its record, as in
        :func:`replay` (checked after the rendered replay: a clip of a different trajectory
        is never returned).
    stride : int
        Keep the frame after every ``stride``-th step, and the last one, where the
        trajectory ends (the others are not drawn).
    size : int, optional
        At most about size×size pixels: MuJoCo draws at size×size, other frames are averaged
        over blocks. None keeps the env's own size (MuJoCo 480×480).
    """
    record = _check_record(record)
    frames = _Frames(positive_int(stride, "stride"),
                     None if size is None else positive_int(size, "size", minimum=16))
    _replay(record, None, None, frames)
    return frames.frames


def check_clip_output(record: Mapping[str, Any], path: str | Path) -> Path:
    """Raise unless ``record`` can be rendered to ``path`` here: a .gif or .mp4 name in a
    folder that exists and is writable, the record's simulator and, for .mp4, imageio-ffmpeg
    installed — every problem named at once, before any work. Returns ``path``."""
    path = as_path(path)  # Path(None): "expected str, bytes or os.PathLike object"
    record = _check_record(record)
    if path.suffix.lower() not in _CLIP_SUFFIXES:
        raise ValueError(f"path: expected a .gif or .mp4 file name, got {str(path)!r}")
    folder = path.parent
    problems = []
    if not folder.is_dir():
        problems.append(f"path: the folder {str(folder)!r} does not exist")
    elif not os.access(folder, os.W_OK):
        problems.append(f"path: the folder {str(folder)!r} is not writable")
    elif path.is_dir():
        problems.append(f"path: {str(path)!r} is a folder")
    if "domain" in record:
        from prefgym.sources.domains import get_domain

        try:
            get_domain(record["domain"])
        except ValueError as error:
            problems.append(str(error))
    if path.suffix.lower() == ".mp4":
        try:
            import imageio.v2  # noqa: F401
            import imageio_ffmpeg  # noqa: F401
        except ImportError as error:
            problems.append(f"path: an .mp4 clip needs imageio and imageio-ffmpeg ({error}); "
                            "install them with: pip install 'prefgym[render]' (a .gif needs "
                            "neither)")
    if problems:
        raise ValueError("; ".join(problems))
    return path


def _write_gif(frames: list[np.ndarray], path: Path, fps: int) -> None:
    """A looping GIF with one palette for the whole clip, taken from a few frames spread over
    it: quantising every frame on its own (what imageio does) is ~10× slower and flickers."""
    from PIL import Image

    picks = np.unique(np.linspace(0, len(frames) - 1, 8).round().astype(int))
    palette = Image.fromarray(np.concatenate([frames[i] for i in picks])).quantize(
        256, method=Image.Quantize.FASTOCTREE)
    images = [Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE)
              for frame in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=round(1000 / fps), loop=0)


def save_clip(frames: Sequence[np.ndarray], path: str | Path, fps: int = 15) -> Path:
    """Write frames to ``path`` (``.gif`` with Pillow, ``.mp4`` with imageio-ffmpeg, chosen by
    the suffix) in one step: a half-written clip never has the final name. An MP4's frames
    of odd width or height get one more column or row (a copy of the last): H.264 takes
    only even sizes."""
    path = as_path(path)
    fps = positive_int(fps, "fps")
    if path.suffix.lower() not in _CLIP_SUFFIXES:
        raise ValueError(f"path: expected a .gif or .mp4 file name, got {str(path)!r}")
    if isinstance(frames, str | bytes | Mapping) or not isinstance(frames, Sequence | np.ndarray):
        raise TypeError(f"frames: expected a list of H×W×3 uint8 images, got "
                        f"{type(frames).__name__}")
    if len(frames) == 0:
        raise ValueError("frames: nothing to write (the env rendered no frames)")
    for frame in frames:  # a list of numbers was numpy's "zero-dimensional arrays ..."
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim not in (2, 3):
            raise TypeError(f"frames: expected H×W×3 uint8 images, got "
                            f"{type(frame).__name__} {getattr(frame, 'dtype', '')}".rstrip())
    if not path.parent.is_dir():
        raise ValueError(f"path: the folder {str(path.parent)!r} does not exist")
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".clip-") as folder:
        partial = Path(folder) / path.name
        if path.suffix.lower() == ".gif":
            _write_gif(frames, partial, fps)
        else:
            import imageio.v2 as imageio

            imageio.mimsave(partial, [_even(frame) for frame in frames], fps=fps,
                            macro_block_size=1)
        if not partial.is_file() or partial.stat().st_size == 0:  # ffmpeg only complains
            raise ValueError(f"path: the encoder wrote nothing for {str(path)!r}")
        os.replace(partial, path)
    return path


def _even(frame: np.ndarray) -> np.ndarray:
    """``frame`` (H, W, 3) with its last row and column repeated to even H and W."""
    rows, columns = frame.shape[0] % 2, frame.shape[1] % 2
    if not rows and not columns:
        return frame
    return np.pad(frame, ((0, rows), (0, columns), (0, 0)), mode="edge")


def render_clip(record: Mapping[str, Any], path: str | Path, fps: int = 15, stride: int = 1,
                size: int | None = None) -> tuple[Path, int]:
    """Replay a trajectory and save it as a clip (:func:`render_frames`, :func:`save_clip`),
    after :func:`check_clip_output`; returns the path and the frame count."""
    positive_int(fps, "fps")  # before the rendering, not after it
    path = check_clip_output(record, path)
    frames = render_frames(record, stride, size)
    try:
        return save_clip(frames, path, fps), len(frames)
    except OSError as error:  # a full disk: the clip at ``path`` is as it was
        raise unwritable(path, "path", error, folder=False) from None
