"""The native vector env: the same episodes as E single envs, its spaces and seeding, the
stacked pieces it is made of, its refusals, and MaskablePPO training through the adapter."""

from __future__ import annotations

import math
import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import prefgym as pg
from prefgym.belief_stack import ParticleStack
from prefgym.beliefs import mean_directions
from prefgym.candidates import draw_candidates, slate_keys
from prefgym.envs import QuerySelectionVectorEnv, env_ids
from prefgym.envs.candidate_draws import draw_candidate_stack
from prefgym.envs.philox import first_uniforms
from prefgym.metrics import alignments

ID = "prefgym/Synthetic-v0"


def native(num_envs, mode=AutoresetMode.NEXT_STEP, env_id=ID, **options):
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=mode, **options)


def reference(num_envs, mode=AutoresetMode.NEXT_STEP, env_id=ID, **options):
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **options)


def assert_same(a, b, where="") -> None:
    """Equal structure, keys, dtypes and values — exactly (floats included)."""
    if isinstance(a, dict):
        assert set(a) == set(b), (where, set(a) ^ set(b))
        for key in a:
            assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), (where, a, b)
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif a is None or isinstance(a, str):
        assert a == b, (where, a, b)
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, (where, a.dtype, b.dtype)
        np.testing.assert_array_equal(a, b, err_msg=where)


def actions_for(envs, rng, wasteful=0.1):
    """Random actions in the space: mostly legal candidates, sometimes any index."""
    env = envs.unwrapped
    if env.action_mode == "slates":  # wasted: a repeated member, or the first slate again
        actions = np.stack([envs.single_action_space.sample() for _ in range(env.num_envs)])
        size = env.query_type.size
        for row in np.flatnonzero(rng.random(env.num_envs) < wasteful):
            actions[row, -1] = actions[row, 0] if rng.random() < 0.5 else actions[row, -1]
            actions[row, -size:] = actions[row, :size] if rng.random() < 0.5 else \
                actions[row, -size:]
        return actions
    count = env.num_candidates
    masks = env.action_masks().reshape(env.num_envs, env.batch_size, count)
    picks = (rng.random(masks.shape) * masks).argmax(axis=2)
    wasted = rng.random(picks.shape) < wasteful
    picks[wasted] = rng.integers(count, size=int(wasted.sum()))
    return picks[:, 0] if env.batch_size == 1 else picks


CASES = [
    {"budget": 6},
    {"budget": 5, "query_type": "weak", "reward": "info_gain"},
    {"budget": 4, "query_type": "ranking", "query_size": 3},
    {"budget": 7, "batch_size": 3, "num_samples": 60},
    {"budget": 8, "num_candidates": None, "pool_size": 12},
    {"budget": 5, "action_mode": "slates", "batch_size": 2},
    {"budget": 10, "num_samples": 50, "beta": 2.5, "pool_size": 40, "num_candidates": 20},
    {"budget": 5, "reward": "ranking"},
    {"budget": 6, "measure_ranking": False},
]


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP],
                         ids=lambda m: m.value)
@pytest.mark.parametrize("options", CASES, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_the_same_episodes_as_separate_single_envs(options, mode):
    envs, singles = native(3, mode, **options), reference(3, mode, **options)
    assert_same(envs.reset(seed=4), singles.reset(seed=4), "reset")
    rng = np.random.default_rng(0)
    envs.single_action_space.seed(0)
    ended = wasted = 0
    for step in range(2 * options["budget"] + 3):  # two episodes and autoresets
        actions = actions_for(envs, rng, wasteful=0.3)
        result, expected = envs.step(actions), singles.step(actions)
        assert_same(result, expected, f"step {step}")
        ended += int(result[2].sum())
        wasted = max(wasted, int(result[4]["invalid_actions"].max()))
    assert ended >= 6  # every env ended at least twice
    if "batch_size" in options or options.get("num_candidates", 64) is None:
        assert wasted > 0  # masked candidates, repeats and repeated slates were met
    envs.close()
    singles.close()


def test_the_default_env_over_whole_episodes():
    envs, singles = native(4, budget=30), reference(4, budget=30)
    assert_same(envs.reset(seed=[3, 1, 4, 1]), singles.reset(seed=[3, 1, 4, 1]))
    rng = np.random.default_rng(1)
    for step in range(62):
        actions = actions_for(envs, rng)
        assert_same(envs.step(actions), singles.step(actions), f"step {step}")


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP],
                         ids=lambda m: m.value)
