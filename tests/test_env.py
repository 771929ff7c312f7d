"""QuerySelectionEnv: the Gymnasium contract, masks, determinism and the live objects."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import prefgym as pg
from prefgym.envs import QuerySelectionEnv, env_ids
from prefgym.search import utility_variances


def checked(env: gym.Env) -> None:
    """check_env with every warning turned into a failure."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped if hasattr(env, "unwrapped") else env, skip_render_check=False)


@pytest.mark.parametrize("env_id", env_ids())
def test_every_registered_id_passes_the_checker(env_id):
    env = gym.make(env_id, budget=5)
    checked(env)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.trajectories.dim == obs["candidates"].shape[2]


COMBINATIONS = [
    {},
    {"query_type": "preference", "query_size": 3},
    {"query_type": "weak"},
    {"query_type": "ranking", "query_size": 3},
    {"batch_size": 4},
    {"batch_size": 3, "query_type": "weak"},
    {"reward": "info_gain"},
    {"reward": "info_gain", "batch_size": 2, "query_type": "ranking", "query_size": 3},
    {"belief": "mcmc", "num_samples": 50},
    {"num_demonstrations": 3},
    {"num_candidates": None, "pool_size": 12},
    {"resample_pool": True},
    {"learn_beta": True},
    {"teacher": {"mistake_rate": 0.1, "skip_below": -1.0}},
    {"action_mode": "slates"},
    {"action_mode": "slates", "batch_size": 3, "query_type": "ranking", "query_size": 3},
    {"action_mode": "slates", "reward": "info_gain", "belief": "mcmc", "num_samples": 50},
    {"candidate_search": True, "batch_size": 2, "query_size": 3},
    {"candidate_search": True, "query_type": "weak", "belief": "mcmc", "num_samples": 50},
    {"focus_candidates": 12, "batch_size": 2, "query_size": 3},
    {"focus_candidates": 30, "query_type": "weak", "belief": "mcmc", "num_samples": 50},
]


@pytest.mark.parametrize("options", COMBINATIONS, ids=lambda o: ",".join(map(str, o.items())))
def test_option_combinations_pass_the_checker(options):
    env = gym.make("prefgym/Synthetic-v0", budget=6, render_mode="ansi", **options)
    checked(env)
    obs, info = env.reset(seed=3)
    total, bits, done = 0.0, 0.0, False
    initial = info["alignment"]
    while not done:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        total += reward
        bits += sum(info["expected_bits"])
        done = terminated or truncated
    assert info["num_queries"] == 6 and not truncated
    assert "queries 6/6" in env.render()
    if env.unwrapped.reward_mode == "alignment":
        assert total == pytest.approx(info["alignment"] - initial)
    else:
        assert total == pytest.approx(bits) and total > 0


def test_spaces_and_observation_contents():
    env = QuerySelectionEnv("synthetic", num_candidates=16, budget=3)
    assert env.action_space == gym.spaces.Discrete(16)
    obs, info = env.reset(seed=1)
    assert obs["belief"].shape == (4 + 10 + 2,)
    assert obs["candidates"].shape == (16, 2, 4) and obs["candidates"].dtype == np.float32
    np.testing.assert_allclose(obs["candidates"],
                               env.trajectories.features[env.candidate_slates], rtol=1e-6)
    np.testing.assert_allclose(obs["belief"][:4], env.belief.mean, atol=1e-6)
    assert obs["belief"][-1] == 0.0 and obs["belief"][-2] == pytest.approx(1.0)
    np.testing.assert_array_equal(obs["action_mask"], info["action_mask"])
    np.testing.assert_array_equal(env.action_masks(), obs["action_mask"].astype(bool))
    batched = QuerySelectionEnv("synthetic", num_candidates=16, batch_size=3)
    assert batched.action_space == gym.spaces.MultiDiscrete([16, 16, 16])
    batched.reset(seed=0)
    assert batched.action_masks().shape == (48,)


def test_step_asks_the_chosen_candidate_and_updates_the_belief():
    env = QuerySelectionEnv("synthetic", budget=3)
    env.reset(seed=2, options={"true_weights": [1.0, 0.0, 0.0, 0.0]})
    np.testing.assert_allclose(env.user.weights, [1, 0, 0, 0])
    slate = tuple(env.candidate_slates[5])
    _, reward, terminated, _, info = env.step(5)
    assert info["query"] == [slate] and len(info["answer"]) == 1
    assert env.belief.history[0][0].slate == slate
    assert env.belief.history[0][1] == info["answer"][0]
    assert info["num_queries"] == 1 and not terminated
    assert info["alignment"] == pytest.approx(pg.alignment(env.belief, [1, 0, 0, 0]))
    # The asked slate is never offered again.
    offered = env.candidate_slates[env.candidate_mask == 1]
    keys = {tuple(sorted(s)) for s in offered.tolist()}
    assert tuple(sorted(slate)) not in keys


def test_info_gain_reward_is_the_expected_information():
    env = QuerySelectionEnv("synthetic", reward="info_gain", budget=2)
    env.reset(seed=4)
    query = pg.Query.from_pool(env.query_type, env.candidate_slates[0], env.trajectories)
    utilities = env.belief.samples @ query.features.T
    log_probs = query.query_type.log_likelihoods(utilities)[None]
    expected = pg.acquisition.mutual_information(log_probs, env.belief.weights)[0]
    _, reward, *_ = env.step(0)
    assert reward == pytest.approx(expected) and reward > 0


