"""Learned policies in the settings where greedy is weak: kinds of question under a time
budget, batches trained as PettingZoo agents, and the report against each setting's
baselines."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("sb3_contrib")
pytest.importorskip("pettingzoo")
torch = pytest.importorskip("torch")

import prefgym  # noqa: E402, F401
from prefgym.baselines import baseline  # noqa: E402
from prefgym.learned import TrainConfig, load_policy, train  # noqa: E402
from prefgym.learned.kind_policy import KindPolicy  # noqa: E402
from prefgym.learned.slot_policy import SlotPolicy  # noqa: E402
from prefgym.learned_report import auc_table, setting_baselines  # noqa: E402

torch.set_num_threads(1)
KINDS = {"pool_size": 30, "num_candidates": 4, "num_samples": 100, "time_budget": 40.0,
         "resample_pool": True}


@pytest.fixture(scope="module")
def kinds_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("kinds")
    config = TrainConfig(env_id="prefgym/QueryKinds-v0", steps=256, out=str(out),
                         env_options=KINDS, n_envs=2, n_steps=64, batch_size=64, n_epochs=1,
                         eval_every=0, eval_seeds=2)
    return train(config, progress=False)


def test_kind_logits_permute_with_a_kinds_candidates():
    env = gym.make("prefgym/QueryKinds-v0", **KINDS)
    torch.manual_seed(0)
    policy = KindPolicy(env.observation_space, env.action_space, lambda _: 3e-4)
    with torch.no_grad():  # a scorer that is not near-uniform, so the check can fail
        policy.mlp_extractor.logit_layer.weight.normal_()
    observation, _ = env.reset(seed=0)
    logits = policy.candidate_logits(observation)[0]
    order = np.array([2, 0, 3, 1])  # the weak pairs' candidates, permuted
    permuted = dict(observation)
    for name in ("weak_candidates", "weak_utilities"):
        permuted[name] = observation[name][order]
    for name in ("bits", "costs", "kinds", "action_mask"):
        permuted[name] = observation[name].copy()
        permuted[name][4:8] = observation[name][4:8][order]
    again = policy.candidate_logits(permuted)[0]
    np.testing.assert_allclose(again[4:8], logits[4:8][order], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.delete(again, range(4, 8)), np.delete(logits, range(4, 8)),
                               rtol=1e-5, atol=1e-6)
    assert np.ptp(logits) > 1e-3


def test_a_kinds_policy_trains_saves_loads_and_acts_legally(kinds_model):
    summary = json.loads((kinds_model.parent / "config.json").read_text())
    assert summary["trained_steps"] == 256
    record = json.loads((kinds_model.parent / "evaluations.jsonl").read_text().splitlines()[-1])
    assert {"auc", "auc_mi_candidates", "auc_mi_pairs"} <= set(record)
    policy = load_policy(kinds_model)
    assert isinstance(policy.policy, KindPolicy)
    env = gym.make("prefgym/QueryKinds-v0", **KINDS)
    for seed in range(2):
        observation, _ = env.reset(seed=seed)
        done = False
        while not done:
            action = policy(observation, env)
            assert observation["action_mask"][action] == 1
            observation, _, done, _, info = env.step(action)
        assert info["invalid_actions"] == 0 and info["seconds_left"] < 6.0
    other = gym.make("prefgym/Synthetic-v0", num_candidates=8)  # no kinds of question
    observation, _ = other.reset(seed=0)
    with pytest.raises(ValueError, match=r"env: .* was trained on observations with .*"
                                         r"preference_candidates.*another kind of env"):
        policy(observation, other)
    # other kinds of question: its lists were read as demonstration requests, no error
    fewer = gym.make("prefgym/QueryKinds-v0", **{**KINDS, "query_kinds": ["preference", "weak"]})
    observation, _ = fewer.reset(seed=0)
    with pytest.raises(ValueError, match="another kind of env"):
        policy(observation, fewer)


def test_agents_training_of_a_batch_validates_in_the_batch_env(tmp_path):
    options = {"batch_size": 3, "budget": 6, "num_candidates": 8, "pool_size": 30,
               "num_samples": 100}
    config = TrainConfig(steps=96, out=str(tmp_path), env_options=options, n_envs=2,
                         n_steps=16, batch_size=48, n_epochs=1, eval_every=0, eval_seeds=2,
                         agents=True)
    path = train(config, progress=False)
    summary = json.loads((path.parent / "config.json").read_text())
    assert summary["trained_steps"] == 96  # agent picks: 2 copies × 3 slots × 16 steps
    policy = load_policy(path)
    assert isinstance(policy.policy, SlotPolicy)
    env = gym.make("prefgym/Synthetic-v0", **options)
    observation, _ = env.reset(seed=0)
    picks = policy(observation, env)
    assert len(set(picks.tolist())) == 3 and all(observation["action_mask"][picks] == 1)
    with pytest.raises(ValueError, match="agents"):
        TrainConfig(agents=True, env_options={"budget": 6}).validate()


def test_each_setting_has_its_baselines():
    assert setting_baselines(gym.make("prefgym/QueryKinds-v0").unwrapped) == (
        "mi_per_second", "mutual_information[preference]", "mutual_information[weak]",
        "mutual_information[best_of_3]", "mutual_information[ranking_3]",
        "mutual_information[demonstration]")
    assert setting_baselines(gym.make("prefgym/Synthetic-v0", batch_size=5).unwrapped) == (
        "mutual_information", "mutual_information+medoids",
        "mutual_information+boundary_medoids", "mutual_information+successive_elimination",
        "mutual_information+dpp", "mutual_information+joint_information", "random")
    assert setting_baselines(gym.make("prefgym/TiringTeacher-v0").unwrapped) == (
        "mutual_information", "mutual_information(skips<0.5)", "volume_removal", "random")


def test_the_report_pairs_every_policy_with_the_best_baseline(kinds_model):
    rows = {row["policy"]: row for row in auc_table(str(kinds_model), "prefgym/QueryKinds-v0",
                                                    2, **KINDS)}
    assert set(rows) == {"learned", *setting_baselines(
        gym.make("prefgym/QueryKinds-v0", **KINDS).unwrapped)}
    best = rows["learned"]["best"]
    assert rows[best]["minus_best"] == 0.0
    assert all(rows[name]["auc"] <= rows[best]["auc"] for name in rows if name != "learned")
    assert rows["mutual_information[best_of_3]"]["queries"] == 4.0  # 40 s at 10 s each
    np.testing.assert_allclose(rows["learned"]["minus_best"],
                               rows["learned"]["auc"] - rows[best]["auc"], atol=2e-4)


def test_expert_decisions_give_each_slot_the_picks_left_to_it():
    from prefgym.learned.imitation import expert_decisions

    options = {"batch_size": 3, "budget": 6, "num_candidates": 8, "pool_size": 30,
               "num_samples": 100}
    observations, actions, masks = expert_decisions(
        "mutual_information", "prefgym/Synthetic-v0", options, 6, seed=0, agents=True)
    assert len(actions) == 6 and masks.shape == (6, 8)
    np.testing.assert_array_equal(observations["slot"].argmax(axis=1), [0, 1, 2, 0, 1, 2])
    env = gym.make("prefgym/Synthetic-v0", **options)
    observation, _ = env.reset(seed=0)
    first = baseline("mutual_information")(observation, env)
    np.testing.assert_array_equal(actions[:3], first)
    assert masks[0].sum() == 8 and masks[1].sum() == 7 and masks[2].sum() == 6
    assert not masks[2][first[:2]].any() and masks[2][first[2]]


@pytest.mark.parametrize("change, error, name", [
    ({"env_id": "prefgym/Nope-v0"}, ValueError, "env_id"),  # gymnasium's NameNotFound
    ({"env_options": None}, TypeError, "env_options"),  # "argument after ** must be"
    ({"env_options": {"action_mode": "slates"}}, ValueError,
     r"env_options\['action_mode'\]"),  # a KeyError 'action_mask' after an episode
    ({"seed": "x"}, TypeError, "seed"),  # "can only concatenate str (not "int") to str"
    ({"agents": "no"}, TypeError, "agents"),  # a truthy str: one-hot slots were added
])
def test_expert_decisions_name_a_bad_argument(change, error, name):
    from prefgym.learned.imitation import expert_decisions

    arguments = {"expert": "random", "env_id": "prefgym/Synthetic-v0",
                 "env_options": {"budget": 3, "num_candidates": 6, "pool_size": 20},
                 "decisions": 2, "seed": 0, **change}
    with pytest.raises(error, match=f"^{name}: "):
        expert_decisions(**arguments)


def test_cloning_makes_the_policy_agree_with_the_expert():
    from prefgym.learned.imitation import clone, expert_decisions
    from prefgym.learned.sb3_policy import CandidatePolicy

    options = {"budget": 10, "num_candidates": 16, "pool_size": 40, "num_samples": 100,
               "resample_pool": True}
    env = gym.make("prefgym/Synthetic-v0", **options)
    data = expert_decisions("mutual_information", "prefgym/Synthetic-v0", options, 600, seed=0)
    torch.manual_seed(0)
    policy = CandidatePolicy(env.observation_space, env.action_space, lambda _: 3e-4)
    before = clone(policy, *data, epochs=1, learning_rate=1e-12)["agreement"]
    after = clone(policy, *data, epochs=15, learning_rate=3e-3)
    assert before < 0.3 < after["agreement"]  # 1/16 by chance; MI's own choice after
    assert after["loss"] < np.log(16)


def random_decisions() -> tuple:
    """A fresh candidate policy and 4 decisions of the random expert (observations, actions,
    masks) on a small synthetic env: what clone's refusals are tried on."""
    from prefgym.learned.imitation import expert_decisions
    from prefgym.learned.sb3_policy import CandidatePolicy

    env_options = {"budget": 3, "num_candidates": 6, "pool_size": 20, "num_samples": 50}
    env = gym.make("prefgym/Synthetic-v0", **env_options)
    data = expert_decisions("random", "prefgym/Synthetic-v0", env_options, 4, 0)
    return CandidatePolicy(env.observation_space, env.action_space, lambda _: 3e-4), *data


