"""Building large pools: shards, workers and backends agree, a killed build resumes to the same
pool, the shared part of the records is stored once, bad input is refused before any work."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import prefgym  # noqa: F401  (registers the envs)
from prefgym.sources import build_pool, replay
from prefgym.sources.build import _shards
from prefgym.trajectories import TrajectorySet


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(folder))
    return folder


def _same(a: TrajectorySet, b: TrajectorySet) -> None:
    np.testing.assert_array_equal(a.features, b.features)
    assert a.metadata == b.metadata
    assert a.feature_names == b.feature_names


def test_shards_depend_on_the_pool_size_only():
    assert [len(s) for s in _shards(3)] == [1, 1, 1]
    assert [len(s) for s in _shards(130)] == [3] * 43 + [1]
    big = _shards(100_000)
    assert len(big) == 400 and {len(s) for s in big} == {250}
    assert [i for s in _shards(1001) for i in s] == list(range(1001))


def test_one_or_two_workers_give_the_same_pool_and_its_records_replay(cache):
    one = build_pool("mountaincar", n=130, horizon=20, seed=3, progress=False)
    two = build_pool("mountaincar", n=130, horizon=20, seed=3, workers=2, cache=False,
                     progress=False)
    _same(one, two)
    assert [p.suffix for p in cache.iterdir()] == [".npz"]  # the pool, no work folder left
    # trajectories 4 and 5 were rolled out after others in the same env: a fresh env agrees
    for record in one.metadata[4:6]:
        np.testing.assert_array_equal(replay(record)[1], record["raw_features"])


def test_ray_backend_gives_the_same_pool_as_local(cache):
    pytest.importorskip("ray")
    local = build_pool("mountaincar", n=20, horizon=10, seed=1, progress=False, cache=False)
    remote = build_pool("mountaincar", n=20, horizon=10, seed=1, workers=2, backend="ray",
                        progress=False)
    _same(local, remote)
    assert not list(cache.glob("*.work"))  # assembled, and the work folder removed


def _build_command(output: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "prefgym", "build-pool", "mountaincar", "--size", "300",
            "--horizon", "60", "--seed", "7", "-o", str(output), *extra]


def test_a_build_killed_mid_run_resumes_to_the_uninterrupted_pool(cache, tmp_path):
    environment = {**os.environ, "PREFGYM_CACHE_DIR": str(cache)}
    output = tmp_path / "pool.npz"
    command = _build_command(output, "--workers", "2")
    child = subprocess.Popen(command, env=environment, start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while len(list(cache.glob("*.work/shard-*.npz"))) < 3:
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    os.killpg(child.pid, signal.SIGKILL)  # the command and its workers, no clean-up
    child.wait(timeout=30)
    done = len(list(cache.glob("*.work/shard-*.npz")))
    assert 3 <= done < len(_shards(300)) and not output.exists()
    assert not list(cache.glob("*.npz"))  # no pool until every shard exists

    rerun = subprocess.run(command, env=environment, capture_output=True, text=True,
                           timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert f"| {done * 5}/300 [" in rerun.stderr  # the bar starts at the shards already done
    assert not list(cache.glob("*.work"))  # the work folder is gone
    resumed = TrajectorySet.load(output)
    _same(resumed, build_pool("mountaincar", n=300, horizon=60, seed=7, progress=False,
                              cache=False))
    _same(resumed, TrajectorySet.load(next(cache.glob("mountaincar-*.npz"))))


def test_two_builds_of_one_pool_at_once_wait_for_each_other(cache, tmp_path):
    # They shared one work folder: whoever finished first deleted the other's shards.
    environment = {**os.environ, "PREFGYM_CACHE_DIR": str(cache)}
    command = [sys.executable, "-m", "prefgym", "build-pool", "mountaincar", "--size", "3000",
               "--horizon", "60", "--seed", "7", "-o"]  # ~4 s: the second starts meanwhile
    first = subprocess.Popen([*command, str(tmp_path / "a.npz")], env=environment,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(cache.glob("*.work/shard-*.npz")):
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    second = subprocess.run([*command, str(tmp_path / "b.npz")], env=environment,
                            capture_output=True, text=True, timeout=120)
    assert first.wait(timeout=120) == 0, first.stderr.read()
    assert second.returncode == 0, second.stderr
    assert "waiting for another build of this pool" in second.stderr
    _same(TrajectorySet.load(tmp_path / "a.npz"), TrajectorySet.load(tmp_path / "b.npz"))
    assert [p.suffix for p in cache.iterdir()] == [".npz"]  # no work folder, no lock left


def test_a_domain_of_ones_own_is_never_cached_and_keeps_the_domain_unchanged(cache):
    import dataclasses

    from prefgym.sources import get_domain

    spec = get_domain("mountaincar")
    built = build_pool("mountaincar", n=10, horizon=20, progress=False)
    mine = dataclasses.replace(spec, features=lambda rollout: spec.features(rollout) + 1.0)
    other = build_pool(mine, n=10, horizon=20, progress=False)  # was the cached pool
    np.testing.assert_allclose(np.array([r["raw_features"] for r in other.metadata]),
                               np.array([r["raw_features"] for r in built.metadata]) + 1.0)
    assert len(list(cache.iterdir())) == 1
    built.metadata[0]["env_kwargs"]["sneaky"] = True  # a record's kwargs are its own
    assert "sneaky" not in spec.env_kwargs


def test_the_rebuild_command_of_a_pool_with_actions_stores_them(cache):
    pool = build_pool("mountaincar", n=3, horizon=5, progress=False, store_actions=True,
                      cache=False)
    assert pool.metadata[0]["pool"]["command"].endswith("--seed 0 --store-actions")


def test_a_full_disk_is_one_line_and_the_rerun_goes_on(cache, tmp_path, disk_room, capsys):
    # an OSError traceback, at a shard and at the pool's cache entry
    from prefgym import cli

    output = tmp_path / "pool.npz"
    args = ["build-pool", "mountaincar", "--size", "12", "--horizon", "5", "--seed", "3",
            "--quiet", "-o", str(output)]
    for budget, done in ((4, 2), (20, 12)):  # 2 shards (a file and its folder each), then 10
        disk_room[0] = budget
        assert cli.main(args) == 2
        (work,) = cache.glob("mountaincar-*.work")
        refused = (work / f"shard-{done:06d}.npz" if done < 12
                   else work.with_suffix(".npz"))
        assert capsys.readouterr().err.splitlines() == [
            f"prefgym: error: cache: cannot write '{refused}' (No space left on device); the "
            "finished shards are kept: once it can be written, run the same command again "
            "to go on"]
        assert sorted(p.name for p in work.iterdir()) == [f"shard-{k:06d}.npz"
                                                          for k in range(done)]
        assert not output.exists() and not list(cache.glob("*.npz"))
    disk_room[0] = None
    assert cli.main(args) == 0
    _same(TrajectorySet.load(output),
          build_pool("mountaincar", n=12, horizon=5, seed=3, progress=False, cache=False))
    assert not list(cache.glob("*.work"))


def test_a_build_without_the_cache_writes_no_shard(cache, monkeypatch):
    # Its shards went to a temporary folder, which a SIGKILL left behind for good.
    from prefgym.sources import build

    def refuse(path, results):
        raise AssertionError(f"a shard was written to {path}")

    monkeypatch.setattr(build, "_write_shard", refuse)
    pool = build_pool("mountaincar", n=12, horizon=5, progress=False, cache=False)
    assert len(pool) == 12 and not cache.exists()


def test_a_large_pool_stores_what_its_records_share_once(tmp_path):
    shared = {"mean": [0.5, 1.5], "scale": [2.0, 3.0], "command": "prefgym build-pool x"}
    records = [{"seed": s, "env": "E-v0", "pool": shared, "raw_features": [s, 2.0 * s]}
               for s in range(1000)]
    records[3]["actions"] = [1, 2]  # a key only one record has
    pool = TrajectorySet(np.arange(2000.0).reshape(1000, 2), records)
    path = pool.save(tmp_path / "big.npz")
    with np.load(path) as data:
        own = json.loads(data["metadata"].tobytes())
        assert int(data["format_version"]) == 2
    assert own[0] == {"seed": 0, "raw_features": [0, 0.0]} and "actions" in own[3]
    loaded = TrajectorySet.load(path)
    assert loaded.metadata == records
    assert [list(r) for r in loaded.metadata] == [list(r) for r in records]  # key order kept
    assert loaded.metadata[0]["pool"] is loaded.metadata[999]["pool"]  # one object, not 1000


def test_a_file_from_a_newer_prefgym_is_refused(tmp_path):
    path = tmp_path / "new.npz"
    np.savez(path, features=np.eye(2), feature_names=np.array(["a", "b"]),
             metadata=np.array("[{}, {}]"), format_version=np.array(99))
    with pytest.raises(ValueError, match="newer prefgym"):
        TrajectorySet.load(path)


def test_a_built_pool_is_an_env_pool(cache):
    pool = build_pool("mountaincar", n=130, horizon=20, seed=3, progress=False)
    path = next(cache.glob("mountaincar-*.npz"))
    for trajectories in (pool, path, str(path)):
        env = gym.make("prefgym/MountainCar-v0", trajectories=trajectories, budget=2)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        assert len(env.unwrapped.trajectories) == 130
        env.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"n": 0}, "^n:"), ({"workers": 0}, "^workers:"), ({"backend": "spark"}, "^backend:"),
    ({"ray_address": "127.0.0.1:6379"}, "^ray_address: a Ray cluster is only used"),
    ({"horizon": -1}, "^horizon:"), ({"seed": -1}, "^seed:"), ({"domain": "nope"}, "^domain:"),
])
def test_bad_arguments_are_refused_before_any_work(cache, kwargs, message):
    arguments = {"domain": "mountaincar", "n": 5, **kwargs}
    with pytest.raises((ValueError, TypeError), match=message):
        build_pool(**arguments, progress=False)
    assert not cache.exists()


@pytest.mark.parametrize("seed, error", [("x", TypeError), (None, TypeError),
                                         (True, TypeError), (1.5, TypeError), (-1, ValueError)])
def test_a_bad_seed_is_a_type_or_value_error_as_rollout_pools(cache, seed, error):
    # a wrong type was a ValueError here, where rollout_pool's is a TypeError
    with pytest.raises(error, match="^seed: "):
        build_pool("mountaincar", n=5, seed=seed, progress=False)
    assert not cache.exists()


@pytest.mark.parametrize("args, line", [
    (["--ray-address", "127.0.0.1:6379"],
     "prefgym: error: --ray-address: a Ray cluster is only used with the ray backend "
     "(backend is 'local')"),
    (["--seed", "-1"], "prefgym: error: argument --seed: expected an integer ≥ 0, got '-1'"),
    (["--backend", "spark"], None),
    (["--backend", "ray", "--ray-address", "127.0.0.1:1"],  # at once, not after Ray's retries
     "prefgym: error: --ray-address: nothing answers at '127.0.0.1:1' (Connection refused); "
     "start the cluster with `ray start --head`, or check the address"),
])
def test_the_command_refuses_bad_arguments_in_one_line(cache, tmp_path, args, line):
    if "ray" in args:
        pytest.importorskip("ray")
    result = subprocess.run(_build_command(tmp_path / "x.npz", *args),
                            env={**os.environ, "PREFGYM_CACHE_DIR": str(cache)},
                            capture_output=True, text=True, timeout=60)
    lines = result.stderr.splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith("prefgym: error:")
    assert line is None or lines[0] == line
    assert not cache.exists() and not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("domain, horizon, limit", [("driver", 45, 30), ("reacher", 80, 50),
                                                    ("multiwalker", 600, 500)])
def test_a_horizon_beyond_the_envs_own_limit_is_refused_before_any_rollout(cache, domain,
                                                                            horizon, limit):
    # driver stops at 30 steps: at horizon 45 a crash at step 27 scored collision 0.4 (lost
    # steps 18 of 45, though only 3 drivable ones were lost) and a full drive 0
    with pytest.raises(ValueError, match=f"^horizon: {domain} episodes end after at most "
                                         f"{limit} steps"):
        build_pool(domain, n=2, horizon=horizon, progress=False)
    assert not cache.exists()


def test_a_damaged_cache_entry_says_what_to_do(cache):
    build_pool("mountaincar", n=3, horizon=5, progress=False)
    (entry,) = cache.glob("mountaincar-*.npz")
    entry.write_bytes(entry.read_bytes()[:100])  # cut short
    with pytest.raises(ValueError, match="^cache: .*; delete it to build the pool again, or "
                                         "build with --no-cache"):
        build_pool("mountaincar", n=3, horizon=5, progress=False)