def test_masked_padded_and_repeated_actions_are_counted_not_crashes():
    env = QuerySelectionEnv("synthetic", pool_size=4, num_candidates=None, budget=6,
                            batch_size=2)
    env.reset(seed=0)
    assert env.num_candidates == math.comb(4, 2)
    env.step([0, 0])  # one real query, one repeat
    assert env.invalid_actions == 1 and env.num_queries == 2
    assert env.candidate_mask[0] == 0
    env.step([0, 1])  # 0 is now masked
    assert env.invalid_actions == 2
    # Random candidates: when fewer than C unasked slates remain, the rest are padding.
    small = QuerySelectionEnv("synthetic", pool_size=4, num_candidates=6, budget=6)
    small.reset(seed=1)
    for _ in range(5):
        small.step(int(np.flatnonzero(small.candidate_mask)[0]))
    assert small.candidate_mask.sum() == 1
    padded = int(np.flatnonzero(small.candidate_mask == 0)[0])
    obs, _, terminated, _, info = small.step(padded)
    assert info["invalid_actions"] == 1 and terminated
    assert obs["candidates"][small.candidate_mask == 0].sum() == 0


def test_ask_outside_the_candidates_and_its_validation():
    env = QuerySelectionEnv("synthetic", budget=4, batch_size=2)
    env.reset(seed=0)
    _, _, _, _, info = env.ask([[10, 20], [30, 40]])
    assert info["query"] == [(10, 20), (30, 40)] and env.num_queries == 2
    for bad in ([[1, 1]], [[1, 2, 3]], [[0, 999]], [[1, 2]] * 3, [[0.5, 1.0]]):
        with pytest.raises(ValueError, match="slate"):
            env.ask(bad)
    assert env.num_queries == 2  # nothing was asked by the rejected calls
    with pytest.raises(ValueError, match=r"^slates: expected integer trajectory indices, got "
                                         r"float64 values \(\[\[0.0, 1.0\]\]\)$"):
        env.ask([[0.0, 1.0]])  # was "expected 1 to 2 slates of 2 …, got shape (1, 2)"
    with pytest.raises(ValueError, match=r"^slates: expected 1 to 2 slates of 2 trajectory "
                                         r"indices, got shape \(3, 2\)$"):
        env.ask([[1, 2]] * 3)
    single = QuerySelectionEnv("synthetic", budget=4)
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"^slates: expected 1 slate of 2 trajectory indices, "
                                         r"got shape \(2, 2\)$"):  # was "1 to 1 slates"
        single.ask([[1, 2], [3, 4]])


def test_same_seed_same_episode_different_seeds_differ():
    def episode(seed):
        env = gym.make("prefgym/Synthetic-v0", budget=8)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        trace = [obs["candidates"].copy()]
        for _ in range(8):
            obs, reward, *_rest, info = env.step(env.action_space.sample())
            trace += [obs["candidates"].copy(), np.array([reward]), np.array(info["answer"])]
        return trace

    first, again, other = episode(5), episode(5), episode(6)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(first, other, strict=True))


def test_pickle_round_trip_continues_identically():
    env = QuerySelectionEnv("synthetic", budget=10)
    env.reset(seed=9)
    env.step(3)
    clone = pickle.loads(pickle.dumps(env))
    for action in (1, 7, 2):
        a, b = env.step(action), clone.step(action)
        np.testing.assert_array_equal(a[0]["candidates"], b[0]["candidates"])
        assert a[1] == b[1] and a[4]["answer"] == b[4]["answer"]


@pytest.mark.parametrize("mode", ["sync", "async", "vector_entry_point"])
def test_make_vec(mode):
    envs = gym.make_vec("prefgym/Synthetic-v0", num_envs=4, vectorization_mode=mode, budget=3)
    obs, info = envs.reset(seed=0)
    assert obs["candidates"].shape == (4, 64, 2, 4)
    for _ in range(3):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert terminated.all() and reward.shape == (4,)
    envs.close()


def test_spec_round_trip_and_kwargs():
    env = gym.make("prefgym/Synthetic-v0", budget=7, query_type="weak")
    again = gym.make(env.spec)
    assert again.unwrapped.budget == 7 and isinstance(again.unwrapped.query_type,
                                                      pg.WeakComparison)
    # No TimeLimit: the budget ends every episode, so no second limit can disagree with it.
    assert gym.spec("prefgym/Synthetic-v0").max_episode_steps is None
    assert "TimeLimit" not in str(gym.make("prefgym/Synthetic-v0", budget=3))
    registered = {env_id: gym.spec(env_id) for env_id in env_ids()}
    pg.register_envs()  # idempotent: the existing specs are kept, not replaced
    assert all(gym.spec(env_id) is spec for env_id, spec in registered.items())


def test_wrapped_env_still_exposes_masks_and_live_objects():
    env = gym.make("prefgym/Synthetic-v0")
    env.reset(seed=0)
    assert env.get_wrapper_attr("action_masks")().shape == (64,)
    assert isinstance(env.unwrapped.belief, pg.ParticleBelief)
    assert isinstance(env.unwrapped.user, pg.SoftmaxUser)
    assert len(env.unwrapped.trajectories) == 200