@pytest.mark.parametrize(("limit", "batch_size"), [(3, 1), (5, 1), (2, 2)])
def test_max_episode_steps_truncates_as_a_time_limit_does(limit, batch_size, mode):
    # make_vec passes max_episode_steps to the vector entry point (sync mode: a TimeLimit
    # on each env); the budget of 5 queries ends the episode too when the limit's steps
    # spend it (5 steps of 1 query), and not before (3 steps of 1, 2 steps of 2)
    options = {"budget": 5, "batch_size": batch_size, "max_episode_steps": limit}
    envs, singles = native(3, mode, **options), reference(3, mode, **options)
    assert envs.spec.kwargs["max_episode_steps"] == limit  # so the spec makes it again
    assert_same(envs.reset(seed=2), singles.reset(seed=2), "reset")
    rng = np.random.default_rng(0)
    truncated = terminated = 0
    for step in range(2 * limit + 1):  # two episodes (and an autoreset step)
        actions = actions_for(envs, rng)
        result = envs.step(actions)
        assert_same(result, singles.step(actions), f"step {step}")
        terminated += int(result[2].sum())
        truncated += int(result[3].sum())
    assert truncated == 6  # every env, at the limit, twice
    assert terminated == (6 if limit * batch_size >= 5 else 0)
    envs.close()
    singles.close()


def test_reset_mask_resets_only_those_envs():
    envs, singles = native(3, budget=5), reference(3, budget=5)
    assert_same(envs.reset(seed=0), singles.reset(seed=0))
    rng = np.random.default_rng(2)
    for _ in range(2):
        actions = actions_for(envs, rng)
        assert_same(envs.step(actions), singles.step(actions))
    mask = np.array([False, True, False])
    assert_same(envs.reset(seed=[None, 9, None], options={"reset_mask": mask}),
                singles.reset(seed=[None, 9, None], options={"reset_mask": mask.copy()}))
    actions = actions_for(envs, rng)
    assert_same(envs.step(actions), singles.step(actions))


def test_spaces_metadata_and_returned_data():
    envs = native(5, AutoresetMode.SAME_STEP, budget=3)
    single = gym.make(ID, budget=3)
    env = envs.unwrapped
    assert isinstance(env, QuerySelectionVectorEnv) and env.num_envs == 5
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert native(2).metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space == gym.spaces.Discrete(64)
    assert envs.observation_space == batch_space(single.observation_space, 5)
    assert envs.action_space == gym.spaces.MultiDiscrete([64] * 5)
    obs, info = envs.reset(seed=0)
    assert envs.observation_space.contains(obs) and obs["candidates"].shape == (5, 64, 2, 4)
    assert env.action_masks().shape == (5, 64) and info["_alignment"].all()
    kept = {name: part.copy() for name, part in obs.items()}
    for _ in range(3):
        result = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(result[0])
        assert result[1].dtype == np.float64 and result[2].dtype == result[3].dtype == bool
    assert result[2].all() and result[4]["_final_obs"].all()  # episodes of 3 queries
    assert all(single.observation_space.contains(o) for o in result[4]["final_obs"])
    assert_same(obs, kept)  # later steps never write into arrays already returned
    envs.close()
    assert env.closed


def test_batch_actions_and_slate_mode_spaces():
    envs = native(2, batch_size=3)
    assert envs.single_action_space == gym.spaces.MultiDiscrete([64] * 3)
    assert envs.action_space == batch_space(envs.single_action_space, 2)  # as sync's: a Box
    assert envs.unwrapped.action_masks().shape == (2, 192)
    slates = native(2, action_mode="slates", query_size=3)
    assert slates.single_action_space == gym.spaces.MultiDiscrete([200] * 3)
    assert set(slates.single_observation_space) == {"belief"}
    slates.reset(seed=0)
    assert slates.unwrapped.action_masks().shape == (2, 600)


