"""Trajectory sources: the rollout engine, hand-checked feature functions, bundled pools."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import prefgym_in_process

import prefgym as pg
from prefgym.sources import (
    BUNDLED_POOLS,
    DOMAIN_NAMES,
    Rollout,
    build_pool,
    get_domain,
    load_pool,
    replay,
    rollout_pool,
    standardise,
    trajectory_seeds,
)
from prefgym.sources.build import rebuild_command

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def fixed_rollout(observations=None, actions=None, states=None, terminated=False,
                  horizon=10) -> Rollout:
    """A hand-made rollout (only the fields a feature function reads matter)."""
    actions = np.zeros((3, 1)) if actions is None else np.asarray(actions, dtype=float)
    observations = np.zeros((len(actions) + 1, 1)) if observations is None else observations
    states = {k: np.asarray(v) for k, v in (states or {}).items()}
    return Rollout(np.asarray(observations, dtype=float), actions, np.zeros(len(actions)),
                   [{}] * len(actions), states, terminated, False, horizon)


# --- feature functions against hand-computed values -------------------------------------


def test_mountaincar_features_by_hand():
    from prefgym.sources.domains.classic import mountaincar_features

    rollout = fixed_rollout([[-0.5, 0.0], [-0.6, -0.01], [-0.4, 0.02], [-0.45, -0.03]])
    np.testing.assert_allclose(mountaincar_features(rollout), [-0.6, -0.4, 0.015])


def test_lunarlander_features_by_hand():
    pytest.importorskip("Box2D")
    from prefgym.sources.domains.classic import lunarlander_features

    obs = np.zeros((4, 8))
    obs[:, 0] = [0.0, 0.3, 0.3, 0.6]  # x
    obs[:, 1] = [1.0, 0.6, 0.6, 0.8]  # y
    obs[:, 3] = [0, -0.5, -0.5, -0.25]  # vy
    obs[:, 4] = [0.0, 0.2, -0.2, 0.1]  # angle
    crashed = fixed_rollout(obs, np.zeros((3, 2)), {"crashed": [False, False, False, True]},
                            terminated=True, horizon=12)
    expected = [0.125, 1.0, 0.2 + 0.4 + 0.3, 0.5 + 0.0 + np.hypot(0.3, 0.2), 0.25, 3 / 12]
    np.testing.assert_allclose(lunarlander_features(crashed), expected)
    landed = fixed_rollout(obs, np.zeros((3, 2)), {"crashed": [False] * 4}, terminated=True)
    assert lunarlander_features(landed)[-1] == 1.0


def test_driver_features_by_hand():
    pytest.importorskip("highway_env")
    from prefgym.sources.domains.driver import features

    states = {"lateral": [0.0, 1.0, -3.0, 5.0], "speed": [25.0, 20.0, 30.0, 25.0],
              "angle": [0.0, 0.1, -0.2, 0.0], "nearest": [50.0, 0.0, 10.0, 1000.0],
              "crashed": [False, False, True, True], "on_road": [True, True, True, False]}
    rollout = fixed_rollout(actions=np.zeros((3, 2)), states=states, terminated=True)
    expected = [(1 + 3 + 4) / 3, (5 + 5 + 0) / 3, 0.1, (1 + np.exp(-0.5)) / 3, 1 - 2 / 10, 1 / 3]
    np.testing.assert_allclose(features(rollout), expected)


def test_mujoco_features_by_hand():
    pytest.importorskip("mujoco")
    from prefgym.sources.domains.mujoco import (
        halfcheetah_features,
        reacher_features,
        swimmer_features,
    )

    actions = np.array([[1.0, 0.0], [0.5, 0.5]])  # effort = (1 + 0.5) / 2
    qpos = np.array([[0.0, 0.0, 0.0], [1.0, -0.5, 0.3], [3.0, 2.0, -0.5]])
    qvel = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, -1.0], [4.0, 0.0, 3.0]])
    body = fixed_rollout(actions=actions, states={"qpos": qpos, "qvel": qvel})
    np.testing.assert_allclose(swimmer_features(body), [3.0, 2.0, 0.75, 2.0])
    np.testing.assert_allclose(halfcheetah_features(body), [3.0, 0.4, 0.75, 0.75, 1.0])
    tip = np.array([[0.0, 0.0], [0.3, 0.4], [0.3, 0.0]])
    arm = fixed_rollout(actions=actions, states={"fingertip": tip, "target": np.zeros((3, 2))})
    np.testing.assert_allclose(reacher_features(arm), [0.3, 0.4, 0.75, 0.9])


def test_multiwalker_features_by_hand():
    pytest.importorskip("pettingzoo")
    from prefgym.sources.domains.multiwalker import features

    states = {"package_x": [10.0, 11.0, 12.5], "package_angle": [0.0, 0.1, -0.3],
              "hull_x": [[5, 10, 15], [5, 11, 16], [6, 11, 20]],
              "hull_angle": [[0, 0, 0], [0.1, -0.1, 0.4], [0.2, 0.0, -0.4]]}
    rollout = fixed_rollout(actions=np.full((2, 12), 0.5), states=states, terminated=True,
                            horizon=8)
    np.testing.assert_allclose(features(rollout), [2.5, 0.2, 12.5, 1.2 / 6, 3.0, 2 / 8])


# --- the engine ---------------------------------------------------------------------------


def test_standardise_and_seeds():
    raw = np.array([[1.0, 5.0], [3.0, 5.0]])
    features, mean, scale = standardise(raw)
    np.testing.assert_allclose(features, [[-1, 0], [1, 0]])
    np.testing.assert_allclose(mean, [2, 5])
    np.testing.assert_allclose(scale, [1, 1])
    # a constant column whose mean rounds: std 1.4e-17, and the column came out all −1
    features, _, scale = standardise(np.array([[0.1, 1.0], [0.1, 2.0], [0.1, 3.0]]))
    np.testing.assert_array_equal(features[:, 0], 0.0)
    assert scale[0] == 1.0
    seeds = trajectory_seeds(3, 50)
    assert len(set(seeds)) == 50 and seeds == trajectory_seeds(3, 50)


def test_rollout_pool_from_an_env_instance_and_an_id():
    import gymnasium as gym

    def final_x(rollout: Rollout) -> np.ndarray:
        return np.array([rollout.observations[-1, 0], len(rollout)])

    by_id = rollout_pool("CartPole-v1", final_x, n=5, horizon=8, seed=1)
    by_instance = rollout_pool(gym.make("CartPole-v1"), final_x, n=5, horizon=8, seed=1)
    np.testing.assert_array_equal(by_id.features, by_instance.features)
    record = by_id.metadata[0]
    assert record["env"] == "CartPole-v1" and record["horizon"] == 8
    assert all(isinstance(a, int) for a in record["actions"])
    assert len(record["actions"]) == by_id.features[0, 1]


def test_an_env_instance_made_with_kwargs_records_them_and_replays():
    import gymnasium as gym

    def mean_state(rollout: Rollout) -> np.ndarray:
        return rollout.observations.mean(axis=0)

    pool = rollout_pool(gym.make("Pendulum-v1", g=2.0), mean_state, n=4, horizon=30, seed=0)
    assert pool.metadata[0]["env_kwargs"] == {"g": 2.0}  # was {}: replay made g = 10
    for record, features in zip(pool.metadata, pool.features, strict=True):
        np.testing.assert_array_equal(replay(record, mean_state)[1], features)
    with pytest.raises(ValueError, match="env_kwargs: an env instance is already made"):
        rollout_pool(gym.make("Pendulum-v1"), mean_state, n=2, horizon=5,
                     env_kwargs={"g": 3.0})
    # replays remake the env from its id and kwargs: a wrapper was dropped (another env
    # stepped, other features), an env made without gym.make was recorded by class name
    from gymnasium.envs.classic_control import PendulumEnv

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # their own Box precision warnings
        wrapped = gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)
        bare = PendulumEnv()
    with pytest.raises(ValueError, match="^env: this instance is wrapped in RescaleAction"):
        rollout_pool(wrapped, mean_state, n=2, horizon=5)
    with pytest.raises(ValueError, match="^env: this instance was not made by gym.make"):
        rollout_pool(bare, mean_state, n=2, horizon=5)
    for bad in ({"policy": 5}, {"probe": 5}, {"feature_names": "abc"}):  # after the env
        with pytest.raises(TypeError, match=f"^{next(iter(bad))}: expected"):
            rollout_pool("Pendulum-v1", mean_state, n=2, horizon=5, **bad)


def test_an_env_instance_with_its_own_step_limit_records_it_and_replays():
    import gymnasium as gym

    def length(rollout: Rollout) -> np.ndarray:
        return np.array([len(rollout), rollout.rewards.sum()])

    # Pendulum-v1 stops at 200 steps: the replay of a 260-step trajectory stopped there
    pool = rollout_pool(gym.make("Pendulum-v1", max_episode_steps=260), length, n=2,
                        horizon=300, seed=0)
    assert pool.metadata[0]["env_kwargs"] == {"max_episode_steps": 260}
    assert pool.features[:, 0].tolist() == [260, 260]
    for record, features in zip(pool.metadata, pool.features, strict=True):
        np.testing.assert_array_equal(replay(record, length)[1], features)
    shorter = rollout_pool(gym.wrappers.TimeLimit(gym.make("Pendulum-v1"), 7), length, n=1,
                           horizon=20)
    assert shorter.metadata[0]["env_kwargs"] == {"max_episode_steps": 7}
    assert rollout_pool(gym.make("Pendulum-v1"), length, n=1, horizon=5).metadata[0][
        "env_kwargs"] == {}


def _pendulum_effort(rollout: Rollout) -> np.ndarray:
    return np.array([np.mean(rollout.actions**2)])


def test_functions_that_cannot_reach_the_workers_are_named_before_any_rollout():
    # a PicklingError traceback from multiprocessing's task thread, after the env was made
    for bad in ({"features": lambda r: np.zeros(1)}, {"policy": lambda o, e, r: [0.0]},
                {"probe": lambda e: {}}):
        arguments = {"features": _pendulum_effort, **bad}
        with pytest.raises(TypeError, match=f"^{next(iter(bad))}: with workers > 1 it is "
                                            "sent to other processes and must pickle"):
            rollout_pool("Pendulum-v1", n=3, horizon=4, workers=2, **arguments)
    two = rollout_pool("Pendulum-v1", _pendulum_effort, n=3, horizon=4, workers=2)
    one = rollout_pool("Pendulum-v1", lambda r: _pendulum_effort(r), n=3, horizon=4)
    np.testing.assert_array_equal(two.features, one.features)


def test_a_feature_function_of_the_wrong_shape_is_named():
    # a float was "len() of unsized object"; a length that varies, numpy's stack error
    for function, names, got in ((lambda r: float(r.rewards.sum()), None, r"\(\)"),
                                 (lambda r: float(r.rewards.sum()), ["reward"], r"\(\)"),
                                 (lambda r: np.zeros(len(r) % 2 + 1), None, r"\(1,\), \(2,\)"),
                                 (lambda r: np.zeros((2, 1)), None, r"\(2, 1\)")):
        with pytest.raises(ValueError, match=rf"^features: expected \d features per trajectory "
                                             rf"\(shape \(\d,\)\), got shape {got}$"):
            rollout_pool("CartPole-v1", function, n=6, horizon=30, seed=2,
                         feature_names=names)


def test_a_feature_function_of_the_wrong_type_is_named_and_complex_values_refused():
    # complex features kept their real parts (numpy's ComplexWarning only): a silently other
    # pool; strings and dicts were numpy's unnamed "could not convert string to float"
    for function, message in ((lambda r: np.array([1 + 2j, 1.0]), "real numbers"),
                              (lambda r: ["a", "b"], "a numeric array"),
                              (lambda r: {"effort": 1.0}, "a numeric array")):
        with pytest.raises(TypeError, match=f"^features: expected {message}"):
            rollout_pool("CartPole-v1", function, n=2, horizon=3)
        record = rollout_pool("CartPole-v1", lambda r: [1.0, 2.0], n=1, horizon=3).metadata[0]
        with pytest.raises(TypeError, match=f"^features: expected {message}"):
            replay(record, function)
    pool = rollout_pool("CartPole-v1", lambda r: [len(r), True], n=2, horizon=3)  # ints, bools
    np.testing.assert_array_equal(pool.features, [[3.0, 1.0], [3.0, 1.0]])


def test_a_policy_action_the_space_cannot_hold_is_named_not_cast():
    # the JSON round trip cast 1.7 and "1" to the action 1, and Pendulum stepped two torques
    # as the first: a pool of other trajectories than the policy's
    for env, action, error, message in (
            ("CartPole-v1", 1.7, TypeError, r"an integer action for Discrete\(2\), got 1\.7"),
            ("CartPole-v1", "1", TypeError, r"an integer action for Discrete\(2\), got '1'"),
            ("CartPole-v1", 2, ValueError, r"an action in Discrete\(2\), got 2"),
            ("Pendulum-v1", [0.5, -0.5], ValueError, r"an action of shape \(1,\) .*got shape "
                                                     r"\(2,\)")):
        with pytest.raises(error, match=f"^policy: expected {message} at step 0$"):
            rollout_pool(env, _pendulum_effort, n=2, horizon=3,
                         policy=lambda o, e, r, action=action: action)
    pool = rollout_pool("CartPole-v1", lambda r: [float(np.sum(r.actions))], n=1, horizon=4,
                        policy=lambda o, e, r: np.int64(1))  # a numpy integer is one
    assert pool.metadata[0]["actions"] == [1, 1, 1, 1] and pool.features[0, 0] == 4.0


def test_a_probe_that_returns_no_dict_or_other_keys_is_named():
    # a list was dict()'s "cannot convert dictionary update sequence element #0"; a key first
    # returned after a step was dropped from rollout.states, and one missing there a KeyError
    def probe(keys_after_reset, keys_after_step):
        def read(env):
            keys = keys_after_step if read.calls else keys_after_reset
            read.calls += 1
            return {key: float(env.unwrapped.state[0]) for key in keys}
        read.calls = 0
        return read

    for made, error, message in (
            (lambda: (lambda env: [1.0]), TypeError,
             "expected a dict of simulator state, got list after the reset"),
            (lambda: probe(["x"], ["x", "crash"]), ValueError,
             "expected the keys it returned after the reset \\('x'\\) after every step, got "
             "'x', 'crash' after step 1"),
            (lambda: probe(["x", "crash"], ["x"]), ValueError, ".*, got 'x' after step 1")):
        with pytest.raises(error, match=f"^probe: {message}$"):
            rollout_pool("CartPole-v1", lambda r: [float(len(r))], n=1, horizon=3,
                         probe=made())
    pool = rollout_pool("CartPole-v1", lambda r: [float(r.states["x"].shape[0])], n=1,
                        horizon=3, probe=probe(["x"], ["x"]))
    assert pool.features[0, 0] == 4.0  # the reset and 3 steps


def test_probe_values_whose_shape_changes_arrive_one_object_a_step():
    # the cars within range, say: numpy's "inhomogeneous shape" ValueError ended the pool
    calls = []

    def probe(env):
        calls.append(env)
        return {"near": np.arange((len(calls) - 1) % 3, dtype=float), "x": 1.0}

    rollouts = []
    pool = rollout_pool("CartPole-v1", lambda r: rollouts.append(r) or [float(len(r))], n=1,
                        horizon=4, probe=probe, policy=lambda o, e, r: 0)
    near = rollouts[0].states["near"]
    assert near.dtype == object and near.shape == (1 + int(pool.features[0, 0]),)
    assert [list(v) for v in near] == [[], [0.0], [0.0, 1.0], [], [0.0]][:len(near)]
    assert rollouts[0].states["x"].dtype == np.float64  # stackable values as before


def test_a_feature_function_that_refills_one_array_gives_each_trajectory_its_row():
    # every row of the pool (and every replay's result) was that one array: the last
    # trajectory's features N times
    buffer = np.zeros(2)

    def refilled(rollout):
        buffer[:] = len(rollout), rollout.observations[-1][0]
        return buffer

    def fresh(rollout):
        return np.array([len(rollout), rollout.observations[-1][0]], dtype=float)

    pool = rollout_pool("CartPole-v1", refilled, n=4, horizon=30, seed=1)
    expected = rollout_pool("CartPole-v1", fresh, n=4, horizon=30, seed=1).features
    assert len(np.unique(expected[:, 0])) > 1  # the trajectories differ
    np.testing.assert_array_equal(pool.features, expected)
    replayed = [replay(record, refilled)[1] for record in pool.metadata]
    np.testing.assert_array_equal(replayed, expected)


def test_a_probe_that_returns_a_view_of_the_simulator_records_every_step():
    # MuJoCo's data.qpos changes in place: every step of rollout.states was the last state
    pytest.importorskip("mujoco")
    rollouts = []
    rollout_pool("Reacher-v5", lambda r: rollouts.append(r) or [0.0], n=1, horizon=4,
                 probe=lambda env: {"qpos": env.unwrapped.data.qpos})
    (rollout,) = rollouts
    qpos = rollout.states["qpos"]
    assert qpos.shape == (5, 4) and len(np.unique(qpos[:, 0])) == 5
    # Reacher-v5's observation starts cos(q0), cos(q1), sin(q0), sin(q1)
    np.testing.assert_allclose(np.cos(qpos[:, :2]), rollout.observations[:, :2], rtol=1e-12)


def test_feature_names_of_any_iterable_are_taken_and_none_refused_before_any_work():
    # an array was numpy's "truth value ... is ambiguous" after the rollouts; a generator
    # was used up by the check, and the pool got no names
    def features(rollout):
        return np.array([float(np.sum(rollout.rewards)), float(len(rollout))])

    for names in (np.array(["reward", "length"]), (name for name in ["reward", "length"])):
        pool = rollout_pool("CartPole-v1", features, n=2, horizon=3, feature_names=names)
        assert list(pool.feature_names) == ["reward", "length"]

    def no_rollout(rollout):
        raise AssertionError("no rollout before the arguments are checked")

    for names in ([], np.empty(0, dtype=str)):
        with pytest.raises(ValueError, match="^feature_names: expected a name per feature"):
            rollout_pool("CartPole-v1", no_rollout, n=2, horizon=3, feature_names=names)


def test_observations_of_a_tuple_space_with_parts_of_other_shapes_are_kept():
    import gymnasium as gym

    from prefgym.sources import run_episode

    spaces = gym.spaces
    base = gym.make("CartPole-v1")
    space = spaces.Tuple((base.observation_space, spaces.Discrete(3)))
    env = gym.wrappers.TransformObservation(base, lambda o: (o, 2), space)
    # numpy's "inhomogeneous shape" ValueError ended the rollout
    rollout = run_episode(env, 5, seed=0, policy=lambda o, e, rng: 1)
    assert rollout.observations.shape == (6,) and rollout.observations.dtype == object
    plain = run_episode(base, 5, seed=0, policy=lambda o, e, rng: 1).observations
    np.testing.assert_array_equal(np.stack([o[0] for o in rollout.observations]), plain)
    assert [o[1] for o in rollout.observations] == [2] * 6


def test_actions_of_dict_and_tuple_spaces_reach_the_env_and_replay():
    import json

    import gymnasium as gym

    from prefgym.sources import run_episode
    from prefgym.sources.rollout import encode_action

    spaces = gym.spaces
    space = spaces.Dict({"push": spaces.Tuple((spaces.Discrete(2), spaces.Box(0, 1, (1,))))})
    env = gym.wrappers.TransformAction(gym.make("CartPole-v1"),
                                       lambda a: int(a["push"][0]), space)

    def policy(observation, env, rng):
        return {"push": (int(rng.integers(2)), rng.uniform(0, 1, 1).astype(np.float32))}

    # the env was stepped with np.asarray(dict), a 0-d object array, not the dict
    rollout = run_episode(env, 8, seed=3, policy=policy)
    assert rollout.actions.shape == (len(rollout),) and isinstance(rollout.actions[0], dict)
    recorded = json.loads(json.dumps([encode_action(a, space) for a in rollout.actions]))
    again = run_episode(env, 8, seed=3, actions=recorded)
    np.testing.assert_array_equal(again.observations, rollout.observations)
    assert [a["push"][0] for a in again.actions] == [a["push"][0] for a in rollout.actions]


def test_workers_and_cache_do_not_change_the_pool(tmp_path, monkeypatch):
    monkeypatch.setenv("PREFGYM_CACHE_DIR", str(tmp_path))
    one = build_pool("mountaincar", n=12, horizon=20, seed=4, progress=False)
    assert len(list(tmp_path.glob("mountaincar-*.npz"))) == 1
    cached = build_pool("mountaincar", n=12, horizon=20, seed=4, progress=False)
    two = build_pool("mountaincar", n=12, horizon=20, seed=4, workers=2, cache=False,
                     progress=False)
    np.testing.assert_array_equal(one.features, cached.features)
    np.testing.assert_array_equal(one.features, two.features)
    assert one.metadata == two.metadata
    other = build_pool("mountaincar", n=12, horizon=20, seed=5, progress=False)
    assert not np.array_equal(one.features, other.features)


def test_cache_dir_honours_xdg(monkeypatch, tmp_path):
    from prefgym.sources import cache_dir

    monkeypatch.delenv("PREFGYM_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "prefgym" / "pools"


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="domain"):
        get_domain("nope")
    with pytest.raises(ValueError, match="^n:"):
        build_pool("mountaincar", n=0, cache=False)
    with pytest.raises(ValueError, match="seed"):
        build_pool("mountaincar", n=2, seed=-1, cache=False)
    with pytest.raises(TypeError, match="features"):
        rollout_pool("CartPole-v1", "not a function", n=2, horizon=2)
    for seed, error in ((-1, ValueError), (1.5, TypeError)):
        with pytest.raises(error, match="^seed:"):
            rollout_pool("CartPole-v1", lambda r: np.zeros(1), n=2, horizon=2, seed=seed)
    with pytest.raises(TypeError, match="env"):
        rollout_pool(42, lambda r: np.zeros(1), n=2, horizon=2)
    for unknown, named in (("NoSuchEnv-v0", "`NoSuchEnv`"), ("nomod:X-v0", "'nomod'")):
        with pytest.raises(ValueError, match=f"^env: .*{named}"):  # "env_id:", no argument
            rollout_pool(unknown, lambda r: np.zeros(1), n=2, horizon=2)
    with pytest.raises(ValueError, match="features"):
        rollout_pool("CartPole-v1", lambda r: np.array([np.nan]), n=2, horizon=2)
    import gymnasium as gym

    with pytest.raises(ValueError, match="workers"):
        rollout_pool(gym.make("CartPole-v1"), lambda r: np.zeros(1), n=2, horizon=2, workers=2)
    with pytest.raises(ValueError, match="name"):
        load_pool("nope")


def test_unknown_names_list_the_known_ones_readably(capsys):
    # "expected one of ['driver', 'mountaincar', …]": a Python list, unlike every other message
    from prefgym.cli import main

    assert main(["build-pool", "nope"]) == 2
    assert capsys.readouterr().err == (
        "prefgym: error: domain: unknown domain 'nope'; expected one of driver, mountaincar, "
        "lunarlander, swimmer, halfcheetah, reacher, multiwalker\n")
    with pytest.raises(ValueError, match="^name: unknown bundled pool 'nope'; expected one of "
                                         r"[a-z]+(, [a-z]+)+$"):
        load_pool("nope")


def test_a_misspelt_domain_or_pool_suggests_the_closest(capsys):
    from prefgym.cli import main

    assert main(["build-pool", "drivr"]) == 2
    assert capsys.readouterr().err.endswith("multiwalker; did you mean driver?\n")
    with pytest.raises(ValueError, match=r"^name: unknown bundled pool 'swimer'; .*; did you "
                                         r"mean swimmer\?$"):
        load_pool("swimer")


@pytest.mark.parametrize("name", [None, 3, np.empty(0), np.array(["driver", "swimmer"]),
                                  Path("driver")])
def test_load_pool_names_a_name_not_a_str(name):
    # an array was numpy's "The truth value of an array ... is ambiguous"; None a ValueError
    with pytest.raises(TypeError, match="^name: expected a bundled pool name"):
        load_pool(name)


def test_every_pool_option_takes_the_same_names():
    # render took env ids and not Paths; the env (train --pool, trajectories=) the reverse
    from prefgym.envs.query_env import resolve_trajectories
    from prefgym.sources.pools import resolve_pool

    driver = load_pool("driver")
    for source in ("driver", "prefgym/Driver-v0"):
        np.testing.assert_array_equal(resolve_pool(source).features, driver.features)
        np.testing.assert_array_equal(resolve_trajectories(source, {}).features,
                                      driver.features)
    path = Path(pg.__file__).parent / "sources" / "data" / "driver.npz"
    np.testing.assert_array_equal(resolve_pool(path).features, driver.features)
    config = {"pool_size": 7, "dim": 3, "pool_seed": 0}
    assert resolve_trajectories("prefgym/Synthetic-v0", config).features.shape == (7, 3)
    for source in ("Driver", "prefgym/Driver-v1", "nope"):
        with pytest.raises(ValueError, match=f"^pool: '{source}' is not a .npz file"):
            resolve_pool(source)
        with pytest.raises(ValueError, match=f"^trajectories: '{source}' is not a .npz file"):
            resolve_trajectories(source, config)
    with pytest.raises(TypeError, match="^pool: expected a bundled pool name"):
        resolve_pool(3)
    with pytest.raises(ValueError, match="^pool: 'prefgym/Synthetic-v0' is a random pool"):
        resolve_pool("prefgym/Synthetic-v0")  # "not an env id", it said


# --- bundled pools ------------------------------------------------------------------------


def test_importing_pools_imports_no_simulator():
    code = ("import sys, prefgym.sources.pools as p; p.load_pool('driver'); "
            "print([m for m in ('highway_env', 'mujoco', 'Box2D', 'pettingzoo', 'pygame') "
            "if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_bundled_envs_need_no_simulator():
    blocked = ("highway_env", "mujoco", "Box2D", "pettingzoo", "pygame")
    code = (f"import sys; sys.modules.update(dict.fromkeys({blocked!r}))\n"  # import → error
            "import gymnasium as gym, prefgym\n"
            f"for stem in {sorted(BUNDLED_POOLS)!r}:\n"
            "    env = gym.make(f'prefgym/{stem}-v0', budget=2)\n"
            "    env.reset(seed=0); env.step(0)\n"
            "print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "ok"


@pytest.mark.parametrize("name", sorted(BUNDLED_POOLS.values()))
def test_bundled_pool(name):
    pool = load_pool(name)
    assert len(pool) == 1000 and name in DOMAIN_NAMES
    assert np.all(np.isfinite(pool.features))
    assert np.all(pool.features.std(axis=0) > 0.1), "a constant (degenerate) feature column"
    record = pool.metadata[0]
    raw = np.array([m["raw_features"] for m in pool.metadata])
    info = record["pool"]
    np.testing.assert_allclose(pool.features, (raw - info["mean"]) / np.array(info["scale"]))
    assert info["command"] == rebuild_command(name, 1000, record["horizon"], 0)  # seed 0
    assert "actions" not in record and "states" not in record
    assert len({(m["policy"]["name"]) for m in pool.metadata}) >= 2  # a behaviour mix
    size = (Path(pg.__file__).parent / "sources" / "data" / f"{name}.npz").stat().st_size
    assert size < 400_000


def test_custom_source_example_runs():
    out = subprocess.run([sys.executable, str(EXAMPLES / "custom_source.py")],
                         capture_output=True, text=True, check=True).stdout
    assert "TrajectorySet(N=50, d=3" in out


def _build_pool_command(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return prefgym_in_process("build-pool", "mountaincar", "--horizon", "5", "--no-cache",
                              "--quiet", *args, cwd=cwd)


def test_build_pool_command_names_pool_size_and_keeps_n_with_a_warning(tmp_path):
    built = _build_pool_command("--pool-size", "3", "-o", "new.npz", cwd=tmp_path)
    assert built.returncode == 0 and built.stderr == "", built.stderr
    assert len(pg.TrajectorySet.load(tmp_path / "new.npz")) == 3
    old = _build_pool_command("--n", "4", "-o", "old.npz", cwd=tmp_path)  # as pools record
    assert old.returncode == 0
    assert old.stderr.splitlines() == ["prefgym: warning: --n is deprecated; use --pool-size"]
    assert len(pg.TrajectorySet.load(tmp_path / "old.npz")) == 4


def test_build_pool_refuses_an_output_it_cannot_write_before_any_rollout(tmp_path):
    result = _build_pool_command("--pool-size", "3", "-o", "nowhere/x.npz", cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.splitlines() == [
        "prefgym: error: --output: cannot write 'nowhere/x.npz': no folder 'nowhere'"]
    assert not list(tmp_path.iterdir())
    (tmp_path / "pool.npz").mkdir()
    result = _build_pool_command("--pool-size", "3", "-o", "pool.npz", cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.splitlines() == [
        "prefgym: error: --output: 'pool.npz' is a folder; expected a file name"]
    # -o pool is saved as pool.npz: that is the file checked (it was 'pool', after the rollouts)
    result = _build_pool_command("--pool-size", "3", "-o", "pool", cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.splitlines() == [
        "prefgym: error: --output: 'pool.npz' is a folder; expected a file name"]
    # a folder given as -o (pools/, or pools) is refused too: it was saved as pools.npz beside it
    (tmp_path / "pools").mkdir()
    for given in ("pools", "pools/"):
        result = _build_pool_command("--pool-size", "3", "-o", given, cwd=tmp_path)
        assert result.returncode == 2 and result.stderr.splitlines() == [
            f"prefgym: error: --output: {given!r} is a folder; expected a file name"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pool.npz", "pools"]


@pytest.mark.parametrize("raw", [None, "abc", [[1.0, 2.0], [3.0, float("nan")]], [1.0, 2.0], {}])
def test_standardise_names_raw_that_is_not_a_finite_matrix(raw):
    with pytest.raises((TypeError, ValueError), match="^raw: "):
        standardise(raw)


def test_standardise_takes_a_list_of_rows():
    features, mean, scale = standardise([[0.0, 1.0], [2.0, 1.0]])
    np.testing.assert_array_equal(features, [[-1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(mean, [1.0, 1.0])
    np.testing.assert_array_equal(scale, [1.0, 1.0])


@pytest.mark.parametrize(("seed", "n", "name"), [(None, 3, "seed"), (-1, 3, "seed"),
                                                 (2.5, 3, "seed"), ("abc", 3, "seed"),
                                                 (0, -3, "n"), (0, 2.5, "n"), (0, None, "n")])
def test_trajectory_seeds_names_a_bad_seed_or_n(seed, n, name):
    with pytest.raises((TypeError, ValueError), match=f"^{name}: "):
        trajectory_seeds(seed, n)
    assert trajectory_seeds(np.int64(3), 0) == []


@pytest.mark.parametrize(("change", "name"), [
    ({"seed": 2.5}, "seed"), ({"seed": float("inf")}, "seed"), ({"seed": None}, "seed"),
    ({"seed": -1}, "seed"), ({"policy": "random"}, "policy"), ({"probe": "x"}, "probe"),
    ({"on_step": 3}, "on_step"), ({"actions": {"a": 1}}, "actions"), ({"actions": 3}, "actions"),
    ({"actions": "01"}, "actions")])
def test_run_episode_names_a_bad_argument_before_stepping(change, name):
    import gymnasium as gym

    from prefgym.sources import run_episode, uniform_random

    calls = []

    class Counting(gym.Wrapper):
        def reset(self, **kwargs):
            calls.append("reset")
            return super().reset(**kwargs)

    env = Counting(gym.make("CartPole-v1"))
    arguments = {"env": env, "horizon": 3, "seed": 0, "policy": uniform_random, **change}
    with pytest.raises((TypeError, ValueError), match=f"^{name}: "):
        run_episode(**arguments)
    assert calls == []
    assert len(run_episode(env, 3, np.int64(0), actions=np.array([0, 1]))) == 2


@pytest.mark.parametrize(("change", "name"), [
    ({"env_kwargs": "abc"}, "env_kwargs"), ({"env_kwargs": [1, 2]}, "env_kwargs"),
    ({"env_kwargs": np.zeros((2, 2))}, "env_kwargs"), ({"feature_names": 2.5}, "feature_names"),
    ({"feature_names": True}, "feature_names"), ({"feature_names": {"a": 1}}, "feature_names")])
def test_rollout_pool_names_bad_env_kwargs_or_feature_names(change, name):
    def features(rollout):
        raise AssertionError("no rollout before the arguments are checked")

    with pytest.raises(TypeError, match=f"^{name}: "):
        rollout_pool("CartPole-v1", features, n=2, horizon=3, **change)
