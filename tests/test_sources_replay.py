"""Replay determinism, rendering and the ``build-pool`` / ``render`` commands."""

from __future__ import annotations

import importlib
import sys
import threading

import numpy as np
import pytest

from prefgym.cli import main
from prefgym.sources import (
    build_pool,
    load_pool,
    render_clip,
    render_frames,
    replay,
    rollout_pool,
    save_clip,
)
from prefgym.sources.domains.classic import mountaincar_features

replay_module = importlib.import_module("prefgym.sources.replay")  # the name `replay` is taken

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
    assert main(["build-pool", "reacher", "--pool-size", "3", "--horizon", "8", "--seed", "1",
                 "--quiet", "--no-cache", "-o", str(pool_file)]) == 0
    pool = load_pool("reacher").__class__.load(pool_file)
    assert len(pool) == 3 and pool.metadata[0]["pool"]["command"] == (
        "prefgym build-pool reacher --pool-size 3 --horizon 8 --seed 1")
    gif = tmp_path / "clip.gif"
    assert main(["render", str(pool_file), "2", "-o", str(gif)]) == 0
    assert len(imageio.mimread(gif)) == 9  # the reset frame and 8 steps
    mp4 = tmp_path / "clip.mp4"
    assert main(["render", "prefgym/MountainCar-v0", "0", "-o", str(mp4), "--fps", "30"]) == 0
    assert mp4.stat().st_size > 0
    assert "frames" in capsys.readouterr().out


def test_an_mp4_of_odd_frames_is_written_even_and_an_empty_clip_is_an_error(tmp_path):
    # 75×50 frames: libx264 refused them, printed why, and the 0-byte file was "written"
    import imageio.v2 as imageio

    from prefgym.sources.replay import save_clip

    frames = [np.full((50, 75, 3), 40 * i, dtype=np.uint8) for i in range(5)]
    path = save_clip(frames, tmp_path / "odd.mp4", fps=5)
    assert path.stat().st_size > 0
    read = imageio.mimread(path)
    assert len(read) == 5 and read[0].shape == (50, 76, 3)
    for fps in (0, -5, "a"):  # a ZeroDivisionError, an OverflowError, a TypeError
        with pytest.raises((ValueError, TypeError), match="^fps: "):
            save_clip(frames, tmp_path / "x.gif", fps=fps)
    assert save_clip(np.stack(frames), tmp_path / "a.gif").is_file()  # an array of frames


@pytest.mark.parametrize("argv", [
    ["build-pool", "nope", "--pool-size", "3"],
    ["build-pool", "mountaincar", "--pool-size", "0"],
    ["build-pool", "mountaincar", "--workers", "-1"],
    ["render", "nope", "0", "-o", "clip.gif"],
    ["render", "mountaincar", "1000", "-o", "clip.gif"],
    ["render", "mountaincar", "0", "-o", "clip.png"],
    ["render", "prefgym/MountainCar-v1", "0", "-o", "clip.gif"],  # rendered v0's pool
    ["render", "prefgym/MountainCar", "0", "-o", "clip.gif"],
])
def test_bad_command_input_is_one_line_and_exit_2(argv, capsys):
    try:
        status = main(argv)
    except SystemExit as exit_:
        status = exit_.code
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith("prefgym: error: ") and err.count("\n") == 1


# --- fast clips: stride, size, one renderer per thread, up-front checks ------------------------


def _cli(argv, capsys):
    """(exit status, stderr) of ``prefgym argv``."""
    try:
        status = main(argv)
    except SystemExit as exit_:
        status = exit_.code
    return status, capsys.readouterr().err


def _no_work(monkeypatch):
    """Make any replay fail loudly, to show that a command refuses before doing work."""
    def run_episode(*args, **kwargs):
        raise AssertionError("a trajectory was replayed")
    monkeypatch.setattr(replay_module, "run_episode", run_episode)


def test_render_names_every_missing_extra_before_any_work(tmp_path, monkeypatch, capsys):
    _no_work(monkeypatch)
    monkeypatch.setitem(sys.modules, "imageio", None)  # the render extra is not installed
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    clip = tmp_path / "c.mp4"
    status, err = _cli(["render", "prefgym/Driver-v0", "42", "-o", str(clip)], capsys)
    assert status == 2 and err.count("\n") == 1 and err.startswith("prefgym: error: ")
    assert "pip install 'prefgym[render]'" in err and "imageio" in err
    assert not clip.exists()
    # the simulator's extra missing too: both named in the one line
    monkeypatch.setitem(sys.modules, "highway_env", None)
    monkeypatch.delitem(sys.modules, "prefgym.sources.domains.driver", raising=False)
    status, err = _cli(["render", "prefgym/Driver-v0", "42", "-o", str(clip)], capsys)
    assert status == 2 and err.count("\n") == 1
    assert "pip install 'prefgym[driver]'" in err and "pip install 'prefgym[render]'" in err