def test_seeding():
    first, again, other = native(2, budget=4), native(2, budget=4), native(2, budget=4)
    a, b = first.reset(seed=5), again.reset(seed=[5, 6])
    assert_same(a, b)
    assert not np.array_equal(other.reset(seed=6)[0]["candidates"][0], a[0]["candidates"][0])
    actions = np.array([1, 2])
    assert_same(first.step(actions), again.step(actions))
    unseeded = native(2, budget=4).reset()[0]
    assert unseeded["belief"].shape == (2, 16)


@pytest.mark.parametrize("env_id", env_ids())
def test_every_registered_id_has_the_native_vector_env(env_id):
    envs = native(2, env_id=env_id, budget=2, num_candidates=8)
    assert isinstance(envs.unwrapped, QuerySelectionVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)
    obs, reward, terminated, *_ = envs.step(np.array([0, 1]))
    assert envs.observation_space.contains(obs) and reward.shape == (2,)


@pytest.mark.parametrize(("options", "name"), [
    ({"belief": "mcmc"}, "belief"), ({"learn_beta": True}, "learn_beta"),
    ({"num_demonstrations": 2}, "num_demonstrations"),
    ({"teacher": {"mistake_rate": 0.1}}, "teacher"), ({"resample_pool": True}, "resample_pool"),
    ({"candidate_search": True}, "candidate_search"),
    ({"focus_candidates": 50}, "focus_candidates"),
    ({"render_mode": "ansi"}, "render_mode"), ({"autoreset_mode": "Sometimes"}, "autoreset_mode"),
    ({"budget": 0}, "budget"), ({"max_episode_steps": 0}, "max_episode_steps"),
])
def test_unsupported_options_are_refused_by_name(options, name):
    with pytest.raises(ValueError, match=f"^{name}: "):
        QuerySelectionVectorEnv(2, **options)


