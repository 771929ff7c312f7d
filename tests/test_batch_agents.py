"""Batch query selection as a PettingZoo game: API, joint reward, the agents' VecEnv, SlotPolicy."""

from __future__ import annotations

import importlib
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("sb3_contrib")
torch = pytest.importorskip("torch")

with warnings.catch_warnings():  # pettingzoo.test loads PettingZoo's deprecated env modules
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402
from sb3_contrib import MaskablePPO  # noqa: E402
from sb3_contrib.common.maskable.utils import get_action_masks  # noqa: E402

import prefgym  # noqa: E402, F401  (registers the env ids)
from prefgym.envs.batch_agents import BatchSlotsEnv, parallel_env  # noqa: E402
from prefgym.learned.agents_vec_env import AgentsVecEnv  # noqa: E402
from prefgym.learned.slot_policy import SlotPolicy  # noqa: E402

torch.set_num_threads(1)
SMALL = {"budget": 6, "num_candidates": 16, "pool_size": 50, "num_samples": 100}
AGENTS = ["slot_0", "slot_1", "slot_2"]


def small_env(**options) -> BatchSlotsEnv:
    return parallel_env("prefgym/Synthetic-v0", batch_size=3, **{**SMALL, **options})


def test_passes_pettingzoo_parallel_api_and_seed_tests():
    env = small_env()
    # The API test sends a reset option no env knows; it is dropped with a warning.
    with pytest.warns(UserWarning, match=r"options: ignoring unknown reset option\(s\) "):
        parallel_api_test(env, num_cycles=10)
    parallel_seed_test(small_env, num_cycles=10)


def test_spaces_are_cached_per_agent_and_hold_the_observations():
    env = small_env()
    assert env.possible_agents == AGENTS
    assert env.metadata["name"] == "prefgym_batch_slots_v0"
    observations, infos = env.reset(seed=0)
    assert env.agents == AGENTS and set(infos) == set(AGENTS)
    for slot, agent in enumerate(AGENTS):
        space = env.observation_space(agent)
        assert space is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert env.action_space(agent) == gym.spaces.Discrete(16)
        assert space.contains(observations[agent])
        np.testing.assert_array_equal(observations[agent]["slot"], np.eye(3)[slot])
        np.testing.assert_array_equal(infos[agent]["action_mask"],
                                      observations[agent]["action_mask"])
    assert env.observation_space("slot_0") is not env.observation_space("slot_1")
    assert env.action_space("slot_0") is not env.action_space("slot_1")


def test_joint_reward_is_the_base_envs_batch_reward():
    env = small_env()
    base = gym.make("prefgym/Synthetic-v0", batch_size=3, **SMALL).unwrapped
    observations, _ = env.reset(seed=7)
    expected, _ = base.reset(seed=7)
    picks = np.random.default_rng(0)
    rewards = []
    while env.agents:
        mask = observations["slot_0"]["action_mask"]
        np.testing.assert_array_equal(mask, expected["action_mask"])
        action = picks.choice(np.flatnonzero(mask), size=3, replace=False)
        observations, reward, terminated, truncated, infos = env.step(
            dict(zip(AGENTS, action, strict=True)))
        expected, joint, done, _, info = base.step(action)
        assert reward == dict.fromkeys(AGENTS, joint)
        assert terminated == dict.fromkeys(AGENTS, done)
        assert truncated == dict.fromkeys(AGENTS, False)
        assert infos["slot_2"]["query"] == info["query"]
        assert infos["slot_1"]["alignment"] == info["alignment"]
        rewards.append(joint)
    assert len(rewards) == 2 and env.agents == [] and env.possible_agents == AGENTS
    assert all(reward != 0.0 for reward in rewards)
    assert sum(rewards) == pytest.approx(info["alignment"] - base.reset(seed=7)[1]["alignment"])


def test_duplicate_picks_are_wasted():
    env = small_env()
    observations, _ = env.reset(seed=1)
    first, second = np.flatnonzero(observations["slot_0"]["action_mask"])[:2]
    _, rewards, _, _, infos = env.step({"slot_0": first, "slot_1": first, "slot_2": second})
    assert infos["slot_0"]["invalid_actions"] == 1
    assert infos["slot_0"]["num_queries"] == 3
    assert len(infos["slot_0"]["query"]) == 2
    assert infos["slot_0"]["expected_bits"][2] == 0.0
    pick = np.flatnonzero(infos["slot_0"]["action_mask"])[0]
    _, _, terminated, _, infos = env.step(dict.fromkeys(AGENTS, pick))
    assert infos["slot_1"]["invalid_actions"] == 1 + 2  # slot_0 asks, its two copies are wasted
    assert len(infos["slot_1"]["query"]) == 1 and all(terminated.values())


