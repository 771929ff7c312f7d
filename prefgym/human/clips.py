"""Clips of pool trajectories for people to watch: rendered ahead in the background, cached.

A pool built by :mod:`prefgym.sources` stores in ``pool.metadata[i]`` how to replay
trajectory ``i``. :class:`ClipStore` turns it into a looping GIF with
:func:`prefgym.sources.replay.render_frames` — every ``stride``-th frame at about size×size
pixels — on one background thread per process, which keeps its renderers (GL contexts,
pygame surfaces) from clip to clip. :meth:`ClipStore.prefetch` queues clips as soon as a query
is chosen; :meth:`ClipStore.path` moves a clip to the front of the queue and waits for it.
A clip is cached under ``<cache_dir()>/clips/`` by a hash of its record and its look, so every
session on the same pool reuses it, and linked into the store's folder. A pool without
replay records (such as the synthetic one) has no clips, and a trajectory whose clip cannot be
rendered (its replay fails, the simulator or renderer is missing) has none either — a warning
names it once, the other trajectories' clips still render; callers then show the feature table.
When the first :data:`FAILURES_BEFORE_NO_CLIPS` clips all fail (a missing simulator, another
version of it), no clip can be expected: clips are turned off for the store, with one warning.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import threading
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from functools import partial
from pathlib import Path
from typing import Any

from prefgym._files import replaced_atomically
from prefgym._validation import as_path, boolean, is_integer, positive_int
from prefgym.trajectories import TrajectorySet

_log = logging.getLogger(__name__)

# Part of every cached clip's key: change it when the drawing (prefgym.sources.replay) changes.
_LOOK = "flat-2"  # 2: every clip ends on its last frame


def has_replay_records(pool: TrajectorySet) -> bool:
    """Whether every trajectory of ``pool`` carries a replay record (env id, seed, horizon)."""
    return all({"env", "seed", "horizon"} <= set(record) for record in pool.metadata)


def clip_cache_dir() -> Path:
    """Where clips are cached for every session: ``<cache_dir()>/clips`` (beside the built
    pools, :func:`prefgym.sources.cache_dir`; ``$PREFGYM_CACHE_DIR`` moves both)."""
    from prefgym.sources.build import cache_dir

    return cache_dir() / "clips"


class _RenderThread:
    """The one thread that renders clips, started on first use: GL contexts belong to the
    thread that made them, and this one keeps them. Urgent jobs go to the front."""

    def __init__(self) -> None:
        self._queue: deque[tuple[Future, Callable[[], Any]]] = deque()
        self._wake = threading.Condition()
        self._thread: threading.Thread | None = None

    def submit(self, work: Callable[[], Any], urgent: bool) -> Future:
        future: Future = Future()
        with self._wake:
            (self._queue.appendleft if urgent else self._queue.append)((future, work))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="prefgym-clips",
                                                daemon=True)
                self._thread.start()
            self._wake.notify()
        return future

    def hurry(self, future: Future) -> None:
        """Move ``future``'s job to the front if it is still waiting."""
        with self._wake:
            for job in self._queue:
                if job[0] is future:
                    self._queue.remove(job)
                    self._queue.appendleft(job)
                    return

    def _run(self) -> None:
        while True:
            with self._wake:
                while not self._queue:
                    self._wake.wait()
                future, work = self._queue.popleft()
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(work())
                except BaseException as error:  # handed to whoever waits for the clip
                    future.set_exception(error)


_RENDERER = _RenderThread()


FAILURES_BEFORE_NO_CLIPS = 3
"""Failed clips, before any has rendered, after which a store renders no more."""


def _done(result: Any) -> Future:
    """A future that already holds ``result``."""
    future: Future = Future()
    future.set_result(result)
    return future


def _record_key(value: Any) -> Any:
    return value.tolist() if hasattr(value, "tolist") else str(value)


