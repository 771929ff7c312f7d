"""Clips for people: rendered ahead on one background thread, shared between sessions, and
shown at the terminal as they arrive (never a silent wait)."""

from __future__ import annotations

import importlib
import threading
import time

import numpy as np
import pytest
from PIL import Image

from prefgym.human.clips import ClipStore, clip_cache_dir
from prefgym.human.session import Session, SessionConfig
from prefgym.human.user import HumanUser
from prefgym.human.web import SessionApp
from prefgym.queries import Preference, Query
from prefgym.sources import build_pool

replay_module = importlib.import_module("prefgym.sources.replay")


@pytest.fixture
def pool(tmp_path, monkeypatch):
    """Three 10-step MountainCar trajectories; clips cached under ``tmp_path``."""
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(tmp_path / "cache"))
    return build_pool("mountaincar", n=3, horizon=10, progress=False, cache=False)


def wait_until(condition, seconds=60.0):
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError("gave up waiting")
        time.sleep(0.01)


def test_prefetched_clips_render_in_the_background_and_are_shared(pool, tmp_path, monkeypatch):
    store = ClipStore(pool, tmp_path / "a")
    store.prefetch([0, 1])
    wait_until(lambda: store.ready(0) and store.ready(1))  # nobody asked for a path
    clip = store.path(1)
    assert clip.parent == tmp_path / "a" and clip.name.startswith("1-")
    with Image.open(clip) as gif:  # 11 frames, every 2nd; 600×400 averaged to 300×200
        assert (gif.n_frames, gif.size, gif.info["duration"]) == (6, (300, 200), 140)
    assert len(list(clip_cache_dir().glob("*.gif"))) == 2

    def no_rendering(*args, **kwargs):
        raise AssertionError("rendered again")
    monkeypatch.setattr(replay_module, "render_frames", no_rendering)
    other = ClipStore(pool, tmp_path / "b")  # another session on the same pool
    assert other.path(1) == tmp_path / "b" / clip.name
    assert other.path(1).read_bytes() == clip.read_bytes()
    assert ClipStore(pool, tmp_path / "c", stride=5).path(1) is None  # another look: rendered
    assert len(list(clip_cache_dir().glob("*.gif"))) == 2


def test_a_folder_left_by_another_pool_does_not_show_its_clips(pool, tmp_path):
    from prefgym.trajectories import TrajectorySet

    first = ClipStore(pool, tmp_path / "s.clips", cache=False)
    clips = [first.path(0), first.path(1)]
    # another pool in the same folder (a session file deleted, a new one started there):
    # its trajectory 0 is the first pool's trajectory 1
    other = TrajectorySet(pool.features[[1, 0, 2]], [pool.metadata[i] for i in (1, 0, 2)])
    shown = ClipStore(other, tmp_path / "s.clips", cache=False).path(0)
    assert shown != clips[0] and shown.read_bytes() == clips[1].read_bytes()


def test_without_a_writable_cache_clips_go_to_the_folder_alone(pool, tmp_path, monkeypatch):
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("")
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(blocked))
    clip = ClipStore(pool, tmp_path / "clips").path(0)
    assert clip.parent == tmp_path / "clips" and clip.name.startswith("0-")
    assert clip.read_bytes()[:6] == b"GIF89a"


def test_a_copy_cut_short_never_stands_as_the_clip(pool, tmp_path, monkeypatch):
    # the half-copied GIF kept the clip's name: the resumed session showed it as the clip
    import errno
    import os
    import shutil

    whole = ClipStore(pool, tmp_path / "a").path(0)  # in the cache now
    real_copy = shutil.copyfile

    def no_links(source, target):  # the session's folder is on another file system
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    def copy_until_the_disk_is_full(source, target):
        with open(target, "wb") as out:
            out.write(whole.read_bytes()[:100])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "link", no_links)
    monkeypatch.setattr(shutil, "copyfile", copy_until_the_disk_is_full)
    assert ClipStore(pool, tmp_path / "b").path(0) is None  # features shown instead
    assert not list((tmp_path / "b").iterdir())
    monkeypatch.setattr(shutil, "copyfile", real_copy)
    assert ClipStore(pool, tmp_path / "b").path(0).read_bytes() == whole.read_bytes()


