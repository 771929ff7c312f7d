"""Baseline policies, evaluate(), and training a MaskablePPO on the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import prefgym as pg
from prefgym import policies
from prefgym.acquisition import ACQUISITIONS
from prefgym.batch import BATCH_METHODS
from prefgym.evaluation import evaluate


@pytest.mark.parametrize("name", ACQUISITIONS)
@pytest.mark.parametrize("batch_method", list(BATCH_METHODS))
def test_every_baseline_acts_validly_on_a_wrapped_env(name, batch_method):
    env = gym.make("prefgym/Synthetic-v0", budget=4, batch_size=2, pool_size=40)
    env.reset(seed=0)
    policy = policies.make(name, batch_method=batch_method, top_candidates=30)
    for _ in range(2):
        decision = policy(env)
        assert isinstance(decision, policies.Ask) and decision.slates.shape == (2, 2)
        *_, info = policies.carry_out(decision, env)
        assert len(info["query"]) == 2
    assert info["num_queries"] == 4 and info["invalid_actions"] == 0
    asked = {tuple(sorted(query.slate)) for query, _ in env.unwrapped.belief.history}
    assert len(asked) == 4  # four distinct slates: nothing asked twice


@pytest.mark.parametrize("name", ["mutual_information", "volume_removal", "random"])
def test_candidate_scoped_baselines_return_legal_actions(name):
    env = gym.make("prefgym/Synthetic-v0", budget=5, num_candidates=8)
    obs, _ = env.reset(seed=1)
    policy = policies.make(name, over="candidates")
    for _ in range(5):
        action = policy(env)
        assert env.action_space.contains(action) and obs["action_mask"][action] == 1
        obs, *_rest, info = env.step(action)
    assert info["invalid_actions"] == 0


def test_candidate_scoped_mi_picks_the_best_candidate():
    env = pg.QuerySelectionEnv("synthetic", num_candidates=20)
    env.reset(seed=2)
    optimizer = pg.QueryOptimizer("mutual_information")
    scores = optimizer.scores(env.belief, env.trajectories, env.candidate_slates)
    assert policies.make("mutual_information", over="candidates")(env) == int(np.argmax(scores))


def test_bad_policy_names():
    with pytest.raises(ValueError, match="policy: unknown value 'ppo'; expected one of "
                                         "mutual_information"):
        policies.make("ppo")
    with pytest.raises(ValueError, match="batch_method"):
        policies.make("random", batch_method="kmeans")
    with pytest.raises(ValueError, match="over"):
        policies.make("thompson", over="candidates")


def test_evaluate_shapes_and_determinism():
    policy = policies.make("mutual_information", over="candidates")
    result = evaluate(policy, "prefgym/Synthetic-v0", seeds=[3, 4], budget=6, batch_size=2)
    assert result.alignment.shape == (2, 7) and result.mean_cosine.shape == (2, 7)
    assert result.seconds.shape == (2, 6) and result.expected_bits.shape == (2, 6)
    assert np.all(result.seconds > 0) and np.all(result.expected_bits > 0)
    assert result.seeds == [3, 4] and result.invalid_actions.tolist() == [0, 0]
    again = evaluate(policy, "prefgym/Synthetic-v0", seeds=[3, 4], budget=6, batch_size=2)
    np.testing.assert_array_equal(result.alignment, again.alignment)
    # Alignment after each query equals the env's own record.
    env = gym.make("prefgym/Synthetic-v0", budget=6, batch_size=2)
    _, info = env.reset(seed=3)
    assert result.alignment[0, 0] == pytest.approx(info["alignment"])
    with pytest.raises(ValueError, match="seeds"):
        evaluate(policy, "prefgym/Synthetic-v0", seeds=0)
    with pytest.raises(TypeError, match="env_options"):
        evaluate(policy, env, seeds=1, budget=3)


def test_mutual_information_reaches_090_and_beats_random():
    mi = evaluate(policies.make("mutual_information"), "prefgym/Synthetic-v0", seeds=20)
    rnd = evaluate(policies.make("random"), "prefgym/Synthetic-v0", seeds=20)
    assert mi.alignment.shape == (20, 31)
    assert mi.alignment[:, 30].mean() >= 0.9
    assert rnd.alignment[:, 30].mean() < mi.alignment[:, 30].mean() - 0.05


def test_maskable_ppo_trains_on_the_env():
    torch = pytest.importorskip("torch")
    sb3_contrib = pytest.importorskip("sb3_contrib")
    torch.set_num_threads(1)
    env = gym.make("prefgym/Synthetic-v0")
    model = sb3_contrib.MaskablePPO("MultiInputPolicy", env, seed=0).learn(2048)
    assert model.num_timesteps == 2048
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