class ClipStore:
    """GIF clips of a pool's trajectories, rendered ahead in the background (thread-safe).

    Parameters
    ----------
    pool : TrajectorySet
    directory : str or Path
        The store's folder; ``<directory>/<index>.gif`` once rendered.
    fps : int
        Playback speed of the full clip (``fps // stride`` frames a second are shown).
    stride : int
        Draw every ``stride``-th frame (smaller, faster, same duration).
    size : int or None
        At most about size×size pixels (MuJoCo draws at size×size); None: the env's size.
    cache : bool
        Share rendered clips between sessions under :func:`clip_cache_dir`.
    """

    def __init__(self, pool: TrajectorySet, directory: str | Path, fps: int = 15,
                 stride: int = 2, size: int | None = 320, cache: bool = True) -> None:
        if not isinstance(pool, TrajectorySet):
            raise TypeError("pool: expected a TrajectorySet")
        self.pool = pool
        self.directory = as_path(directory, "directory")
        self.fps = positive_int(fps, "fps")
        self.stride = positive_int(stride, "stride")
        self.size = None if size is None else positive_int(size, "size", minimum=16)
        self.cache = boolean(cache, "cache")
        self.available = has_replay_records(pool)
        self._clips: dict[int, Future] = {}
        self._lock = threading.Lock()
        self._failed = 0  # clips that failed before any rendered (None once one has)

    def prefetch(self, indices: Iterable[int]) -> None:
        """Queue the clips of ``indices`` (in order) for rendering in the background."""
        for index in indices:
            self._clip(int(index), urgent=False)

    def ready(self, index: int) -> bool:
        """Whether :meth:`path` would answer ``index`` at once (rendered, or no clip)."""
        return not self.available or self._clip(index, urgent=False).done()

    def path(self, index: int) -> Path | None:
        """The clip of trajectory ``index``, rendered first if needed (ahead of the queue);
        None when there is none: no replay records, or its rendering failed (a warning names
        the trajectory and the error, once; the other trajectories' clips still render)."""
        future = self._clip(index, urgent=True)
        if not self.available:
            return None
        try:
            clip = future.result()
        except Exception as error:  # its replay fails, a missing renderer: its features only
            with self._lock:
                first = self._clips.get(index) is future
                if first:  # asked again: None at once, no second warning
                    self._clips[index] = _done(None)
                    if self._failed is not None:
                        self._failed += 1
                none_yet = first and self._failed == FAILURES_BEFORE_NO_CLIPS
                if none_yet:
                    self.available = False
            if none_yet:
                _log.warning("no clips for this pool: the first %d all failed (the last, of "
                             "trajectory %d: %s: %s); showing features only",
                             FAILURES_BEFORE_NO_CLIPS, index, type(error).__name__, error)
            elif first:
                _log.warning("no clip of trajectory %d (%s: %s); showing its features only",
                             index, type(error).__name__, error)
            return None
        if clip is not None:  # None: a failed clip asked again, not one that rendered
            with self._lock:
                self._failed = None  # one rendered: later failures are those trajectories'
        return clip

    def _clip(self, index: int, urgent: bool) -> Future:
        if not is_integer(index) or not 0 <= index < len(self.pool):  # None: "'<=' not supported"
            raise ValueError(f"index: expected 0..{len(self.pool) - 1}, got {index}")
        with self._lock:
            future = self._clips.get(index)
            if future is None:
                key = self._key(index)
                # named by its record too: a folder left by another pool's session holds
                # other clips under the same index
                target = self.directory / f"{index}-{key[:16]}.gif"
                if target.exists() or not self.available:
                    future = _done(target)
                else:
                    source = clip_cache_dir() / f"{key}.gif" if self.cache else target
                    future = _RENDERER.submit(partial(self._render, index, source, target),
                                              urgent)
                self._clips[index] = future
            elif urgent:
                _RENDERER.hurry(future)
            return future

    def _key(self, index: int) -> str:
        """Trajectory ``index``'s clip key: a hash of its replay record and the look."""
        record = json.dumps(self.pool.metadata[index], sort_keys=True, default=_record_key)
        look = f"{_LOOK}|fps={self.fps}|stride={self.stride}|size={self.size}|{record}"
        return hashlib.sha256(look.encode()).hexdigest()[:32]

    def _render(self, index: int, source: Path, target: Path) -> Path:
        """Trajectory ``index``'s clip at ``target``: rendered to ``source`` (the shared cache,
        or ``target`` itself) unless it is there, then linked."""
        from prefgym.sources.replay import render_frames, save_clip

        self.directory.mkdir(parents=True, exist_ok=True)
        fps = max(1, self.fps // self.stride)
        if not source.exists():
            frames = render_frames(self.pool.metadata[index], self.stride, self.size)
            try:
                source.parent.mkdir(parents=True, exist_ok=True)
                save_clip(frames, source, fps=fps)
            except OSError:  # no writable cache: this store's folder only
                if source == target:
                    raise
                source = save_clip(frames, target, fps=fps)
        if source != target:
            try:
                os.link(source, target)
            except FileExistsError:
                pass
            except OSError:  # another file system, or no hard links there
                with replaced_atomically(target) as temporary:  # a copy cut short is no clip
                    shutil.copyfile(source, temporary)
        return target

    def __repr__(self) -> str:
        return f"ClipStore({str(self.directory)!r}, available={self.available})"


def as_clip_store(clips: Any) -> ClipStore | None:
    """``clips`` if it is a :class:`ClipStore` or None, else a TypeError naming it."""
    if clips is not None and not isinstance(clips, ClipStore):
        raise TypeError(f"clips: expected a prefgym.human.ClipStore or None, got "
                        f"{type(clips).__name__}")
    return clips
