"""Clips of pool trajectories for people to watch: rendered once from replay records, cached.

A pool built by :mod:`prefgym.sources` stores in ``pool.metadata[i]`` how to replay
trajectory ``i``. :class:`ClipStore` replays it with :func:`prefgym.sources.replay.render_frames`
and writes a looping GIF into a cache folder. A pool without replay records (such as the
synthetic one), or a machine without the simulator, has no clips; callers then show the
feature table alone.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from prefgym._validation import positive_int
from prefgym.trajectories import TrajectorySet

_log = logging.getLogger(__name__)


def has_replay_records(pool: TrajectorySet) -> bool:
    """Whether every trajectory of ``pool`` carries a replay record (env id, seed, horizon)."""
    return all({"env", "seed", "horizon"} <= set(record) for record in pool.metadata)


class ClipStore:
    """GIF clips of a pool's trajectories, rendered on first request (thread-safe).

    Parameters
    ----------
    pool : TrajectorySet
    directory : str or Path
        Cache folder; ``<directory>/<index>.gif`` once rendered.
    fps : int
        Playback speed of the clip.
    stride : int
        Keep every ``stride``-th frame (smaller files, same duration).
    """

    def __init__(self, pool: TrajectorySet, directory: str | Path, fps: int = 15,
                 stride: int = 2) -> None:
        if not isinstance(pool, TrajectorySet):
            raise TypeError("pool: expected a TrajectorySet")
        self.pool = pool
        self.directory = Path(directory)
        self.fps = positive_int(fps, "fps")
        self.stride = positive_int(stride, "stride")
        self.available = has_replay_records(pool)
        self._lock = threading.Lock()

    def path(self, index: int) -> Path | None:
        """The clip of trajectory ``index``, rendering it if needed; None when there is none."""
        if not 0 <= index < len(self.pool):
            raise ValueError(f"index: expected 0..{len(self.pool) - 1}, got {index}")
        if not self.available:
            return None
        target = self.directory / f"{index}.gif"
        with self._lock:
            if target.exists():
                return target
            try:
                from prefgym.sources.replay import render_frames, save_clip

                frames = render_frames(self.pool.metadata[index])[:: self.stride]
                self.directory.mkdir(parents=True, exist_ok=True)
                partial = target.with_suffix(".part.gif")
                save_clip(frames, partial, fps=max(1, self.fps // self.stride))
                partial.replace(target)  # never leave a half-written clip under the final name
            except Exception as error:  # a missing simulator or renderer: fall back to tables
                _log.warning("no clips for this pool (%s: %s); showing features only",
                             type(error).__name__, error)
                self.available = False
                return None
        return target

    def __repr__(self) -> str:
        return f"ClipStore({str(self.directory)!r}, available={self.available})"