def test_bad_arguments_name_the_argument():
    with pytest.raises(ValueError, match="batch_size: .*b ≥ 2"):
        parallel_env(batch_size=1, **SMALL)
    with pytest.raises(TypeError, match="batch_size: expected an integer"):
        parallel_env(batch_size=2.0, **SMALL)
    with pytest.raises(ValueError, match="action_mode: .*'candidates'"):
        parallel_env(batch_size=3, action_mode="slates", **SMALL)
    with pytest.raises(ValueError, match="^max_episode_steps: .*budget"):  # was not applied
        parallel_env(batch_size=3, max_episode_steps=2, **SMALL)
    slates = gym.make("prefgym/Synthetic-v0", batch_size=3, action_mode="slates", **SMALL)
    with pytest.raises(ValueError, match="env: .*action_mode='candidates'"):
        BatchSlotsEnv(slates.unwrapped)
    with pytest.raises(ValueError, match="env.batch_size: .*b ≥ 2"):
        BatchSlotsEnv(gym.make("prefgym/Synthetic-v0", **SMALL).unwrapped)
    with pytest.raises(TypeError, match=r"env: expected a QuerySelectionEnv \(gym.make"):
        BatchSlotsEnv(gym.make("prefgym/Synthetic-v0", batch_size=3, **SMALL))
    env = small_env()
    with pytest.raises(RuntimeError, match="step: .*call reset"):
        env.step(dict.fromkeys(AGENTS, 0))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions: expected a dict with an action for each"):
        env.step({"slot_0": 0, "slot_1": 1})
    with pytest.raises(ValueError, match=r"actions\['slot_1'\]: expected a candidate index in "
                                         "0..15"):
        env.step({"slot_0": 0, "slot_1": 16, "slot_2": 2})
    with pytest.raises(ValueError, match=r"actions\['slot_0'\]: expected a candidate index"):
        env.step({"slot_0": True, "slot_1": 1, "slot_2": 2})  # not index 1
    with pytest.raises(ValueError, match="agent: expected one of slot_0, slot_1, slot_2"):
        env.observation_space("slot_3")
    with pytest.raises(TypeError, match="observation_space: expected a Dict with a 'slot'"):
        SlotPolicy(gym.make("prefgym/Synthetic-v0", **SMALL).observation_space,
                   gym.spaces.Discrete(16), lambda _: 3e-4)


def test_reset_options_reach_the_base_env_and_render_delegates():
    env = small_env(render_mode="ansi")
    weights = np.array([1.0, 0.0, 0.0, 0.0])
    env.reset(seed=0, options={"true_weights": weights})
    np.testing.assert_array_equal(env.env.user.weights, weights)
    assert env.render().startswith("queries 0/6")


def test_import_without_pettingzoo_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pettingzoo", None)
    monkeypatch.delitem(sys.modules, "prefgym.envs.batch_agents")
    with pytest.raises(ImportError, match=r"pip install 'prefgym\[pettingzoo\]'"):
        importlib.import_module("prefgym.envs.batch_agents")


def test_agents_vec_env_indexes_every_agent_and_resets_ended_copies():
    envs = AgentsVecEnv.make(num_copies=2, batch_size=3, **SMALL)
    assert envs.num_envs == 6
    envs.seed(5)
    observations = envs.reset()
    for copy in range(2):  # copy e is reset with seed 5 + e
        expected, _ = small_env().reset(seed=5 + copy)
        for slot, agent in enumerate(AGENTS):
            for name, value in expected[agent].items():
                np.testing.assert_array_equal(observations[name][3 * copy + slot], value)
    masks = get_action_masks(envs)
    assert masks.shape == (6, 16) and masks.dtype == bool
    np.testing.assert_array_equal(masks, observations["action_mask"].astype(bool))
    # Every agent of a copy picks the same candidate: two of each copy's three are wasted.
    actions = np.concatenate([np.flatnonzero(mask)[:1] for mask in masks])
    observations, rewards, dones, infos = envs.step(actions)
    assert not dones.any() and rewards.dtype == np.float32
    assert rewards[0] == rewards[1] == rewards[2] and rewards[3] == rewards[4] == rewards[5]
    assert [info["invalid_actions"] for info in infos] == [2] * 6
    observations, rewards, dones, infos = envs.step(np.zeros(6, dtype=np.int64))
    assert dones.all()
    for row, info in enumerate(infos):
        final = info["terminal_observation"]
        np.testing.assert_array_equal(final["slot"], np.eye(3)[row % 3])
        assert final["belief"][-1] == 1.0 and info["TimeLimit.truncated"] is False
    assert np.all(observations["belief"][:, -1] == 0.0)  # the next episodes' first views
    assert envs.get_attr("render_mode") == [None] * 6