def test_gif_clips_need_no_render_extra(tmp_path, monkeypatch, capsys):
    from PIL import Image

    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    clip = tmp_path / "c.gif"
    assert main(["render", "mountaincar", "3", "-o", str(clip), "--stride", "4",
                 "--frame-size", "150"]) == 0
    with Image.open(clip) as gif:  # 201 frames (reset + 200 steps), every 4th; 600×400 / 4
        assert (gif.n_frames, gif.size, gif.info["loop"]) == (51, (150, 100), 0)
    assert capsys.readouterr().out.startswith(f"{clip}: 51 frames, ")
    # --size (build-pool's counts trajectories) still works here, with a warning
    assert main(["render", "mountaincar", "3", "-o", str(clip), "--stride", "4",
                 "--size", "150"]) == 0
    assert capsys.readouterr().err == "prefgym: warning: --size is deprecated; use --frame-size\n"
    with Image.open(clip) as gif:
        assert gif.size == (150, 100)


@pytest.mark.parametrize("output", ["/nonexistent/dir/c.gif", "{tmp}"])
def test_render_to_an_impossible_output_is_one_line_before_any_work(
        output, tmp_path, monkeypatch, capsys):
    _no_work(monkeypatch)
    folder = tmp_path / "c.gif"
    folder.mkdir()  # "{tmp}": an output that is a folder
    status, err = _cli(["render", "mountaincar", "0", "-o",
                        output.format(tmp=folder)], capsys)
    assert status == 2 and err.count("\n") == 1 and err.startswith("prefgym: error: ")
    assert "folder" in err


def test_render_on_a_full_disk_is_one_line_and_keeps_the_old_clip(tmp_path, monkeypatch,
                                                                  capsys):
    # an OSError traceback from the encoder
    import errno

    def full(frames, path, fps):
        path.write_bytes(b"GIF89a")  # part of it, then the disk is full
        raise OSError(errno.ENOSPC, "No space left on device")

    clip = tmp_path / "c.gif"
    clip.write_bytes(b"the clip before")
    monkeypatch.setattr(replay_module, "_write_gif", full)
    status, err = _cli(["render", "mountaincar", "0", "-o", str(clip), "--stride", "50"],
                       capsys)
    assert (status, err) == (2, f"prefgym: error: --output: cannot write '{clip}' (No space "
                                "left on device)\n")
    assert clip.read_bytes() == b"the clip before" and sorted(tmp_path.iterdir()) == [clip]


def test_render_of_a_truncated_pool_is_one_line(tmp_path, capsys):
    pool_file = tmp_path / "pool.npz"
    load_pool("mountaincar").save(pool_file)
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(pool_file.read_bytes()[:5000])
    status, err = _cli(["render", str(trunc), "0", "-o", str(tmp_path / "c.gif")], capsys)
    assert status == 2 and err.count("\n") == 1 and str(trunc) in err
    assert "Traceback" not in err and not (tmp_path / "c.gif").exists()


def test_frames_stride_and_size():
    from PIL import Image

    record = load_pool("mountaincar").metadata[5]
    full = render_frames(record)
    assert len(full) == record["steps"] + 1 and full[0].shape == (400, 600, 3)
    strided = render_frames(record, stride=3)
    # 200 steps: frames 0, 3, …, 198, and the last, 200, where the trajectory ends (a crash,
    # a goal); the clip stopped at 198, and at stride 2 half the crashes in the bundled
    # driver pool were never shown
    assert len(strided) == len(full[::3]) + 1 == 68
    for a, b in zip(strided, [*full[::3], full[-1]], strict=True):
        np.testing.assert_array_equal(a, b)
    small = render_frames(record, stride=3, size=300)  # 600×400 → 2×2 blocks → 300×200
    np.testing.assert_array_equal(small[4], np.asarray(Image.fromarray(full[12]).reduce(2)))
    with pytest.raises(ValueError, match="stride"):
        render_frames(record, stride=0)