def test_render_ansi():
    env = gym.make("prefgym/Synthetic-v0", render_mode="ansi")
    env.reset(seed=0)
    env.step(0)
    text = env.render()
    assert "queries 1/30" in text and "asked (" in text and "belief mean: f0=" in text


def test_trajectory_set_and_path_sources(tmp_path, rng):
    pool = pg.TrajectorySet(rng.standard_normal((30, 3)))
    env = QuerySelectionEnv(pool, num_candidates=10)
    env.reset(seed=0)
    assert env.observation_space["candidates"].shape == (10, 2, 3)
    path = pool.save(tmp_path / "pool.npz")
    from_file = QuerySelectionEnv(str(path))
    np.testing.assert_array_equal(from_file.trajectories.features, pool.features)


@pytest.mark.filterwarnings("ignore:.*render_mode")
@pytest.mark.parametrize(
    "options, error, name",
    [
        ({"query_type": "pairs"}, ValueError, "query_type"),
        ({"query_size": 300}, ValueError, "query_size"),
        ({"batch_size": 100}, ValueError, "batch_size"),
        ({"budget": 0}, ValueError, "budget"),
        ({"belief": "kalman"}, ValueError, "belief: .*particles, mcmc"),
        ({"reward": "regret"}, ValueError, "reward: .*alignment, ranking, info_gain"),
        ({"beta": 0}, ValueError, "beta"),
        ({"delta": -1.0}, ValueError, "delta"),
        ({"num_candidates": 0}, ValueError, "num_candidates"),
        ({"colour": "red"}, TypeError, "options: unknown \\['colour'\\]"),
        ({"render_mode": "depth_array"}, ValueError, "render_mode"),
        ({"candidate_search": True, "num_candidates": None, "pool_size": 20}, ValueError,
         "candidate_search: needs .*num_candidates"),
        ({"candidate_search": True, "action_mode": "slates"}, ValueError,
         "candidate_search: needs .*action_mode='slates'"),
        ({"candidate_search": "yes"}, TypeError, "candidate_search"),
        ({"focus_candidates": 2}, ValueError, "focus_candidates: expected more than K = 2"),
        ({"focus_candidates": 0}, ValueError, "focus_candidates"),
        ({"focus_candidates": 1.5}, TypeError, "focus_candidates"),
        ({"focus_candidates": 10_001}, ValueError,  # was 10,000, silently
         r"^focus_candidates: expected at most 10,000 \(the pool rows the belief's "
         r"uncertainty is judged on\), got 10,001$"),
        ({"num_demonstrations": 100_001}, ValueError,  # 10⁹ was drawn at reset, for hours
         r"^num_demonstrations: expected at most 100,000 per episode, got 100,001$"),
        ({"focus_candidates": 50, "action_mode": "slates"}, ValueError,
         "focus_candidates: needs .*action_mode='slates'"),
        ({"focus_candidates": 50, "candidate_search": True}, ValueError,
         "focus_candidates: .*choose one"),
    ],
)
def test_bad_options(options, error, name):
    with pytest.raises(error, match=name):
        gym.make("prefgym/Synthetic-v0", **options)


@pytest.mark.parametrize(
    "options, error, message",
    [({"budget": "x"}, TypeError, "^budget: expected an integer, got str"),
     ({"query_type": "pairs"}, ValueError, "^query_type: "),
     ({"num_samples": 0}, ValueError, "^num_samples: expected an integer ≥ 1, got 0$"),
     ({"beta": 0}, ValueError, "^beta: ")],
)
def test_options_that_need_no_pool_are_checked_before_it_is_made(monkeypatch, options, error,
                                                                 message):
    def made(*args):  # a bad budget waited for a pool of 10⁷ rows to be drawn first
        raise AssertionError("the pool was made before the options were checked")

    monkeypatch.setattr("prefgym.envs.query_env.resolve_trajectories", made)
    with pytest.raises(error, match=message):
        QuerySelectionEnv("synthetic", pool_size=10**7, **options)


def test_bad_trajectories():
    with pytest.raises(TypeError, match="trajectories"):
        QuerySelectionEnv(42)
    with pytest.raises(ValueError, match="^trajectories: no trajectory file at 'missing.npz'"):
        QuerySelectionEnv("missing.npz")
    with pytest.raises(ValueError, match="trajectories: every trajectory .* the same features"):
        QuerySelectionEnv(pg.TrajectorySet(np.ones((5, 3))))  # τ would be NaN: nothing to ask


class _ScriptedPerson:
    """A user with no known weights who always prefers the first trajectory shown."""

    def respond(self, query, rng):
        return 0


def test_a_user_without_weights_can_be_put_in_the_loop():
    env = QuerySelectionEnv("synthetic", reward="info_gain", budget=3)
    env.reset(seed=0, options={"user": _ScriptedPerson()})
    _, reward, _, _, info = env.step(0)
    assert info["answer"] == [0] and reward > 0
    # Nothing about the person's reward is known: no measure of it is reported.
    assert not {"alignment", "mean_cosine", "kendall_tau", "regret", "alignments"} & set(info)
    with pytest.raises(ValueError, match="info_gain"):
        QuerySelectionEnv("synthetic").reset(seed=0, options={"user": _ScriptedPerson()})
    with pytest.raises(TypeError, match="respond"):
        env.reset(seed=0, options={"user": object()})