def test_bad_reset_and_step_arguments_are_refused():
    env = QuerySelectionVectorEnv(2, budget=3)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0, 0]))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="true_weights"):
        env.reset(options={"true_weights": np.ones(4)})
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([True, False])})  # not every env yet
    env.reset(seed=0)
    for bad in (np.array([0, 64]), np.array([0]), np.array([0.5, 1.0])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


def test_stacked_candidate_draws_are_draw_candidates_row_by_row():
    # (20, 2, 120): most of the 190 pairs, listed; (14, 8, 30): K distinct members per draw
    for pool_size, size, num in [(200, 2, 64), (20, 2, 64), (12, 2, 64), (9, 3, 30), (30, 3, 5),
                                 (20, 2, 120), (14, 8, 30)]:
        total = math.comb(pool_size, size)
        keys_rng = np.random.default_rng(pool_size)
        asked = np.full((6, 12), -1, dtype=np.int64)
        for row in range(1, 6):
            slates = np.sort(np.stack([keys_rng.choice(pool_size, size, replace=False)
                                       for _ in range(2 * row)]), axis=1)
            keys = np.unique(slate_keys(slates, pool_size))
            asked[row, : keys.size] = keys
        rngs = [np.random.default_rng([pool_size, row]) for row in range(6)]
        twins = [np.random.default_rng([pool_size, row]) for row in range(6)]
        slates, mask = draw_candidate_stack(pool_size, size, num, rngs, asked)
        assert slates.shape == (6, num, size)
        for row in range(6):
            expected = draw_candidates(pool_size, size, num, twins[row],
                                       asked[row][asked[row] >= 0])
            assert mask[row].sum() == len(expected) == min(num, total - (asked[row] >= 0).sum())
            np.testing.assert_array_equal(slates[row, : len(expected)], expected)
            assert rngs[row].random() == twins[row].random()  # the streams moved alike


def test_first_uniforms_are_numpys_philox_streams():
    rng = np.random.default_rng(0)
    keys = rng.integers(0, 2**63, size=(50, 2), dtype=np.uint64) * np.uint64(2) + np.uint64(1)
    steps = rng.integers(0, 2**40, size=50).astype(np.uint64)
    expected = [np.random.Generator(np.random.Philox(
        key=key, counter=np.array([0, step, 0, 0], dtype=np.uint64))).random()
        for key, step in zip(keys, steps, strict=True)]
    np.testing.assert_array_equal(first_uniforms(keys, steps), expected)
    streams = pg.Streams.spawn(3)
    drawn = [streams.answer_generator().random() for _ in range(4)]
    np.testing.assert_array_equal(
        first_uniforms(np.tile(streams.answer_key, (4, 1)), np.arange(4, dtype=np.uint64)),
        drawn)


@pytest.mark.parametrize("kind", [pg.Preference(2), pg.WeakComparison(), pg.FullRanking(3)],
                         ids=repr)
def test_particle_stack_is_particle_beliefs_side_by_side(kind):
    rng = np.random.default_rng(0)
    pool = pg.TrajectorySet(rng.standard_normal((30, 3)))
    beliefs = [pg.ParticleBelief(3, 80, beta=1.7, rng=np.random.default_rng(i)) for i in range(3)]
    stack = ParticleStack(3, 3, 80, kind, 12, beta=1.7, delta=1.0)
    stack.reset([0, 1, 2], [np.random.default_rng(i) for i in range(3)])
    truths, resampled = np.eye(3), 0
    for step in range(12):
        rows = np.array([row for row in range(3) if (step + row) % 4])  # rows skip some steps
        slates = np.stack([rng.choice(30, kind.size, replace=False) for _ in rows])
        responses = rng.integers(kind.num_responses, size=len(rows))
        features = pool.features[slates]
        log_probs = stack.log_likelihoods(features, rows)
        bits = pg.acquisition.mutual_information(log_probs, stack.weights[rows])
        for i, row in enumerate(rows.tolist()):
            query = pg.Query.from_pool(kind, slates[i], pool)
            assert bits[i] == pg.acquisition.mutual_information(
                kind.log_likelihoods(beliefs[row].utilities(query.features).T)[None],
                beliefs[row].weights)[0]
            beliefs[row].update(query, kind.answer(int(responses[i])))
        stack.update(rows, features, responses, log_probs)
        resampled += sum(np.ptp(stack.weights[row]) == 0 for row in rows)  # weights reset
        for row, belief in enumerate(beliefs):
            np.testing.assert_array_equal(stack.samples[row], belief.samples)
            np.testing.assert_array_equal(stack.weights[row], belief.weights)
    np.testing.assert_array_equal(mean_directions(stack.samples, stack.weights),
                                  [belief.mean for belief in beliefs])
    expected = [pg.alignment(belief, truth) for belief, truth in zip(beliefs, truths, strict=True)]
    np.testing.assert_array_equal(alignments(stack.samples, stack.weights, truths), expected)
    assert resampled >= 3  # the moves were compared too


def test_draw_answers_is_generator_choice():
    from prefgym.users import draw_answers

    rng = np.random.default_rng(0)
    probabilities = rng.random((300, 6)) ** 3
    seeds = np.arange(300)
    expected = [np.random.default_rng(seed).choice(6, p=p / p.sum())
                for seed, p in zip(seeds, probabilities, strict=True)]
    uniforms = np.array([np.random.default_rng(seed).random() for seed in seeds])
    np.testing.assert_array_equal(draw_answers(probabilities, uniforms), expected)


def test_maskable_ppo_trains_through_the_sb3_adapter():
    pytest.importorskip("sb3_contrib")
    import torch
    from sb3_contrib import MaskablePPO

    from prefgym.learned.sb3_policy import CandidatePolicy
    from prefgym.learned.vec_env import VectorEnvAdapter

    torch.set_num_threads(1)
    with pytest.raises(ValueError, match="SAME_STEP"):
        VectorEnvAdapter(native(2))
    envs = VectorEnvAdapter.make(ID, num_envs=4, budget=5, num_candidates=16)
    model = MaskablePPO(CandidatePolicy, envs, n_steps=32, batch_size=64, n_epochs=2,
                        policy_kwargs={"hidden": 8}, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps == 256
    obs, ended = envs.reset(), 0
    for _ in range(10):
        masks = envs.action_masks()
        assert np.array_equal(np.stack(envs.env_method("action_masks")), masks)
        actions, _ = model.predict(obs, action_masks=masks)
        assert masks[np.arange(4), actions].all()
        obs, rewards, dones, infos = envs.step(actions)
        assert rewards.dtype == np.float32 and len(infos) == 4
        for info, done in zip(infos, dones, strict=True):
            assert ("terminal_observation" in info) == done
            ended += int(done)
    assert ended == 8  # episodes of 5 queries end together, twice in 10 steps
    envs.close()


def test_the_sb3_adapter_masks_a_sync_vector_env_of_several_kinds():
    # the kinds env has no native vector env; its sync one has no action_masks of its own,
    # and MaskablePPO refused it ("does not support action masking")
    pytest.importorskip("sb3_contrib")
    from gymnasium.vector import AutoresetMode
    from sb3_contrib import MaskablePPO

    from prefgym.learned.kind_policy import KindPolicy
    from prefgym.learned.vec_env import VectorEnvAdapter

    sync = gym.make_vec("prefgym/QueryKinds-v0", num_envs=2, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
                        pool_size=30, num_candidates=4, num_samples=50)
    envs = VectorEnvAdapter(sync)
    envs.reset()
    expected = np.stack([env.unwrapped.action_masks() for env in sync.envs])
    np.testing.assert_array_equal(envs.action_masks(), expected)
    np.testing.assert_array_equal(np.stack(envs.env_method("action_masks")), expected)
    assert envs.has_attr("action_masks")
    model = MaskablePPO(KindPolicy, envs, n_steps=8, batch_size=8, seed=0, device="cpu")
    model.learn(16)
    assert model.num_timesteps == 16
    envs.close()


def test_bad_seeds_reset_no_env():
    env = QuerySelectionVectorEnv(2, budget=5)
    env.reset(seed=0)
    env.step(np.array([0, 0]))
    weights = env.true_weights.copy()
    for seed, error in (([1, -1], ValueError), (2.5, TypeError), (True, TypeError),
                        ([1, "a"], TypeError), ([1, 2, 3], ValueError)):
        with pytest.raises(error, match="^seed: "):
            env.reset(seed=seed)  # [1, -1] gave env 0 a new person and kept its belief
    np.testing.assert_array_equal(env.true_weights, weights)
    assert env.num_queries.tolist() == [1, 1]


@pytest.mark.parametrize("seed", [1.5, True, "x", np.float64(2.0), -1])
def test_a_bad_seed_raises_the_single_envs_error(seed):
    # a list with 1.5 or True in it was a ValueError, where the single env's is a TypeError
    single = pg.QuerySelectionEnv("synthetic", budget=3)
    with pytest.raises((TypeError, ValueError)) as expected:
        single.reset(seed=seed)
    vector = QuerySelectionVectorEnv(2, budget=3)
    with pytest.raises(expected.type) as in_list:
        vector.reset(seed=[0, seed])
    assert str(in_list.value) == str(expected.value)
    with pytest.raises(expected.type, match="^seed: "):
        vector.reset(seed=seed)


def test_numpy_integer_seeds_in_a_list_seed_their_envs():
    # [None, np.int64(5)] passed the check, gave env 0 a new person, then Gymnasium's
    # seeding refused the numpy integer: env 0 was left half reset
    env, expected = QuerySelectionVectorEnv(2, budget=5), QuerySelectionVectorEnv(2, budget=5)
    env.reset(seed=0)
    env.step(np.array([0, 0]))
    expected.reset(seed=0)
    expected.step(np.array([0, 0]))
    assert_same(env.reset(seed=[None, np.int64(5)]), expected.reset(seed=[None, 5]))
    assert env.num_queries.tolist() == [0, 0]
    np.testing.assert_array_equal(env.true_weights, expected.true_weights)


def test_the_sb3_adapter_resets_with_the_options_set():
    # set_options was stored by SB3's VecEnv and never passed on: the people were drawn
    pytest.importorskip("stable_baselines3")
    from prefgym.learned.vec_env import VectorEnvAdapter

    sync = reference(2, AutoresetMode.SAME_STEP, budget=3)
    envs = VectorEnvAdapter(sync)
    truth = np.array([0.0, 1.0, 0.0, 0.0])
    envs.set_options({"true_weights": truth})
    envs.reset()
    for env in sync.envs:
        np.testing.assert_array_equal(env.unwrapped.user.weights, truth)
    envs.reset()  # options are for the next reset only, as in SB3's vec envs
    assert not any(np.array_equal(env.unwrapped.user.weights, truth) for env in sync.envs)
    with pytest.raises(TypeError, match="options"):
        envs.set_options([{"true_weights": truth}, {}])


@pytest.mark.parametrize("vectorization", ["native", "sync"])
def test_the_sb3_adapter_gives_the_last_info_of_an_ended_episode(vectorization):
    # an ended env's info was its next episode's reset info (num_queries 0, no held-out
    # accuracy), where SB3's vec envs give the episode's last info
    pytest.importorskip("stable_baselines3")
    from prefgym.learned.vec_env import VectorEnvAdapter

    make = native if vectorization == "native" else reference
    envs = VectorEnvAdapter(make(2, AutoresetMode.SAME_STEP, budget=3))
    singles = [gym.make(ID, budget=3) for _ in range(2)]
    envs.seed(0)
    envs.reset()
    starts = [single.reset(seed=seed)[1] for seed, single in enumerate(singles)]
    for _ in range(3):
        *_, dones, infos = envs.step(np.array([0, 1]))
        last = [single.step(action)[4] for action, single in zip((0, 1), singles, strict=True)]
    assert dones.all()
    for info, expected in zip(infos, last, strict=True):
        assert info["num_queries"] == 3 and info["invalid_actions"] == 0
        assert info["heldout_accuracy"] == expected["heldout_accuracy"]
        assert info["alignment"] == expected["alignment"] and info["query"] == expected["query"]
        assert "terminal_observation" in info and info["TimeLimit.truncated"] is False
    for info, single in zip(envs.reset_infos, singles, strict=True):
        assert info["num_queries"] == 0 and info["alignment"] == single.reset()[1]["alignment"]
    assert starts[0]["alignment"] != envs.reset_infos[0]["alignment"]  # a new episode


@pytest.mark.parametrize("vectorization", ["native", "sync"])
def test_the_sb3_adapter_splits_the_infos_of_gymnasiums_episode_statistics(vectorization):
    # a dict info (the vector RecordEpisodeStatistics' "episode", with no masks of its own
    # keys; a single env's, batched by the sync env) was indexed by env: a KeyError
    pytest.importorskip("stable_baselines3")
    from gymnasium.wrappers import RecordEpisodeStatistics
    from gymnasium.wrappers.vector import RecordEpisodeStatistics as RecordVectorStatistics

    from prefgym.learned.vec_env import VectorEnvAdapter

    envs = VectorEnvAdapter(
        RecordVectorStatistics(native(2, AutoresetMode.SAME_STEP, budget=2))
        if vectorization == "native" else
        gym.make_vec(ID, num_envs=2, vectorization_mode="sync", budget=2,
                     vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
                     wrappers=[RecordEpisodeStatistics]))
    envs.seed(0)
    envs.reset()
    returns = np.zeros(2)
    for step in range(2):
        *_, rewards, dones, infos = envs.step(np.array([0, 1]))
        returns += rewards
        assert dones.all() == (step == 1)
        assert all(("episode" in info) == (step == 1) for info in infos)
    for info, total in zip(infos, returns, strict=True):
        assert info["episode"]["l"] == 2 and info["num_queries"] == 2
        assert info["episode"]["r"] == pytest.approx(total)


@pytest.mark.parametrize("vectorization", ["native", "sync"])
@pytest.mark.parametrize("actions", [[0], [0, 1, 2], [[0], [1]], 0])
def test_the_sb3_adapter_names_actions_not_one_per_env(vectorization, actions):
    # a sync vector env's was zip's "argument 2 is longer than argument 1" (or "Unable to
    # iterate"), the native env's named its own "action"
    pytest.importorskip("stable_baselines3")
    from prefgym.learned.vec_env import VectorEnvAdapter

    make = native if vectorization == "native" else reference
    envs = VectorEnvAdapter(make(2, AutoresetMode.SAME_STEP, budget=3))
    envs.seed(0)
    envs.reset()
    shape = re.escape(str(np.shape(actions)))
    with pytest.raises(ValueError, match=r"^actions: expected 2 actions \(one per index\), "
                                         rf"got an array of shape {shape}$"):
        envs.step_async(actions)
    batched = VectorEnvAdapter(make(2, AutoresetMode.SAME_STEP, budget=3, batch_size=2))
    with pytest.raises(ValueError, match=r"^actions: expected 2 actions of shape \(2,\)"):
        batched.step_async(np.zeros((2, 3), dtype=np.int64))


@pytest.mark.parametrize("seed, error", [("x", TypeError), (True, TypeError), (-1, ValueError)])
def test_the_sb3_adapter_seed_names_a_bad_seed(seed, error):
    # "x" was a bare TypeError at seed + e, True was seed 1, -1 seeds -1 and 0
    pytest.importorskip("stable_baselines3")
    from prefgym.learned.vec_env import VectorEnvAdapter

    envs = VectorEnvAdapter(native(2, AutoresetMode.SAME_STEP, budget=3))
    with pytest.raises(error, match=r"^seed: expected an int ≥ 0 or None"):
        envs.seed(seed)
    assert envs.seed(np.int64(4)) == [4, 5]


@pytest.mark.parametrize("indices, error", [(7, ValueError), ([0, -3], ValueError),
                                            ("a", TypeError), ([0, 1.0], TypeError)])
def test_the_sb3_adapter_names_indices_not_of_its_envs(indices, error):
    # 7 was numpy's IndexError at env_method("action_masks") and taken by get_attr, as was
    # "a" (one index, "a")
    pytest.importorskip("stable_baselines3")
    from prefgym.learned.vec_env import VectorEnvAdapter

    envs = VectorEnvAdapter(native(2, AutoresetMode.SAME_STEP, budget=3))
    envs.reset()
    with pytest.raises(error, match=r"^indices: expected "):
        envs.env_method("action_masks", indices=indices)
    with pytest.raises(error, match=r"^indices: expected "):
        envs.get_attr("num_envs", indices=indices)
    np.testing.assert_array_equal(envs.env_method("action_masks", indices=[-1])[0],
                                  envs.action_masks()[1])


@pytest.mark.parametrize("name", [3, None, b"num_envs"])
def test_the_sb3_adapter_names_an_attribute_name_that_is_not_a_str(name):
    # getattr's "attribute name must be string, not 'int'", naming no argument
    pytest.importorskip("stable_baselines3")
    from prefgym.learned.vec_env import VectorEnvAdapter

    envs = VectorEnvAdapter(native(2, AutoresetMode.SAME_STEP, budget=3))
    got = type(name).__name__
    for call in (envs.get_attr, envs.has_attr, lambda name: envs.set_attr(name, 1)):
        with pytest.raises(TypeError, match=rf"^attr_name: expected a name \(a str\), got {got}$"):
            call(name)
    with pytest.raises(TypeError, match=rf"^method_name: expected a name \(a str\), got {got}$"):
        envs.env_method(name)
    assert envs.get_attr("num_envs") == [2, 2] and envs.has_attr("action_masks")


@pytest.mark.parametrize("vectorization", ["native", "sync"])
def test_the_sb3_adapter_steps_only_after_step_async(vectorization):
    # the vector env was stepped with None ("expected integers, got None" natively, "Unable
    # to iterate" in a sync one), and a second step_wait stepped the last actions again
    pytest.importorskip("stable_baselines3")
    from prefgym.learned.vec_env import VectorEnvAdapter

    make = native if vectorization == "native" else reference
    envs = VectorEnvAdapter(make(2, AutoresetMode.SAME_STEP, budget=3))
    envs.reset()
    with pytest.raises(RuntimeError, match=r"^step_wait: call step_async\(actions\) first"):
        envs.step_wait()
    envs.step_async(np.array([0, 1]))
    envs.step_wait()
    with pytest.raises(RuntimeError, match=r"^step_wait: call step_async\(actions\) first"):
        envs.step_wait()