def test_slot_policy_trains_saves_loads_and_acts_on_its_slots_head(tmp_path):
    envs = AgentsVecEnv.make(num_copies=2, batch_size=3, **SMALL)
    model = MaskablePPO(SlotPolicy, envs, n_steps=16, batch_size=32, n_epochs=2, seed=0,
                        device="cpu")
    model.learn(200)
    assert model.num_timesteps >= 200 and model.policy.heads == 3
    model.save(tmp_path / "slots.zip")
    loaded = MaskablePPO.load(tmp_path / "slots.zip", device="cpu")
    assert isinstance(loaded.policy, SlotPolicy) and loaded.policy.heads == 3
    for name, value in model.policy.state_dict().items():
        torch.testing.assert_close(loaded.policy.state_dict()[name], value, rtol=0, atol=0)
    envs.seed(11)
    observation = {name: value[0] for name, value in envs.reset().items()}
    heads = loaded.policy.candidate_logits(observation)
    assert heads.shape == (3, 16) and np.ptp(heads, axis=0).max() > 1e-4  # heads differ
    actions = torch.arange(16)
    for slot in range(3):
        view = {**observation, "slot": np.eye(3, dtype=np.float32)[slot]}
        tensors, _ = loaded.policy.obs_to_tensor(
            {name: np.repeat(value[None], 16, axis=0) for name, value in view.items()})
        with torch.no_grad():
            distribution = loaded.policy.get_distribution(tensors).distribution
            _, log_prob, _ = loaded.policy.evaluate_actions(tensors, actions)
        expected = torch.log_softmax(torch.as_tensor(heads[slot]), dim=0)
        torch.testing.assert_close(distribution.logits[0], expected)
        torch.testing.assert_close(log_prob, expected)


def test_agents_vec_env_reports_each_copys_episode_once_for_sb3s_logger():
    # progress.csv had no rollout/ep_rew_mean for agents training: no info carried "episode"
    envs = AgentsVecEnv.make(num_copies=2, batch_size=3, **SMALL)
    envs.seed(0)
    envs.reset()
    returns, steps = np.zeros(2), 0
    while True:
        masks = get_action_masks(envs)
        _, rewards, dones, infos = envs.step(np.array([np.flatnonzero(m)[i % 3]
                                                       for i, m in enumerate(masks)]))
        returns += rewards[::3]
        steps += 1
        if dones.any():
            break
    assert dones.all() and steps == 2  # 3 queries a step, a budget of 6
    episodes = [info.get("episode") for info in infos]
    assert [episode is not None for episode in episodes] == [True, False, False] * 2
    for copy in range(2):
        episode = episodes[3 * copy]
        assert episode["l"] == steps and episode["t"] >= 0.0
        assert episode["r"] == pytest.approx(returns[copy], rel=1e-6)  # float32 rewards
    _, _, dones, infos = envs.step(np.zeros(6, dtype=np.int64))
    assert not dones.any() and not any("episode" in info for info in infos)


@pytest.mark.parametrize("env_id", ["prefgym/Nope-v0", None, 5])
def test_parallel_env_names_an_unknown_env_id(env_id):
    # 'prefgym/Nope-v0' was Gymnasium's NameNotFound, None its "Expected id to be a string"
    with pytest.raises(ValueError, match=r"^env_id: unknown id"):
        parallel_env(env_id, 2)


@pytest.mark.parametrize("seed, error", [("x", TypeError), (True, TypeError), (-1, ValueError)])
def test_agents_vec_env_seed_names_a_bad_seed(seed, error):
    # "x" was a bare TypeError at seed + e, True was seed 1
    envs = AgentsVecEnv.make(num_copies=2, batch_size=3, **SMALL)
    with pytest.raises(error, match=r"^seed: expected an int ≥ 0 or None"):
        envs.seed(seed)


@pytest.mark.parametrize("count", [5, 7])
def test_agents_vec_env_step_names_a_wrong_number_of_actions(count):
    # numpy's "cannot reshape array of size 5 into shape (2,3)" named nothing
    envs = AgentsVecEnv.make(num_copies=2, batch_size=3, **SMALL)
    envs.seed(0)
    envs.reset()
    with pytest.raises(ValueError, match=r"^actions: expected 6 actions \(one per index\), "
                                         rf"got an array of shape \({count},\)"):
        envs.step_async(np.zeros(count, dtype=np.int64))


@pytest.mark.parametrize("indices, error", [(6, ValueError), ("a", TypeError)])
def test_agents_vec_env_names_indices_not_of_its_agents(indices, error):
    # 6 was a list's "index out of range", "a" "unsupported operand type(s) for //"
    envs = AgentsVecEnv.make(num_copies=2, batch_size=3, **SMALL)
    with pytest.raises(error, match=r"^indices: expected "):
        envs.get_attr("agents", indices=indices)


def test_agents_vec_env_names_an_attribute_name_that_is_not_a_str():
    # getattr's "attribute name must be string, not 'int'", naming no argument
    envs = AgentsVecEnv.make(num_copies=2, batch_size=3, **SMALL)
    for call in (envs.get_attr, lambda name: envs.set_attr(name, 1)):
        with pytest.raises(TypeError, match=r"^attr_name: expected a name \(a str\), got int$"):
            call(3)
    with pytest.raises(TypeError, match=r"^method_name: expected a name \(a str\), got int$"):
        envs.env_method(3)
    assert envs.get_attr("render_mode", indices=[0]) == [None]