def test_a_skipped_query_earns_no_information():
    env = QuerySelectionEnv("synthetic", reward="info_gain", budget=3,
                            teacher={"skip_below": 1e9})  # every slate is skipped
    env.reset(seed=0)
    _, reward, _, _, info = env.step(0)
    assert info["answer"] == [None] and env.belief.num_answers == 0
    assert reward == 0.0 and info["expected_bits"] == [0.0]
    # The same query answered is worth its expected information.
    answered = QuerySelectionEnv("synthetic", reward="info_gain", budget=3)
    answered.reset(seed=0)
    _, gain, _, _, info = answered.step(0)
    assert gain > 0.1 and info["expected_bits"] == [gain]


@pytest.mark.parametrize("make", [
    lambda: QuerySelectionEnv(pg.TrajectorySet(np.arange(10.0)[:, None])),
    lambda: QuerySelectionEnv("synthetic", dim=1),
    lambda: gym.make("prefgym/Synthetic-v0", dim=1),
])
def test_one_feature_is_refused_at_construction(make):
    with pytest.raises(ValueError, match="d ≥ 2|dim: expected an integer ≥ 2"):
        make()


@pytest.mark.parametrize("option", [{"dim": 3}, {"pool_size": 50}, {"pool_seed": 1},
                                    {"resample_pool": True}])
def test_synthetic_only_options_are_refused_on_other_pools(option):
    name = next(iter(option))
    with pytest.raises(ValueError, match=f"{name}: only for synthetic pools"):
        gym.make("prefgym/Driver-v0", **option)


@pytest.mark.parametrize("trajectories", [None, 3, np.ones((4, 2))])
def test_a_pool_of_the_wrong_type_is_named_not_the_synthetic_option_given_with_it(trajectories):
    # "pool_size: only for synthetic pools; this env's pool is None, ..." blamed pool_size
    with pytest.raises(TypeError, match=r"^trajectories: expected a TrajectorySet"):
        QuerySelectionEnv(trajectories, pool_size=50)


@pytest.mark.parametrize("trajectories, message", [
    ("x", r"^trajectories: 'x' is not a .npz file, a bundled pool"),
    ("missing.npz", r"^trajectories: no trajectory file at 'missing.npz'")])
def test_a_name_of_no_pool_is_named_not_the_synthetic_option_given_with_it(trajectories,
                                                                          message):
    # "pool_size: only for synthetic pools; this env's pool is 'x', which has its own size
    # and features" blamed pool_size, and called 'x' a pool
    with pytest.raises(ValueError, match=message):
        QuerySelectionEnv(trajectories, pool_size=50)


@pytest.mark.parametrize("reward", [0, "", [], False, np.array(["ranking"])])
def test_a_reward_that_is_not_none_or_a_reward_name_is_refused(reward):
    # 0, "" and [] were read as None (the default reward), silently; an array was numpy's
    # "truth value of an array ... is ambiguous"
    with pytest.raises(ValueError, match=r"^reward: unknown value"):
        QuerySelectionEnv(reward=reward)
    assert QuerySelectionEnv(reward=None).reward_mode == "alignment"


@pytest.mark.parametrize("mode", [np.array(["ansi"]), np.array([]), ["ansi"]])
def test_a_render_mode_that_is_not_a_str_is_named(mode):
    # an array was numpy's "truth value of an array ... is ambiguous"; a list "unhashable"
    with pytest.raises(ValueError, match=r"^render_mode: expected None, 'ansi' or 'rgb_array'"):
        QuerySelectionEnv(render_mode=mode)


def test_the_synthetic_ids_name_takes_the_synthetic_pool_options():
    # resolve_trajectories took the id as the synthetic pool, and the options check
    # refused its pool_size, dim, ... as "only for synthetic pools"
    env = QuerySelectionEnv("prefgym/Synthetic-v0", pool_size=50, dim=3, pool_seed=2)
    np.testing.assert_array_equal(env.trajectories.features,
                                  QuerySelectionEnv("synthetic", pool_size=50, dim=3,
                                                    pool_seed=2).trajectories.features)
    assert env.trajectories.features.shape == (50, 3)


@pytest.mark.parametrize("arguments, error, message", [
    ({"pool_size": 2.5}, TypeError, "^pool_size: expected an integer"),  # numpy's TypeError
    ({"pool_size": -1}, ValueError, "^pool_size: expected an integer ≥ 1"),
    ({"dim": None}, TypeError, "^dim: expected an integer"),
    ({"dim": 0}, ValueError, "^dim: expected an integer ≥ 1"),  # was named "features"
    ({"rng": "abc"}, TypeError, "^rng: expected a numpy.random.Generator"),
    ({"rng": -1}, ValueError, "^rng: expected an int ≥ 0 or None, got -1$"),
    # as every other rng: a list of ints and True (seed 1) were taken here alone
    ({"rng": [1, 2]}, TypeError, "^rng: expected a numpy.random.Generator, an int seed or "
                                 "None, got list$"),
    ({"rng": True}, TypeError, "^rng: expected a numpy.random.Generator, an int seed or "
                               "None, got bool$"),
])
def test_synthetic_pool_names_a_bad_argument(arguments, error, message):
    with pytest.raises(error, match=message):
        pg.envs.synthetic_pool(**arguments)
    pool = pg.envs.synthetic_pool(np.int64(5), 2, np.int64(3))
    np.testing.assert_array_equal(pool.features,
                                  np.random.default_rng(3).standard_normal((5, 2)))


