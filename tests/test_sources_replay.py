"""Replay determinism, rendering and the ``build-pool`` / ``render`` commands."""

from __future__ import annotations

import numpy as np
import pytest

from prefgym.cli import main
from prefgym.sources import build_pool, load_pool, replay, rollout_pool, save_clip
from prefgym.sources.domains.classic import mountaincar_features

# one domain of each simulator family: (domain, its simulator module)
FAMILIES = [("mountaincar", "gymnasium"), ("lunarlander", "Box2D"), ("swimmer", "mujoco"),
            ("reacher", "mujoco"), ("driver", "highway_env"), ("multiwalker", "pettingzoo")]


@pytest.mark.parametrize(("domain", "module"), FAMILIES)
def test_replay_regenerates_the_features_exactly(domain, module):
    pytest.importorskip(module)
    pool = build_pool(domain, n=3, horizon=6, seed=2, progress=False, cache=False,
                      store_actions=True)
    for i, record in enumerate(pool.metadata):
        from_policy = {k: v for k, v in record.items() if k != "actions"}
        rollout, raw = replay(from_policy)  # the behaviour policy re-run from its seed
        np.testing.assert_array_equal(raw, record["raw_features"])
        np.testing.assert_array_equal(rollout.actions.tolist(), record["actions"])
        assert len(rollout) == record["steps"]
        standardised = (raw - record["pool"]["mean"]) / np.array(record["pool"]["scale"])
        np.testing.assert_allclose(standardised, pool.features[i], atol=1e-12)
        from_actions = {k: v for k, v in record.items() if k != "policy"}
        np.testing.assert_array_equal(replay(from_actions)[1], raw)  # from the actions


@pytest.mark.parametrize("name", ["driver", "lunarlander", "halfcheetah", "multiwalker"])
def test_bundled_trajectories_replay_exactly(name):
    pytest.importorskip({"driver": "highway_env", "lunarlander": "Box2D",
                         "halfcheetah": "mujoco", "multiwalker": "pettingzoo"}[name])
    record = load_pool(name).metadata[123]
    np.testing.assert_array_equal(replay(record)[1], record["raw_features"])


def test_replay_of_a_user_pool_needs_its_feature_function():
    pool = rollout_pool("MountainCarContinuous-v0", mountaincar_features, n=2, horizon=15)
    rollout, raw = replay(pool.metadata[1], mountaincar_features)
    np.testing.assert_array_equal(raw, pool.features[1])
    assert replay(pool.metadata[1])[1] is None


def test_bad_records_and_clips():
    with pytest.raises(TypeError, match="record"):
        replay([1, 2])
    with pytest.raises(ValueError, match="record"):
        replay({"env": "CartPole-v1"})
    with pytest.raises(ValueError, match="record"):
        replay({"env": "CartPole-v1", "seed": 0, "horizon": 3})
    with pytest.raises(ValueError, match="path"):
        save_clip([np.zeros((4, 4, 3), np.uint8)], "clip.png")
    with pytest.raises(ValueError, match="frames"):
        save_clip([], "clip.gif")


def test_build_pool_and_render_commands(tmp_path, capsys):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("mujoco")
    pool_file = tmp_path / "reacher.npz"
    assert main(["build-pool", "reacher", "--n", "3", "--horizon", "8", "--seed", "1",
                 "--quiet", "--no-cache", "-o", str(pool_file)]) == 0
    pool = load_pool("reacher").__class__.load(pool_file)
    assert len(pool) == 3 and pool.metadata[0]["pool"]["command"] == (
        "prefgym build-pool reacher --n 3 --horizon 8 --seed 1")
    gif = tmp_path / "clip.gif"
    assert main(["render", str(pool_file), "2", "-o", str(gif)]) == 0
    assert len(imageio.mimread(gif)) == 9  # the reset frame and 8 steps
    mp4 = tmp_path / "clip.mp4"
    assert main(["render", "prefgym/MountainCar-v0", "0", "-o", str(mp4), "--fps", "30"]) == 0
    assert mp4.stat().st_size > 0
    assert "frames" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["build-pool", "nope", "--n", "3"],
    ["build-pool", "mountaincar", "--n", "0"],
    ["build-pool", "mountaincar", "--workers", "-1"],
    ["render", "nope", "0", "-o", "clip.gif"],
    ["render", "mountaincar", "1000", "-o", "clip.gif"],
    ["render", "mountaincar", "0", "-o", "clip.png"],
])
def test_bad_command_input_is_one_line_and_exit_2(argv, capsys):
    try:
        status = main(argv)
    except SystemExit as exit_:
        status = exit_.code
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith("prefgym: error: ") and err.count("\n") == 1