def test_a_clip_asked_for_jumps_the_queue(pool, tmp_path, monkeypatch):
    real = replay_module.render_frames
    seeds = [record["seed"] for record in pool.metadata]
    order, started, go = [], threading.Event(), threading.Event()

    def held(record, *args):
        order.append(seeds.index(record["seed"]))
        started.set()
        go.wait(30)
        return real(record, *args)
    monkeypatch.setattr(replay_module, "render_frames", held)
    store = ClipStore(pool, tmp_path / "clips", cache=False)
    store.prefetch([0, 1, 2])
    started.wait(30)  # clip 0 is being rendered; 1 and 2 wait in that order
    paths = []
    asking = threading.Thread(target=lambda: paths.append(store.path(2)))
    asking.start()
    time.sleep(0.5)  # path(2) has moved its clip to the front and waits
    go.set()
    asking.join(60)
    assert [path.parent for path in paths] == [tmp_path / "clips"] and order[:2] == [0, 2]
    assert paths[0].name.startswith("2-")
    wait_until(lambda: store.ready(1))
    assert order == [0, 2, 1]


class Chunks:
    """An output stream that keeps every write apart."""

    def __init__(self):
        self.chunks = []

    def write(self, text):
        self.chunks.append(text)

    def flush(self):
        pass


def test_the_terminal_shows_the_table_at_once_then_each_clip_as_it_is_ready(pool, tmp_path):
    store = ClipStore(pool, tmp_path / "clips")
    out = Chunks()
    person = HumanUser(pool.feature_names, store, output=out)
    shown = Query.from_pool(Preference(2), [2, 0], pool)
    person.show(shown)
    first, progress, *clips = out.chunks
    assert first.startswith("Which is better?\n") and pool.feature_names[0] in first
    assert "clip" not in first  # written before any clip was waited for
    assert progress == "Rendering 2 clips…\n"
    assert clips == [f"clip 1: {store.path(2)}\n", f"clip 2: {store.path(0)}\n"]
    assert store.path(2).parent == tmp_path / "clips" and store.path(2).name.startswith("2-")
    out.chunks.clear()
    person.show(shown)  # rendered already: nothing to wait for, no progress line
    assert len(out.chunks) == 3 and out.chunks[1].startswith("clip 1: ")


def test_a_clip_that_fails_costs_only_its_own_trajectory(pool, tmp_path, caplog):
    # one failed render turned clips off for the rest of the session: every later question
    # went without its video
    from prefgym.trajectories import TrajectorySet

    records = [dict(record) for record in pool.metadata]
    records[1]["raw_features"] = [0.0, 0.0, 0.0]  # its replay does not reproduce it
    broken = TrajectorySet(pool.features, records)
    store = ClipStore(broken, tmp_path / "clips", cache=False)
    out = Chunks()
    person = HumanUser(pool.feature_names, store, output=out)
    with caplog.at_level("WARNING", logger="prefgym.human.clips"):
        person.show(Query.from_pool(Preference(2), [1, 2], broken))
        assert out.chunks[-1] == f"clip 2: {store.path(2)}\n"  # the other one is shown
        assert "clip 1" not in "".join(out.chunks)
        assert store.path(1) is None  # asked again: no second render, no second warning
    [warning] = [record.getMessage() for record in caplog.records]
    assert warning.startswith("no clip of trajectory 1 (ValueError: record: the replayed raw "
                              "features differ from its raw_features")
    assert warning.endswith("); showing its features only")
    assert store.available and store.ready(1)
    assert store.path(0).read_bytes()[:6] == b"GIF89a"  # and the later ones still render