def test_true_weights_beside_a_user_are_refused():
    # the user was put in the loop and the true weights were silently dropped
    env = QuerySelectionEnv("synthetic", budget=3)
    env.reset(seed=0)
    weights = env.user.weights.copy()
    user = pg.SoftmaxUser(np.array([1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="true_weights"):
        env.reset(seed=1, options={"user": user, "true_weights": np.array([0.0, 1.0, 0.0, 0.0])})
    np.testing.assert_array_equal(env.user.weights, weights)  # the episode is kept


def test_misspelled_reset_options_are_refused():
    env = QuerySelectionEnv("synthetic")
    with pytest.raises(ValueError, match=r"options: unknown reset option\(s\) \['tru_weights'\]"):
        env.reset(seed=0, options={"tru_weights": [1, 0, 0, 0]})
    env.reset(seed=0, options={"true_weights": [1, 0, 0, 0]})
    np.testing.assert_allclose(env.user.weights, [1, 0, 0, 0])


def test_slate_mode_asks_the_named_slates_and_wastes_the_rest():
    env = QuerySelectionEnv("synthetic", action_mode="slates", batch_size=3, budget=9)
    assert env.action_space == gym.spaces.MultiDiscrete([200] * 6)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"belief"} and env.candidate_slates is None
    _, _, _, _, info = env.step([4, 9, 9, 4, 7, 7])  # a fresh slate, its repeat, a (7, 7) slate
    assert info["query"] == [(4, 9)] and info["invalid_actions"] == 2 and env.num_queries == 3
    _, _, _, _, info = env.step([9, 4, 1, 2, 3, 5])  # (9, 4) was asked as (4, 9)
    assert info["query"] == [(1, 2), (3, 5)] and info["invalid_actions"] == 3
    assert env.asked_slates == [(4, 9), (1, 2), (3, 5)]
    assert env.slates_for([0, 1, 1, 3, 1, 3]) == ([(0, 1), (1, 3)], 1)  # (1, 3) twice
    assert env.num_queries == 6  # slates_for asks nothing


@pytest.mark.parametrize("mode, bad", [("candidates", 64), ("candidates", -1),
                                       ("candidates", 2.5), ("slates", [0, 200]),
                                       ("slates", [0, 1, 2]), ("candidates", np.inf),
                                       ("slates", [0.0, -np.inf]), ("slates", [np.inf, 1])])
def test_actions_outside_the_action_space_are_errors(mode, bad):
    # ±inf passed the "whole number" test: a RuntimeWarning of the int cast, then garbage
    env = QuerySelectionEnv("synthetic", action_mode=mode)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    assert env.num_queries == 0 and env.invalid_actions == 0


@pytest.mark.parametrize("options", ["user", 3, [("budget", 2)], np.ones((2, 3))])
def test_reset_options_that_are_not_a_dict_are_named(options):
    # a str was dict()'s "dictionary update sequence element #0 has length 1", an int
    # "'int' object is not iterable", an array numpy's "truth value ... is ambiguous"
    env = QuerySelectionEnv("synthetic", budget=3)
    env.reset(seed=0)
    env.step(0)
    with pytest.raises(TypeError, match="^options: expected a dict of reset options"):
        env.reset(seed=1, options=options)
    assert env.num_queries == 1  # the running episode goes on
    vector = pg.envs.QuerySelectionVectorEnv(2, budget=3)
    with pytest.raises(TypeError, match="^options: expected a dict of reset options"):
        vector.reset(seed=0, options=options)


@pytest.mark.parametrize(("seed", "error"), [("x", TypeError), (2.5, TypeError),
                                             (True, TypeError), (-1, ValueError)])
def test_a_reset_seed_that_is_not_a_count_is_named(seed, error):
    # Gymnasium's error.Error("Seed must be a python integer"), naming nothing; True was 1
    env = QuerySelectionEnv("synthetic", budget=3)
    env.reset(seed=0)
    env.step(0)
    with pytest.raises(error, match="^seed: expected an int ≥ 0 or None"):
        env.reset(seed=seed)
    assert env.num_queries == 1  # the running episode goes on
    first = env.reset(seed=np.int64(5))[0]  # a numpy integer is the int it is
    np.testing.assert_array_equal(first["belief"], env.reset(seed=5)[0]["belief"])


def test_the_same_query_at_the_same_step_gets_the_same_answer_noise():
    # Common random numbers: query t draws its answer from stream t, whatever came before.
    def answers(first, second, seed=5):
        env = QuerySelectionEnv("synthetic", action_mode="slates", beta=0.3, budget=2)
        env.reset(seed=seed)
        return [env.step(first)[4]["answer"][0], env.step(second)[4]["answer"][0],
                env.user.weights]
    outcomes = [answers([3, 8], [10, 11]), answers([3, 8], [20, 21]), answers([40, 41], [10, 11])]
    assert all(np.array_equal(o[2], outcomes[0][2]) for o in outcomes)  # one person
    assert outcomes[0][0] == outcomes[1][0]  # same first query, same first answer
    # Stream 1 decides the second answer whatever the first query was. At β = 0.3 the
    # answers are noisy, so over many seeds a shared stream shows as perfect agreement.
    agree = [answers([3, 8], [10, 11], s)[1] == answers([40, 41], [10, 11], s)[1]
             for s in range(30)]
    assert all(agree)
    independent = [answers([3, 8], [10, 11], s)[1] == answers([3, 8], [10, 11], s + 100)[1]
                   for s in range(30)]
    assert not all(independent)


def test_the_person_does_not_depend_on_the_action_mode():
    weights = []
    for options in ({}, {"action_mode": "slates"}, {"num_candidates": 5}):
        env = QuerySelectionEnv("synthetic", **options)
        env.reset(seed=11)
        weights.append(env.user.weights)
    assert all(np.array_equal(w, weights[0]) for w in weights)


@pytest.mark.parametrize("query_size", [2, 3])
def test_utilities_observation_is_the_belief_spread_of_each_advantage(query_size):
    from prefgym.envs.observation import member_statistics

    env = QuerySelectionEnv("synthetic", pool_size=30, num_candidates=20, query_size=query_size,
                            learn_beta=True)
    env.reset(seed=2)
    for action in range(3):
        obs, *_ = env.step(action)
    belief, slates = env.belief, env.candidate_slates
    u = np.einsum("ckd,md->ckm", env.trajectories.features[slates],
                  belief.samples * belief.betas[:, None])
    advantage = u - u.mean(axis=1, keepdims=True)
    mean = advantage @ belief.weights
    sd = np.sqrt(np.square(advantage - mean[..., None]) @ belief.weights)
    visible = env.candidate_mask == 1
    np.testing.assert_allclose(obs["utilities"][visible, :, 0], mean[visible], rtol=1e-5,
                               atol=1e-6)
    np.testing.assert_allclose(obs["utilities"][visible, :, 1], sd[visible], rtol=1e-5,
                               atol=1e-6)
    assert np.all(obs["utilities"][~visible] == 0)
    # The Gram-matrix path (many candidates for a small pool) gives the same numbers.
    every = pg.candidates.all_subsets(30, query_size)
    np.testing.assert_allclose(member_statistics(belief, env.trajectories, every[:5]),
                               member_statistics(belief, env.trajectories, every)[:5],
                               atol=1e-9)


# --- render_mode="rgb_array": a picture of the episode ---------------------------------------


def test_rgb_array_passes_the_checker_with_render_checks():
    checked(gym.make("prefgym/Synthetic-v0", render_mode="rgb_array", budget=5))
    checked(gym.make("prefgym/Driver-v0", render_mode="rgb_array", budget=3,
                     query_type="ranking", query_size=3))


def test_rgb_array_frames_follow_the_episode():
    env = gym.make("prefgym/Synthetic-v0", render_mode="rgb_array", budget=4)
    obs, _ = env.reset(seed=3)
    frames = [env.render()]
    for _ in range(4):
        obs, *_ = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
        frames.append(env.render())
    assert all(f.shape == (360, 640, 3) and f.dtype == np.uint8 for f in frames)
    assert all(not np.array_equal(a, b) for a, b in zip(frames, frames[1:], strict=False))
    again = gym.make("prefgym/Synthetic-v0", render_mode="rgb_array", budget=4)
    obs, _ = again.reset(seed=3)
    for _ in range(4):
        obs, *_ = again.step(int(np.flatnonzero(obs["action_mask"])[0]))
    np.testing.assert_array_equal(again.render(), frames[-1])  # same seed, same picture


def test_the_picture_puts_the_belief_truth_and_query_where_they_are():
    from prefgym.envs.render import EpisodePicture, feature_pair

    assert feature_pair(np.array([0.1, -0.9, 0.2, 0.4]), None) == (1, 3)
    assert feature_pair(np.array([0.1, -0.9, 0.2, 0.4]), np.array([0.8, 0, 0.6, 0])) == (0, 2)
    picture = EpisodePicture(["a", "b", "c"], query_size=2, budget=10, feature_bound=3.0)
    truth = np.array([0.6, 0.0, -0.8])  # drawn over (a, c)
    samples = np.tile([[-0.6, 0.0, 0.8]], (50, 1))  # every sample opposite the truth
    query = (np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 2.0]]), 1)  # option 2 preferred
    mean = np.array([0.0, 0.0, 1.0])  # an arrow from 0 to (0, 1)
    frame = picture.draw(samples, np.full(50, 0.02), mean, truth, query, [0.1, -0.2], "heading")

    def colour_at(axes, x, y):
        column, row = axes.transData.transform((x, y))
        return frame[frame.shape[0] - int(round(row)), int(round(column))].astype(int)

    belief = picture.belief_axes
    assert np.abs(colour_at(belief, 0.6, -0.8) - [220, 38, 38]).max() < 40  # the red star
    dot = colour_at(belief, -0.6, 0.8)  # the samples' dot: grey
    assert np.all(dot < 200) and dot.max() - dot.min() < 60
    assert np.abs(colour_at(belief, 0.0, 0.5) - [37, 99, 235]).max() < 40  # the blue mean
    assert np.all(colour_at(belief, 0.5, -0.3) > 240)  # nothing there: white
    # the tie line of (φ1 − φ2) over (a, c) = (2, −2): the diagonal w_a = w_c
    orange = [(r > 200 and r - b > 100) for r, _, b in
              (colour_at(belief, t, t) for t in np.linspace(0.2, 0.8, 7))]
    assert sum(orange) >= 3 and np.all(colour_at(belief, 0.4, -0.4) > 240)  # a dashed line
    bars = picture.query_axes  # feature a of option 1 (blue), c of option 2 (red), both 2.0
    pale, full = colour_at(bars, -0.2, 1.0), colour_at(bars, 2.2, 1.0)
    assert np.abs(full - [220, 38, 38]).max() < 10  # option 2 was preferred: full colour
    assert pale[2] > 240 and pale[0] > 150  # option 1: pale blue


