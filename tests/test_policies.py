"""Baseline policies, evaluate(), and training a MaskablePPO on the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import FlattenObservation

import prefgym as pg
from prefgym import policies
from prefgym.acquisition import ACQUISITIONS
from prefgym.batch import BATCH_METHODS
from prefgym.evaluation import evaluate


@pytest.mark.parametrize("name", ACQUISITIONS)
@pytest.mark.parametrize("batch_method", list(BATCH_METHODS))
def test_every_baseline_acts_through_the_action_space_of_a_wrapped_env(name, batch_method):
    env = gym.wrappers.RecordEpisodeStatistics(
        gym.make("prefgym/Synthetic-v0", action_mode="slates", budget=4, batch_size=2,
                 pool_size=40))
    obs, _ = env.reset(seed=0)
    policy = policies.make(name, batch_method=batch_method, top_candidates=30)
    policy.reset(0)
    for _ in range(2):
        action = policy(obs, env)
        assert env.action_space.contains(action)
        obs, *_, info = env.step(action)
        assert len(info["query"]) == 2
    assert info["num_queries"] == 4 and info["invalid_actions"] == 0
    assert info["episode"]["l"] == 2  # the wrapper saw every step
    asked = {tuple(sorted(query.slate)) for query, _ in env.unwrapped.belief.history}
    assert len(asked) == 4  # four distinct slates: nothing asked twice


@pytest.mark.parametrize("mode", ["slates", "candidates"])
def test_baselines_act_through_a_wrapper_that_changes_the_observations(mode):
    # the baselines read the env's public views, not the observation: a FlattenObservation
    # in between (for an MLP policy trained on the same env) must not stop them
    env = FlattenObservation(gym.make("prefgym/Synthetic-v0", action_mode=mode, budget=3,
                                      num_candidates=8))
    obs, _ = env.reset(seed=1)
    policy = policies.make("mutual_information")
    policy.reset(1)
    for _ in range(3):
        obs, *_, info = env.step(policy(obs, env))
    assert obs.ndim == 1 and info["num_queries"] == 3 and info["invalid_actions"] == 0


@pytest.mark.parametrize("name", ["mutual_information", "volume_removal", "random"])
def test_candidate_mode_baselines_return_legal_actions(name):
    env = gym.make("prefgym/Synthetic-v0", budget=5, num_candidates=8)
    obs, _ = env.reset(seed=1)
    policy = policies.make(name)
    policy.reset(1)
    for _ in range(5):
        action = policy(obs, env)
        assert env.action_space.contains(action) and obs["action_mask"][action] == 1
        obs, *_rest, info = env.step(action)
    assert info["invalid_actions"] == 0


def test_candidate_mode_mi_picks_the_best_candidate():
    env = pg.QuerySelectionEnv("synthetic", num_candidates=20)
    obs, _ = env.reset(seed=2)
    optimizer = pg.QueryOptimizer("mutual_information")
    scores = optimizer.scores(env.belief, env.trajectories, env.candidate_slates)
    assert policies.make("mutual_information")(obs, env) == int(np.argmax(scores))


def test_bad_policy_names():
    with pytest.raises(ValueError, match="policy: unknown value 'ppo'; expected one of "
                                         "mutual_information"):
        policies.make("ppo")
    with pytest.raises(ValueError, match="batch_method"):
        policies.make("random", batch_method="kmeans")
    env = pg.QuerySelectionEnv("synthetic")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="action_mode='slates'"):
        policies.make("thompson")(obs, env)  # a planner needs the whole pool


@pytest.mark.parametrize("make, name, message", [
    (policies.make, "mutual_informaton", r"^policy: unknown value .*; did you mean "
                                         r"mutual_information\?$"),
    (lambda name: pg.make_belief(name, None), "particle",
     r"^belief: unknown value .*; did you mean particles\?$"),
    (pg.make_query_type, "preferance", r"^query_type: .*; did you mean preference\?$"),
    (policies.make, "mutual_information+greedi",
     r"^policy: unknown batch method 'greedi' .*; did you mean greedy\?$"),
])
def test_a_misspelt_name_suggests_the_closest(make, name, message):
    # the shared choice check: an unknown name's error listed the names, suggested none
    with pytest.raises(ValueError, match=message):
        make(name)


def test_a_name_close_to_none_suggests_nothing():
    with pytest.raises(ValueError, match="ppo:PATH$"):
        policies.make("oracle")


@pytest.mark.parametrize("name", [np.ones((2, 3)), np.array(["random", "thompson"]), None])
def test_a_policy_name_that_is_not_a_str_is_named(name):
    # an array was numpy's "truth value of an array ... is ambiguous"
    with pytest.raises(ValueError, match="^policy: unknown value"):
        policies.make(name)


def test_the_policy_draws_from_its_own_stream():
    # Random over the pool: the same episode seed gives the same choices, and the env's
    # streams are untouched by the policy's draws (same person, same candidates).
    def first_actions(seed):
        env = pg.QuerySelectionEnv("synthetic", action_mode="slates")
        obs, _ = env.reset(seed=seed)
        policy = policies.make("random", num_candidates=50)
        policy.reset(seed)
        return [tuple(policy(obs, env)) for _ in range(3)], env.user.weights

    (a, person_a), (b, person_b), (c, _) = first_actions(4), first_actions(4), first_actions(5)
    assert a == b and a != c and np.array_equal(person_a, person_b)
    assert len(set(a)) == 3  # three calls, three different draws


def test_two_policies_whose_first_queries_coincide_get_the_same_first_answer():
    class FirstLikeMutualInformation:
        """Asks what mutual information would ask first, then random slates."""

        action_mode = "slates"

        def __init__(self):
            self.mi, self.random = policies.make("mutual_information"), policies.make("random")

        def reset(self, seed):
            self.mi.reset(seed)
            self.random.reset(seed)
            self.first = True

        def __call__(self, observation, env):
            chooser, self.first = (self.mi if self.first else self.random), False
            return chooser(observation, env)

    for seed in range(5):
        runs = []
        for policy in (policies.make("mutual_information"), FirstLikeMutualInformation()):
            env = gym.make("prefgym/Synthetic-v0", action_mode="slates", budget=3, beta=0.5)
            obs, _ = env.reset(seed=seed)
            policy.reset(seed)
            steps = [env.step(policy(obs, env))[4] for _ in range(3)]
            runs.append(steps)
        assert runs[0][0]["query"] == runs[1][0]["query"]
        assert runs[0][0]["answer"] == runs[1][0]["answer"]
        assert runs[0][1]["query"] != runs[1][1]["query"]


def test_evaluate_shapes_and_determinism():
    policy = policies.make("mutual_information")
    result = evaluate(policy, "prefgym/Synthetic-v0", seeds=[3, 4], budget=6, batch_size=2,
                      action_mode="candidates")
    assert result.alignment.shape == (2, 7) and result.mean_cosine.shape == (2, 7)
    assert result.seconds.shape == (2, 6) and result.expected_bits.shape == (2, 6)
    assert np.all(result.seconds > 0) and np.all(result.expected_bits > 0)
    assert result.seeds == [3, 4] and result.invalid_actions.tolist() == [0, 0]
    again = evaluate(policy, "prefgym/Synthetic-v0", seeds=[3, 4], budget=6, batch_size=2,
                     action_mode="candidates")
    np.testing.assert_array_equal(result.alignment, again.alignment)
    # Alignment after each query equals the env's own record.
    env = gym.make("prefgym/Synthetic-v0", budget=6, batch_size=2)
    _, info = env.reset(seed=3)
    assert result.alignment[0, 0] == pytest.approx(info["alignment"])
    with pytest.raises(ValueError, match="seeds"):
        evaluate(policy, "prefgym/Synthetic-v0", seeds=0)
    for seeds in ([-1], [1.5], [True]):
        with pytest.raises(ValueError, match="seeds: expected integers ≥ 0"):
            evaluate(policy, env, seeds=seeds)
    with pytest.raises(ValueError, match=r"^seeds: 3 given twice; each would run the same"):
        evaluate(policy, env, seeds=[3, 3, 4])  # counted as two episodes
    for seeds in (2.0, True, None, "01"):
        with pytest.raises(TypeError, match="seeds: expected a positive count or a list"):
            evaluate(policy, env, seeds=seeds)
    with pytest.raises(TypeError, match="env_options"):
        evaluate(policy, env, seeds=1, budget=3)
    with pytest.raises(TypeError, match="policy"):
        evaluate(lambda obs, env: 0, env, seeds=1)
    for other in (5, None, gym.make("CartPole-v1")):  # AttributeError before
        with pytest.raises(TypeError, match="env: expected a prefgym env id or a prefgym"):
            evaluate(policy, other, seeds=1)


def test_evaluate_refuses_more_seeds_than_it_can_hold_before_any_episode():
    # 10³⁰ was the unnamed "Python int too large to convert to C ssize_t" and 10⁹ filled the
    # memory with its list of seeds
    policy = policies.make("random")
    for count in (10**30, 10**9, 100_001):
        with pytest.raises(ValueError, match=rf"^seeds: expected an integer ≤ 100,000, got "
                                             rf"{count:,}$"):
            evaluate(policy, "prefgym/Synthetic-v0", seeds=count, budget=2)


def test_evaluate_names_an_env_id_that_is_not_registered():
    # gym.make's NameNotFound ("Environment `x` doesn't exist.") named no argument
    policy = policies.make("random")
    for bad in ("x", "prefgym/Driver-v9", "nowhere/Pool-v0", "prefgym/Synthetic-v0 "):
        with pytest.raises(ValueError, match=r"^env: unknown env id .*prefgym/Synthetic-v0"):
            evaluate(policy, bad, seeds=1, budget=2)


def test_evaluate_names_an_env_id_that_makes_no_query_env():
    # CartPole was its own "unexpected keyword argument 'action_mode'" from gym.make; an id
    # whose factory takes any options was "expected a prefgym env id", a TypeError, and the
    # env it made was left open
    policy = policies.make("random")
    with pytest.raises(ValueError, match=r"^env: 'CartPole-v1' makes CartPoleEnv, not a "
                                         r"QuerySelectionEnv; expected .*Synthetic-v0"):
        evaluate(policy, "CartPole-v1", seeds=1)

    class Other(gym.Env):
        observation_space = action_space = gym.spaces.Discrete(2)
        closed = False

        def close(self):
            Other.closed = True

    gym.register("tests/Other-v0", entry_point=lambda **options: Other())
    gym.register("tests/Pool-v0", entry_point="prefgym.envs.query_env:QuerySelectionEnv",
                 kwargs={"trajectories": "synthetic"})
    try:
        with pytest.raises(ValueError, match=r"^env: 'tests/Other-v0' makes Other, not a "
                                             r"QuerySelectionEnv; expected the id of"):
            evaluate(policy, "tests/Other-v0", seeds=1)
        assert Other.closed
        # a user's id of a query env is evaluated as prefgym's own
        mine = evaluate(policy, "tests/Pool-v0", seeds=[2], budget=3)
    finally:
        del gym.registry["tests/Other-v0"], gym.registry["tests/Pool-v0"]
    ours = evaluate(policy, "prefgym/Synthetic-v0", seeds=[2], budget=3)
    np.testing.assert_array_equal(mine.alignment, ours.alignment)


def test_evaluate_runs_an_id_whose_class_wraps_a_query_env():
    # a registered gymnasium.Wrapper class around a QuerySelectionEnv was refused before the
    # make ("makes Wrapped, not a QuerySelectionEnv"): evaluate takes wrapped query envs
    from prefgym.envs.query_env import QuerySelectionEnv

    class Wrapped(gym.Wrapper):
        def __init__(self, **options):
            super().__init__(QuerySelectionEnv(**options))

    gym.register("tests/Wrapped-v0", entry_point=Wrapped, kwargs={"trajectories": "synthetic"})
    policy = policies.make("random")
    try:
        mine = evaluate(policy, "tests/Wrapped-v0", seeds=[2], budget=3)
    finally:
        del gym.registry["tests/Wrapped-v0"]
    ours = evaluate(policy, "prefgym/Synthetic-v0", seeds=[2], budget=3)
    np.testing.assert_array_equal(mine.alignment, ours.alignment)


def test_mutual_information_reaches_090_and_beats_random():
    mi = evaluate(policies.make("mutual_information"), "prefgym/Synthetic-v0", seeds=20)
    rnd = evaluate(policies.make("random"), "prefgym/Synthetic-v0", seeds=20)
    assert mi.invalid_actions.sum() == 0 and rnd.invalid_actions.sum() == 0
    assert mi.alignment.shape == (20, 31)
    assert mi.alignment[:, 30].mean() >= 0.9
    assert rnd.alignment[:, 30].mean() < mi.alignment[:, 30].mean() - 0.05


def test_maskable_ppo_trains_on_the_env():
    torch = pytest.importorskip("torch")
    sb3_contrib = pytest.importorskip("sb3_contrib")
    torch.set_num_threads(1)
    env = gym.make("prefgym/Synthetic-v0")
    # one rollout and its update (the README's example trains the default 2048 steps)
    model = sb3_contrib.MaskablePPO("MultiInputPolicy", env, n_steps=256, seed=0).learn(256)
    assert model.num_timesteps == 256
    obs, _ = env.reset(seed=0)
    mask = env.get_wrapper_attr("action_masks")()
    action, _ = model.predict(obs, action_masks=mask, deterministic=True)
    assert mask[int(action)]


@pytest.mark.parametrize("name", ACQUISITIONS)
def test_a_pool_with_too_few_slates_runs_out_cleanly(name):
    # N = 5 has 10 pairs: after 10 queries nothing is left to ask; the rest of the budget is
    # spent on actions that ask nothing, and the curve stays flat.
    result = evaluate(policies.make(name), "prefgym/Synthetic-v0", seeds=[0], pool_size=5,
                      budget=14, batch_size=2)
    assert result.alignment.shape == (1, 15)
    assert result.invalid_actions.tolist() == [4]
    assert np.all(result.alignment[0, 11:] == result.alignment[0, 10])
    assert np.all(result.expected_bits[0, 10:] == 0)


def test_a_skip_aware_policys_name_reads_back_as_the_same_policy():
    # the name rounded the threshold (:g): two thresholds, one name, refused as "the same"
    for threshold in (0.5, 1.0, 0.1234567, 1e-5):
        policy = policies.make(f"mutual_information(skips<{threshold})")
        assert policies.make(policy.name).skip_ties == threshold == policy.skip_ties
    assert (policies.make("mutual_information(skips<0.1234567)").name
            != policies.make("mutual_information(skips<0.1234568)").name)


@pytest.mark.parametrize("call, error, message", [
    (lambda: policies.make("mi_per_second", "nonsense"), ValueError, "^batch_method: "),
    (lambda: policies.make("mi_per_second", bogus=1), TypeError, "^options: unknown bogus"),
    (lambda: policies.make("mutual_information[weak]", top_candidates=-5), ValueError,
     "^top_candidates: "),
    (lambda: policies.make("mutual_information", skip_ties=0.5), TypeError,  # "got
     "^options: unknown skip_ties"),                                            # multiple values"
])
def test_baseline_options_are_checked_for_every_baseline(call, error, message):
    with pytest.raises(error, match=message):
        call()


@pytest.mark.parametrize("name", ["mutual_information", "mi_per_second"])
@pytest.mark.parametrize("env", ["prefgym/Synthetic-v0", None])
def test_a_baseline_names_an_env_that_is_not_one(name, env):
    # was "'str' object has no attribute 'unwrapped'" (NoneType's likewise)
    with pytest.raises(TypeError, match=r"^env: expected the gymnasium.Env the observation is "
                                        rf"of, got {type(env).__name__}$"):
        policies.make(name)({}, env)