def test_clips_turn_off_with_one_warning_when_the_first_ones_all_fail(pool, tmp_path, caplog):
    # a missing simulator fails every clip: not a warning per trajectory for the whole study
    from prefgym.human.clips import FAILURES_BEFORE_NO_CLIPS
    from prefgym.trajectories import TrajectorySet

    records = [dict(record, raw_features=[0.0, 0.0, 0.0]) for record in pool.metadata]
    doubled = TrajectorySet(np.concatenate([pool.features] * 2), records * 2)
    store = ClipStore(doubled, tmp_path / "clips", cache=False)
    with caplog.at_level("WARNING", logger="prefgym.human.clips"):
        assert [store.path(index) for index in range(len(doubled))] == [None] * len(doubled)
    warnings = [record.getMessage() for record in caplog.records]
    assert FAILURES_BEFORE_NO_CLIPS == 3 and len(warnings) == 3 and not store.available
    assert [w.startswith("no clip of trajectory") for w in warnings] == [True, True, False]
    assert warnings[2].startswith("no clips for this pool: the first 3 all failed (the last, "
                                  "of trajectory 2: ValueError: record: the replayed raw")


def test_a_failed_clip_asked_again_is_not_taken_for_one_that_rendered(pool, tmp_path, caplog):
    # asking again for a failed clip (the next question shows it again, the page reloads)
    # answered None without an error, which counted as a clip rendered: clips stayed on,
    # with a warning for every trajectory of the study
    from prefgym.trajectories import TrajectorySet

    records = [dict(record, raw_features=[0.0, 0.0, 0.0]) for record in pool.metadata]
    store = ClipStore(TrajectorySet(pool.features, records), tmp_path / "clips", cache=False)
    with caplog.at_level("WARNING", logger="prefgym.human.clips"):
        assert [store.path(index) for index in (0, 1, 0, 2)] == [None] * 4
    warnings = [record.getMessage() for record in caplog.records]
    assert len(warnings) == 3 and not store.available
    assert warnings[2].startswith("no clips for this pool: the first 3 all failed (the last, "
                                  "of trajectory 2: ")


def test_failures_after_a_clip_rendered_are_those_trajectories_alone(pool, tmp_path, caplog):
    from prefgym.trajectories import TrajectorySet

    records = [dict(record) for record in pool.metadata]
    records = records + [dict(record, raw_features=[0.0, 0.0, 0.0]) for record in records]
    doubled = TrajectorySet(np.concatenate([pool.features] * 2), records)
    store = ClipStore(doubled, tmp_path / "clips", cache=False)
    assert store.path(0).read_bytes()[:6] == b"GIF89a"
    with caplog.at_level("WARNING", logger="prefgym.human.clips"):
        assert [store.path(index) for index in (3, 4, 5)] == [None] * 3
    assert len(caplog.records) == 3 and store.available
    assert store.path(1).read_bytes()[:6] == b"GIF89a"


def test_the_web_app_queues_each_waiting_querys_clips(tmp_path, monkeypatch):
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(tmp_path / "cache"))
    session = Session.create(tmp_path / "s.jsonl", SessionConfig(
        env="prefgym/MountainCar-v0", budget=3, seed=1, candidates=200))
    store = ClipStore(session.pool, tmp_path / "clips")
    app = SessionApp(session, store)
    for number in (1, 2):
        slate = session.pending.query.slate
        wait_until(lambda slate=slate: all(store.ready(i) for i in slate))  # no request made
        assert app.clip(slate[0])[:6] == b"GIF89a"
        app.answer({"number": number, "answer": 0})
    wait_until(lambda: all(store.ready(i) for i in session.pending.query.slate))
    session.close()


