"""The tiring, skipping teacher and the mutual information that knows its skips."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import prefgym  # noqa: F401  (registers the env ids)
from prefgym import NoisyTeacher, Preference, Query
from prefgym import acquisition as acq
from prefgym.baselines import BaselinePolicy
from prefgym.envs import setting_ids
from prefgym.optimizer import QueryOptimizer
from prefgym.users import TIRING_TEACHER


def _pair(a, b) -> Query:
    return Query(Preference(2), np.array([a, b], dtype=float))


def test_near_ties_are_skipped_and_counted() -> None:
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3, skip_ties=0.5)
    rng = np.random.default_rng(0)
    assert teacher.respond(_pair([0.2, 9.0], [0.6, -9.0]), rng) is None  # gap 0.4
    assert teacher.respond(_pair([0.0, 0.0], [0.6, 0.0]), rng) == 1  # gap 0.6
    assert teacher.respond(_pair([0.5, 0.0], [0.0, 0.0]), rng) == 0  # exactly 0.5: answered
    # A slate of three is skipped when its two best members are near-tied, whatever the third.
    triple = Query(Preference(3), np.array([[2.0, 0.0], [1.8, 0.0], [-5.0, 0.0]]))
    assert teacher.respond(triple, rng) is None
    assert teacher.questions == 4  # skips count: watching the clips is what tires


def test_mistake_rate_grows_with_questions_up_to_a_half() -> None:
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3, mistake_rate=0.05, fatigue=0.1)
    assert teacher.current_mistake_rate == 0.05
    rates = []
    for _ in range(7):
        rates.append(teacher.current_mistake_rate)
        teacher.respond(_pair([1.0, 0.0], [0.0, 0.0]), np.random.default_rng(1))
    np.testing.assert_allclose(rates, [0.05, 0.15, 0.25, 0.35, 0.45, 0.5, 0.5])


def test_a_tired_teacher_answers_wrongly_half_of_the_time() -> None:
    # β = 1000: the softmax answer is certain, so every wrong answer is a fatigue mistake.
    teacher = NoisyTeacher([1.0, 0.0], beta=1e3, fatigue=0.25)
    query = _pair([1.0, 0.0], [0.0, 0.0])
    rng = np.random.default_rng(2)
    answers = np.array([teacher.respond(query, rng) for _ in range(4000)])
    assert answers[0] == 0  # rested: no mistake possible
    wrong = answers[2:].mean()  # from the third question on the rate is 0.5
    assert abs(wrong - 0.5) <= 3 * math.sqrt(0.25 / 3998)


@pytest.mark.parametrize(("options", "name"), [
    ({"skip_ties": -0.1}, "skip_ties"), ({"fatigue": -1.0}, "fatigue"),
    ({"fatigue": float("nan")}, "fatigue"), ({"skip_ties": "0.5"}, "skip_ties"),
    ({"skip_below": "a"}, "skip_below"), ({"skip_below": True}, "skip_below"),
    ({"skip_below": float("inf")}, "skip_below"),
])
def test_bad_teacher_options_are_named(options, name) -> None:
    with pytest.raises((ValueError, TypeError), match=name):
        NoisyTeacher([1.0, 0.0], **options)
    with pytest.raises((ValueError, TypeError), match=f"teacher: {name}"):  # at make, not reset
        gym.make("prefgym/Synthetic-v0", teacher=options)


def test_the_teacher_options_are_those_checked_at_make() -> None:
    options = {"mistake_rate": 0.1}
    env = gym.make("prefgym/Synthetic-v0", teacher=options, budget=3)
    options["mistake_rate"] = 5.0  # the env kept the caller's dict: reset made this teacher
    env.reset(seed=0)
    assert env.unwrapped.user.mistake_rate == 0.1
    assert env.unwrapped.config["teacher"] == {"mistake_rate": 0.1}


def test_an_unknown_teacher_option_is_named_at_make() -> None:
    with pytest.raises(ValueError, match=r"teacher: unknown NoisyTeacher option\(s\) \['nope'\]"):
        gym.make("prefgym/Synthetic-v0", teacher={"nope": 1})


def test_answered_information_hand_computed() -> None:
    # One pair, two equally likely samples: under the first the gap is 2 (answered), under
    # the second 0.1 (skipped below 0.5), so half of the mutual information is expected.
    utilities = np.array([[[2.0, 0.0], [0.0, 0.1]]])  # (C=1, M=2, K=2)
    log_probs = Preference(2).log_likelihoods(utilities, 1.0)
    weights = np.array([0.5, 0.5])
    information = acq.mutual_information(log_probs, weights)
    p = 1 / (1 + np.exp(-2.0)), 1 / (1 + np.exp(0.1))  # P(first wins) under each sample
    mean = (p[0] + p[1]) / 2

    def entropy(q):
        return -(q * np.log2(q) + (1 - q) * np.log2(1 - q))

    np.testing.assert_allclose(information, [entropy(mean) - (entropy(p[0]) + entropy(p[1])) / 2])
    np.testing.assert_allclose(acq.answered_information(log_probs, utilities, weights, 0.5),
                               0.5 * information)
    np.testing.assert_array_equal(acq.answered_information(log_probs, utilities, weights, 0.0),
                                  information)
    np.testing.assert_array_equal(acq.answered_information(log_probs, utilities, weights, 3.0),
                                  [0.0])


def test_skip_aware_scores_avoid_a_sure_near_tie() -> None:
    # Pair (0, 1): the samples split on a gap of ±0.45 — informative but always skipped.
    # Pair (2, 3): 3 of 10 samples see +2, 7 see −2 — a little less informative, answered.
    pool_utilities = np.zeros((4, 10))
    pool_utilities[0] = np.where(np.arange(10) < 5, 0.45, -0.45)
    pool_utilities[2] = np.where(np.arange(10) < 3, 2.0, -2.0)
    pool_utilities *= 10  # β = 10
    slates = np.array([[0, 1], [2, 3]])
    weights = np.full(10, 0.1)
    rng = np.random.default_rng(0)
    plain = acq.block_scores("mutual_information", slates, pool_utilities, weights,
                             Preference(2), 1.0, rng)
    aware = acq.block_scores("mutual_information", slates, pool_utilities, weights,
                             Preference(2), 1.0, rng, skip_within=10 * 0.5)
    assert plain[0] > plain[1] > 0.8
    np.testing.assert_allclose(aware, [0.0, plain[1]])


@pytest.mark.parametrize(("options", "message"), [
    ({"acquisition": "volume_removal", "skip_within": 0.5}, "skip_within"),
    ({"search": True, "skip_within": 0.5}, "skip_within"),
    ({"skip_within": -0.5}, "skip_within"),
])
def test_optimizer_refuses_skip_models_it_cannot_use(options, message) -> None:
    with pytest.raises(ValueError, match=message):
        QueryOptimizer(**options)


def test_tiring_teacher_env_and_the_skip_aware_baseline() -> None:
    assert setting_ids() == ["prefgym/TiringTeacher-v0", "prefgym/QueryKinds-v0"]
    env = gym.make("prefgym/TiringTeacher-v0", budget=12, num_candidates=16, pool_size=60)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    policy = BaselinePolicy("mutual_information", skip_ties=TIRING_TEACHER["skip_ties"])
    assert policy.name == "mutual_information(skips<0.5)"
    observation, _ = env.reset(seed=3)
    policy.reset(3)
    teacher = env.unwrapped.user
    assert isinstance(teacher, NoisyTeacher) and teacher.fatigue == 0.01
    assert teacher.questions == 0  # the 100 held-out questions did not tire it
    answers, done = [], False
    while not done:
        action = policy(observation, env)
        slate = env.unwrapped.candidate_slates[action]
        rewards = teacher.reward(env.unwrapped.trajectories.features[slate])
        observation, _, done, _, info = env.step(action)
        answers.append(info["answer"][0])
        assert (info["answer"][0] is None) == (abs(rewards[0] - rewards[1]) < 0.5)
        assert info["expected_bits"][0] == 0.0 or info["answer"][0] is not None
    assert teacher.questions == 12 and teacher.current_mistake_rate == pytest.approx(0.12)
    assert 0 <= info["heldout_accuracy"] <= 1
    with pytest.raises(ValueError, match="^skip_ties: only mutual information"):
        BaselinePolicy("volume_removal", skip_ties=0.5)
    for options, error, name in (({"num_candidates": -5}, ValueError, "num_candidates"),
                                 ({"top_candidates": "x"}, TypeError, "top_candidates"),
                                 ({"skip_ties": -1.0}, ValueError, "skip_ties")):
        with pytest.raises(error, match=f"^{name}: "):  # at construction, not at the first step
            BaselinePolicy("mutual_information", **options)


def test_a_teacher_does_not_pretend_to_draw_answers_in_bulk():
    # the inherited softmax draw had no mistakes, skips or fatigue
    teacher = NoisyTeacher([1.0, 0.0], beta=1e6, mistake_rate=0.45, skip_ties=0.5)
    with pytest.raises(NotImplementedError, match="respond"):
        teacher.draw_responses(Preference(2), np.zeros((3, 2, 2)), np.random.default_rng(0))


def test_the_skip_aware_baseline_refuses_a_belief_that_learns_beta() -> None:
    # β_m·w·φ gaps against 0.5·β: a sample with β_m = 10 would expect answers to gaps of
    # 0.05 in w·φ, one with β_m = 0.1 skips below 5 — not the teacher's skips below 0.5
    env = gym.make("prefgym/TiringTeacher-v0", learn_beta=True, budget=3, num_candidates=8,
                   pool_size=30, num_samples=50)
    observation, _ = env.reset(seed=0)
    assert np.ptp(env.unwrapped.belief.betas) > 1.0
    policy = BaselinePolicy("mutual_information", skip_ties=0.5)
    with pytest.raises(ValueError, match=r"^skip_ties: .*learn_beta=True"):
        policy(observation, env)
    assert 0 <= BaselinePolicy("mutual_information")(observation, env) < 8  # no skips: fine