@pytest.mark.parametrize("options, error, name", [
    ({"learning_rate": float("nan")}, ValueError, "learning_rate"),  # torch's, unnamed
    ({"learning_rate": -1.0}, ValueError, "learning_rate"),
    ({"learning_rate": "0.001"}, TypeError, "learning_rate"),  # a bare '<=' TypeError
    ({"seed": "x"}, TypeError, "seed"),  # numpy's SeedSequence error
    ({"seed": -1}, ValueError, "seed"),  # numpy's "expected non-negative integer"
])
def test_clone_names_a_bad_learning_rate_or_seed(options, error, name):
    from prefgym.learned.imitation import clone

    policy, *data = random_decisions()
    with pytest.raises(error, match=f"^{name}: "):
        clone(policy, *data, epochs=1, **options)
    with pytest.raises(TypeError, match=r"^policy: expected a MaskableActorCriticPolicy"):
        clone(object(), *data)  # "'object' object has no attribute 'parameters'"


def test_clone_names_decisions_that_are_none_or_do_not_line_up():
    # none was numpy's "Mean of empty slice" and a ZeroDivisionError; masks of other
    # decisions a numpy broadcast error
    from prefgym.learned.imitation import clone

    policy, observations, actions, masks = random_decisions()
    with pytest.raises(ValueError, match=r"^actions: expected at least one decision"):
        clone(policy, {k: v[:0] for k, v in observations.items()}, actions[:0], masks[:0])
    with pytest.raises(ValueError, match=r"^masks: expected one row per action \(4\), got 3"):
        clone(policy, observations, actions, masks[:3])
    with pytest.raises(ValueError, match=r"^observations\['belief'\]: expected one row"):
        clone(policy, {**observations, "belief": observations["belief"][:2]}, actions, masks)