def test_mujoco_frames_at_their_size_from_one_renderer_per_thread(monkeypatch):
    pytest.importorskip("mujoco")
    made = []
    real = replay_module.make_env
    monkeypatch.setattr(replay_module, "make_env", lambda *a: made.append(a) or real(*a))
    pool = load_pool("reacher")
    clips = {}

    def render():  # in a thread of its own: it starts with no renderer
        clips["a"] = render_frames(pool.metadata[3], stride=5, size=64)
        clips["b"] = render_frames(pool.metadata[4], stride=5, size=64)
        clips["a again"] = render_frames(pool.metadata[3], stride=5, size=64)

    thread = threading.Thread(target=render)
    thread.start()
    thread.join()
    assert [args[2] for args in made] == ["rgb_array"]  # one env (and renderer) for all three
    assert len(clips["a"]) == 11 and clips["a"][0].shape == (64, 64, 3)  # 51 frames, every 5th
    for a, b in zip(clips["a"], clips["a again"], strict=True):  # the reused env reproduces it
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(clips["a"][-1], clips["b"][-1])


def test_rollout_and_replay_arguments_are_named():
    import gymnasium as gym

    from prefgym.sources.rollout import make_env, run_episode

    with pytest.raises(ValueError, match="^env_id: 'nomod:X-v0': No module named 'nomod'"):
        make_env("nomod:X-v0")  # a ModuleNotFoundError traceback
    with pytest.raises(TypeError, match="^env_kwargs: expected a dict"):
        make_env("CartPole-v1", [1])
    for mode in (True, 1, ["rgb_array"]):  # gymnasium's "'bool' object has no attribute 'endswith'"
        with pytest.raises(TypeError, match=r"^render_mode: expected a render mode name"):
            make_env("CartPole-v1", render_mode=mode)
    for horizon in (0, -3, 2.5):  # ran nothing, or failed inside range()
        with pytest.raises((ValueError, TypeError), match="^horizon: "):
            run_episode(gym.make("CartPole-v1"), horizon, 0, policy=lambda o, e, r: 0)
    record = {**load_pool("mountaincar").metadata[5]}
    for policy in (None, {"name": "zzz", "params": {}}):  # a KeyError
        record["policy"] = policy
        with pytest.raises(ValueError, match="^record: its behaviour policy"):
            replay(record)


@pytest.mark.parametrize(("name", "value"), [("horizon", float("inf")), ("horizon", None),
                                           ("horizon", 0), ("seed", [1]), ("seed", -1),
                                           ("seed", 2.5)])
def test_a_record_whose_seed_or_horizon_is_not_a_count_is_named(name, value):
    # inf was an OverflowError, None or a list int()'s TypeError, naming nothing
    record = {**load_pool("mountaincar").metadata[5], name: value}
    with pytest.raises(ValueError, match=f"^record: its {name} must be an integer"):
        replay(record)


@pytest.mark.parametrize("features", ["abc", 3, [1.0]])
def test_replay_names_a_features_that_is_not_callable_before_replaying(features, monkeypatch):
    replay_module = importlib.import_module("prefgym.sources.replay")
    pool = rollout_pool("CartPole-v1", lambda r: np.array([len(r)]), n=1, horizon=3)
    monkeypatch.setattr(replay_module, "_replay", None)  # nothing is replayed
    with pytest.raises(TypeError, match="^features: "):
        replay(pool.metadata[0], features)


@pytest.mark.parametrize(("frames", "path", "name"), [
    ([np.zeros((4, 4, 3), np.uint8)], None, "path"), ([np.zeros((4, 4, 3), np.uint8)], 3, "path"),
    (None, "clip.gif", "frames"), ({"a": 1}, "clip.gif", "frames"), ("abc", "clip.gif", "frames"),
    ([1, 2, 3], "clip.gif", "frames"), ([np.zeros((4, 4, 3))], "clip.gif", "frames")])
def test_save_clip_names_bad_frames_or_path_before_writing(frames, path, name, tmp_path,
                                                           monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(TypeError, match=f"^{name}: "):
        save_clip(frames, path)
    assert list(tmp_path.iterdir()) == []


def test_render_clip_names_its_path_argument_before_any_work(tmp_path):
    # Path(None) was "expected str, bytes or os.PathLike object, not NoneType", and the
    # other refusals named "output" (the command's flag), not render_clip's argument
    record = load_pool("mountaincar").metadata[0]
    for bad in (None, 3, ["c.gif"]):
        with pytest.raises(TypeError, match=r"^path: expected a file path \(a str or Path\)"):
            render_clip(record, bad)
    for bad, wanted in (("c.txt", "a .gif or .mp4"), (tmp_path / "none" / "c.gif", "folder")):
        with pytest.raises(ValueError, match=f"^path: .*{wanted}"):
            render_clip(record, bad)
    assert list(tmp_path.iterdir()) == []