def test_record_video_writes_the_episode(tmp_path):
    pytest.importorskip("moviepy")
    imageio = pytest.importorskip("imageio.v2")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("prefgym/Synthetic-v0", render_mode="rgb_array", budget=5),
                      str(tmp_path / "videos"), episode_trigger=lambda episode: True)
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, _, done, _, _ = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    frames = imageio.mimread(video, format="FFMPEG", memtest=False)
    assert len(frames) == 6 and frames[0].shape == (360, 640, 3)  # the reset and 5 queries


def test_rgb_array_imports_neither_pyplot_nor_a_gui_backend():
    import subprocess
    import sys

    code = """
import sys
import gymnasium as gym
import prefgym
before = sorted(m for m in sys.modules if m.startswith("matplotlib"))
env = gym.make("prefgym/Synthetic-v0", render_mode="rgb_array")
env.reset(seed=0)
env.render()
gui = ("pyplot", "tkinter", "backend_tk", "backend_qt", "backend_gtk", "backend_wx", "backend_mac")
print(before, sorted(m for m in sys.modules if any(name in m for name in gui)))
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert run.stdout.strip() == "[] []"  # `import prefgym` loads no matplotlib at all


@pytest.mark.filterwarnings("ignore:.*HumanRendering")
def test_human_render_mode_is_gymnasiums_window_over_rgb_array():
    with pytest.raises(ValueError, match="render_mode: expected None, 'ansi' or 'rgb_array'"):
        QuerySelectionEnv(render_mode="human")
    env = gym.make("prefgym/Synthetic-v0", render_mode="human")  # Gymnasium wraps rgb_array
    assert isinstance(env, gym.wrappers.HumanRendering)
    assert env.unwrapped.render_mode == "rgb_array"


def test_the_picture_relabels_its_axes_when_the_feature_pair_changes():
    from prefgym.envs.render import EpisodePicture

    picture = EpisodePicture(["speed", "lane", "gap"], query_size=2, budget=5, feature_bound=2.0)
    samples, weights = np.eye(3)[[0, 1, 2] * 10], np.full(30, 1 / 30)

    def frame(mean):
        return picture.draw(samples, weights, np.asarray(mean), None, None, [], "h")

    first = frame([0.8, 0.6, 0.0])  # (speed, lane)
    other = frame([0.0, 0.6, 0.8])  # (lane, gap)
    below = slice(first.shape[0] - 40, first.shape[0] - 20)  # the belief's x label
    assert not np.array_equal(first[below, :250], other[below, :250])
    np.testing.assert_array_equal(frame([0.8, 0.6, 0.0]), first)


def test_candidate_search_offers_better_candidates_on_a_large_pool():
    options = {"pool_size": 3000, "budget": 4, "num_candidates": 16, "num_samples": 100}
    searched = gym.make("prefgym/Synthetic-v0", candidate_search=True, **options)
    drawn = gym.make("prefgym/Synthetic-v0", **options)
    scorer = pg.QueryOptimizer()
    (obs, info), _ = searched.reset(seed=3), drawn.reset(seed=3)
    gains, done, steps = [], False, 0
    while not done:
        env = searched.unwrapped
        assert searched.observation_space.contains(obs)
        mask = obs["action_mask"].astype(bool)
        assert mask.sum() >= 8 and np.array_equal(info["action_mask"], obs["action_mask"])
        slates = env.candidate_slates[mask]
        asked = {tuple(sorted(slate)) for slate in env.asked_slates}
        assert asked.isdisjoint(tuple(sorted(slate)) for slate in slates.tolist())
        assert all(len(set(slate)) == 2 for slate in slates.tolist())
        np.testing.assert_array_equal(obs["candidates"][mask],
                                      env.trajectories.features[slates].astype(np.float32))
        mine = scorer.scores(env.belief, env.trajectories, slates)
        theirs = scorer.scores(drawn.unwrapped.belief, drawn.unwrapped.trajectories,
                               drawn.unwrapped.candidate_slates)
        gains.append(mine.mean() - theirs.mean())
        action = int(np.argmax(mine))  # the best candidate in both
        obs, _, done, _, info = searched.step(action)
        drawn.step(action)
        assert info["query"] == [tuple(int(i) for i in slates[action])]
        steps += 1
    assert steps == 4 and info["num_queries"] == 4 and len(env.asked_slates) == 4
    assert min(gains) > 0  # every step, the searched list is better on average


def test_focused_candidates_come_from_the_least_certain_trajectories():
    options = {"pool_size": 3000, "budget": 4, "num_candidates": 16, "num_samples": 100}
    focused = gym.make("prefgym/Synthetic-v0", focus_candidates=40, **options)
    drawn = gym.make("prefgym/Synthetic-v0", **options)
    scorer = pg.QueryOptimizer()
    (obs, info), _ = focused.reset(seed=5), drawn.reset(seed=5)
    env, done, gains = focused.unwrapped, False, []
    while not done:
        assert focused.observation_space.contains(obs) and obs["action_mask"].all()
        slates = env.candidate_slates
        utilities = env.belief.utilities(env.trajectories.features)
        variances = utility_variances(utilities, env.belief.weights)
        least_certain = set(np.argsort(-variances)[:40].tolist())  # a pool under 10,000 rows
        assert set(slates.ravel().tolist()) <= least_certain
        asked = {tuple(sorted(slate)) for slate in env.asked_slates}
        assert len({tuple(sorted(slate)) for slate in slates.tolist()}) == 16
        assert asked.isdisjoint(tuple(sorted(slate)) for slate in slates.tolist())
        mine = scorer.scores(env.belief, env.trajectories, slates)
        theirs = scorer.scores(drawn.unwrapped.belief, drawn.unwrapped.trajectories,
                               drawn.unwrapped.candidate_slates)
        gains.append(mine.mean() - theirs.mean())
        action = int(np.argmax(mine))
        obs, _, done, _, info = focused.step(action)
        drawn.step(action)
    assert info["num_queries"] == 4 and min(gains) > 0


def test_a_refused_reset_leaves_the_running_episode_as_it_was():
    env, twin = QuerySelectionEnv(budget=3, resample_pool=True), QuerySelectionEnv(
        budget=3, resample_pool=True)
    env.reset(seed=0)
    twin.reset(seed=0)
    pool = env.trajectories
    for options, message in (({"true_weights": [0.0, 0.0, 0.0, 0.0]}, "non-zero"),
                             ({"true_weights": [1.0, 2.0]}, r"shape \(4,\)"),
                             ({"user": pg.SoftmaxUser(np.ones(3))},
                              r"options\['user'\]: .*d = 3 .*d = 4")):
        with pytest.raises(ValueError, match=message):
            env.reset(options=options)  # drew new streams and a new pool before refusing
    assert env.trajectories is pool and env._loop.belief is env.belief
    np.testing.assert_array_equal(env.step(0)[0]["candidates"], twin.step(0)[0]["candidates"])
    np.testing.assert_array_equal(env.reset()[0]["candidates"], twin.reset()[0]["candidates"])


def test_pool_options_are_named():
    for options, error, name in (({"pool_seed": "x"}, TypeError, "pool_seed"),  # numpy's
                                 ({"pool_seed": -1}, ValueError, "pool_seed"),
                                 ({"pool_size": 1}, ValueError, "pool_size"),  # query_size
                                 ({"query_size": 1}, ValueError, "query_size")):  # size
        with pytest.raises(error, match=f"^{name}: "):
            QuerySelectionEnv(**options)


def test_flags_and_pickling_after_rgb_array_render():
    for name in ("learn_beta", "resample_pool"):
        with pytest.raises(TypeError, match=f"{name}: expected True or False"):
            QuerySelectionEnv(**{name: "no"})  # was read as True
    env = QuerySelectionEnv(budget=5, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    copy = pickle.loads(pickle.dumps(env))  # matplotlib's buffers do not pickle
    np.testing.assert_array_equal(copy.render(), frame)


@pytest.mark.parametrize("pool_size, size", [(100_000, 4), (256, 9)])
def test_slates_whose_keys_would_overflow_are_refused(pool_size, size):
    # N^K > 2^63: a repeat was asked again, a new slate refused as asked
    with pytest.raises(ValueError, match=r"query_size: .*N\^K > 2\^63"):
        QuerySelectionEnv(pool_size=pool_size, query_size=size, action_mode="slates")
    pool = pg.TrajectorySet(np.random.default_rng(0).standard_normal((pool_size, 2)))
    with pytest.raises(ValueError, match=r"query_size: .*N\^K > 2\^63"):
        pg.QueryOptimizer(query_size=size, num_candidates=10).select(
            pg.ParticleBelief(2, 8), pool, 0)


def test_check_env_id_names_an_array_id():
    # it was numpy's "The truth value of an array with more than one element is ambiguous"
    from prefgym.envs.registration import check_env_id

    with pytest.raises(ValueError, match=r"^env_id: unknown id"):
        check_env_id(np.array(["prefgym/Synthetic-v0", "prefgym/Driver-v0"]), "env_id")
    assert check_env_id("prefgym/Synthetic-v0", "env_id") == "prefgym/Synthetic-v0"


@pytest.mark.parametrize("value, suggestion", [
    ("Synthetic-v0", "prefgym/Synthetic-v0"),  # the namespace forgotten
    ("prefgym/Synthetc-v0", "prefgym/Synthetic-v0"),
    ("Driver-v1", "prefgym/Driver-v0"),
])
def test_check_env_id_suggests_the_closest_id(value, suggestion):
    from prefgym.envs.registration import check_env_id

    with pytest.raises(ValueError, match=rf"^env_id: unknown id '{value}'; .*; did you mean "
                                         rf"{suggestion}\?$"):
        check_env_id(value, "env_id")