def test_the_web_page_loses_only_the_clip_that_fails(tmp_path, monkeypatch, caplog):
    # after one failed clip the page offered no clip for any later question
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(tmp_path / "cache"))
    with Session.create(tmp_path / "s.jsonl", SessionConfig(
            env="prefgym/MountainCar-v0", budget=3, seed=1, candidates=200)) as session:
        bad, good = session.pending.query.slate
        session.pool.metadata[bad]["raw_features"] = [0.0, 0.0, 0.0]  # replays differently
        app = SessionApp(session, ClipStore(session.pool, tmp_path / "clips"))
        with caplog.at_level("WARNING", logger="prefgym.human.clips"):
            assert app.clip(bad) is None  # a 404: the page shows its feature table
        assert app.clip(good)[:6] == b"GIF89a"
        app.answer({"number": 1, "answer": 0})
        later = [index for index in session.pending.query.slate if index != bad]
        assert [option["clip"] for option in app.state()["options"]
                if option["clip"] != f"clip/{bad}.gif"] == [f"clip/{i}.gif" for i in later]
        assert app.clip(later[0])[:6] == b"GIF89a"
    [warning] = [record.getMessage() for record in caplog.records]
    assert warning.startswith(f"no clip of trajectory {bad} (ValueError: record: ")


def test_a_refused_serve_renders_no_clips_into_the_sessions_folder(tmp_path, monkeypatch):
    # the waiting query's clips were queued before the address was bound: a port in use
    # left a "<session>.clips" folder behind
    import socket

    from prefgym import cli

    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(tmp_path / "cache"))
    queued, real_prefetch = [], ClipStore.prefetch
    monkeypatch.setattr(ClipStore, "prefetch", lambda self, indices: queued.append(indices))
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = str(taken.getsockname()[1])
        assert cli.main(["serve", "--env", "prefgym/MountainCar-v0", "--budget", "2",
                         "--seed", "1", "--num-candidates", "50", "--port", port,
                         "--session", str(tmp_path / "s.jsonl")]) == 2
    assert not queued and not list(tmp_path.iterdir())
    monkeypatch.setattr(ClipStore, "prefetch", real_prefetch)
    with Session.create(tmp_path / "s.jsonl", SessionConfig(
            env="prefgym/MountainCar-v0", budget=2, seed=1, candidates=50)) as session:
        app = SessionApp(session)
        store = ClipStore(session.pool, tmp_path / "clips")
        app.use_clips(store)  # as serve does once it runs: the waiting query's are queued
        wait_until(lambda: all(store.ready(i) for i in session.pending.query.slate))
        assert app.state()["options"][0]["clip"] == f"clip/{session.pending.query.slate[0]}.gif"
    with pytest.raises(TypeError, match="clips: expected"):
        app.use_clips("clips")


def test_the_web_app_names_clips_that_are_not_a_clip_store(tmp_path):
    # the docstring's ClipStore was checked by use_clips only: SessionApp(session, "clips")
    # was "'str' object has no attribute 'prefetch'"
    with Session.create(tmp_path / "s.jsonl", SessionConfig(budget=2, seed=1)) as session:
        with pytest.raises(TypeError, match="^clips: expected a prefgym.human.ClipStore or "
                                            "None, got str$"):
            SessionApp(session, "clips")
        assert SessionApp(session, None).clips is None


@pytest.mark.parametrize("directory", [None, 3, ["clips"]])
def test_a_directory_that_is_not_a_path_is_named(pool, directory):
    with pytest.raises(TypeError, match="^directory: "):
        ClipStore(pool, directory)


@pytest.mark.parametrize("index", [None, "0", 2.5, [0], -1, True])
def test_an_index_that_is_not_a_trajectory_is_named(pool, tmp_path, index):
    store = ClipStore(pool, tmp_path / "clips", cache=False)
    for ask in (store.ready, store.path):
        with pytest.raises(ValueError, match="^index: expected 0"):
            ask(index)
    assert not (tmp_path / "clips").exists()