def test_one_pick_policies_refuse_a_batch_action_space():
    env = gym.make("prefgym/QueryKinds-v0", **KINDS)
    batch = gym.spaces.MultiDiscrete([env.action_space.n] * 2)
    with pytest.raises(TypeError, match="action_space: a KindPolicy picks one action"):
        KindPolicy(env.observation_space, batch, lambda _: 3e-4)
    agents = gym.make("prefgym/Synthetic-v0", batch_size=2, num_candidates=8).observation_space
    slots = gym.spaces.Dict({**agents.spaces, "slot": gym.spaces.Box(0.0, 1.0, (2,))})
    with pytest.raises(TypeError, match="action_space: a SlotPolicy picks one action"):
        SlotPolicy(slots, gym.spaces.MultiDiscrete([8, 8]), lambda _: 3e-4)


def test_an_expert_that_cannot_act_in_the_env_fails_before_any_file(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="env: mutual_information scores one candidate list"):
        train(TrainConfig(env_id="prefgym/QueryKinds-v0", imitate="mutual_information",
                          imitate_decisions=10, steps=256, out=str(out), env_options=KINDS))
    assert not out.exists()  # it left checkpoints and logs, and a rerun was refused
    with pytest.raises(ValueError, match="imitate: .*not a learned policy"):
        train(TrainConfig(imitate="ppo:model.zip", steps=256, out=str(out)))


@pytest.mark.parametrize("expert, message", [
    ("mi_per_second", "imitate: mi_per_second chooses among kinds of question"),
    ("disagreement", "imitate: 'disagreement' plans slates from the whole pool"),
    ("thompson+dpp", "imitate: 'thompson\\+dpp' plans slates"),
])
def test_an_expert_that_cannot_be_cloned_is_named_as_imitate(tmp_path, expert, message):
    # it said "policy: …" (no flag of prefgym train), or "env: … make the env with
    # action_mode='slates'", which training refuses
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=f"^{message}"):
        train(TrainConfig(imitate=expert, imitate_decisions=10, steps=256, out=str(out),
                          env_options={"pool_size": 30, "num_candidates": 4, "budget": 4,
                                       "num_samples": 100}, n_envs=2, eval_seeds=2))
    assert not out.exists()


@pytest.mark.parametrize("env", [None, "prefgym/Synthetic-v0", 5])
def test_setting_baselines_names_an_env_that_is_not_one(env):
    # it was "AttributeError: 'NoneType' object has no attribute 'batch_size'"
    with pytest.raises(TypeError, match=r"^env: expected a QuerySelectionEnv"):
        setting_baselines(env)


def test_setting_baselines_refuses_a_wrapped_env_by_name():
    with pytest.raises(TypeError, match=r"^env: expected a QuerySelectionEnv .*unwrapped"):
        setting_baselines(gym.make("prefgym/Synthetic-v0"))
