"""Choosing the kind of question under a time budget: the env, its baselines and measures."""

from __future__ import annotations

import copy
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.special import softmax

import prefgym  # noqa: F401  (registers the env ids)
from prefgym import acquisition as acq
from prefgym.baselines import InformationPerSecondPolicy
from prefgym.envs.query_kinds_env import QueryKindsEnv
from prefgym.evaluation import episode_auc, evaluate
from prefgym.policies import make
from prefgym.queries import Query
from prefgym.query_kinds import QUERY_KINDS, demonstration_information
from prefgym.stats import area_under_time_curve

SMALL = {"pool_size": 30, "num_candidates": 4, "num_samples": 100}


def small_env(**options) -> QueryKindsEnv:
    return gym.make("prefgym/QueryKinds-v0", **{**SMALL, **options}).unwrapped


def test_the_registered_env_passes_the_checker():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(small_env(time_budget=40.0), skip_render_check=True)


@pytest.mark.parametrize("pool_size", [3, 4])
def test_a_pool_with_fewer_slates_than_candidates_passes_the_checker(pool_size):
    # C(4, 3) = 4 triples and C(3, 3) = 1 are fewer than the 16 candidates per kind
    env = gym.make("prefgym/QueryKinds-v0", pool_size=pool_size, num_samples=20).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
    assert env.observation_space["best_of_3_candidates"].shape[0] == math.comb(pool_size, 3)


def test_actions_are_laid_out_kind_after_kind_with_their_costs():
    env = small_env()
    observation, info = env.reset(seed=0)
    assert env.action_space == gym.spaces.Discrete(4 * 4 + 1)
    assert env.action_start == {"preference": 0, "weak": 4, "best_of_3": 8, "ranking_3": 12,
                                "demonstration": 16}
    assert [env.kind_of(a) for a in (0, 5, 11, 12, 16)] == [
        "preference", "weak", "best_of_3", "ranking_3", "demonstration"]
    seconds = np.repeat([6.0, 7.0, 10.0, 13.0, 30.0], [4, 4, 4, 4, 1])
    np.testing.assert_allclose(observation["costs"], seconds / 180.0, rtol=1e-6)
    np.testing.assert_array_equal(observation["kinds"].argmax(axis=1),
                                  np.repeat(np.arange(5), [4, 4, 4, 4, 1]))
    assert env.budget == 30  # 180 s of the cheapest question, 6 s
    assert env.kind_candidates["ranking_3"].shape == (4, 3)
    assert observation["belief"][-1] == 0.0 and info["seconds_used"] == 0.0


def test_time_is_spent_unaffordable_kinds_are_masked_and_the_episode_ends():
    env = small_env(time_budget=20.0)
    env.reset(seed=1)
    observation, reward, terminated, _, info = env.step(12)  # rank three: 13 s
    assert info["kind"] == ["ranking_3"] and info["seconds_used"] == 13.0 and not terminated
    assert len(info["answer"][0]) == 3  # a ranking of the three
    mask = observation["action_mask"]  # 7 s left: pairs (6 s) and weak pairs (7 s) only
    assert mask[:8].all() and not mask[8:].any()
    assert info["seconds_left"] == 7.0
    observation, reward, terminated, _, info = env.step(0)
    assert terminated and info["seconds_used"] == 19.0 and info["num_queries"] == 2
    assert 0.0 <= info["heldout_accuracy"] <= 1.0


def test_a_masked_action_spends_its_kinds_time_and_asks_nothing():
    env = small_env(time_budget=20.0)
    env.reset(seed=2)
    env.step(12)
    _, reward, _, _, info = env.step(8)  # best of three: 10 s, but only 7 s are left
    assert info["invalid_actions"] == 1 and info["query"] == [] and reward == 0.0
    assert info["seconds_used"] == 23.0


def test_asking_a_pair_leaves_out_that_pair_only_not_the_triple_with_its_key():
    # slate_keys gives pair (1, 2) and triple (0, 1, 2) the same key (1·N + 2)
    env = QueryKindsEnv("synthetic", pool_size=4, num_candidates=10, num_samples=20,
                        query_kinds=["preference", "best_of_3"])
    env.reset(seed=0)
    pairs, triples = env.unwrapped._actions.lists
    every_triple = [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]
    assert sorted(map(sorted, triples.slates.tolist())) == every_triple
    (place,) = [i for i, slate in enumerate(pairs.slates.tolist()) if sorted(slate) == [1, 2]]
    env.step(place)  # the pairs come first
    assert env.unwrapped.asked_slates[0] in ((1, 2), (2, 1))
    legal_pairs = pairs.slates[pairs.mask.astype(bool)].tolist()
    assert len(legal_pairs) == 5 and [1, 2] not in map(sorted, legal_pairs)
    legal_triples = triples.slates[triples.mask.astype(bool)].tolist()
    assert sorted(map(sorted, legal_triples)) == every_triple


def test_the_observations_bits_are_the_mutual_information_of_each_candidate():
    env = small_env()
    observation, _ = env.reset(seed=3)
    belief, pool = env.belief, env.trajectories
    for name, start in env.action_start.items():
        kind = QUERY_KINDS[name]
        if kind.query_type is None:
            expected = [demonstration_information(belief, pool)]
        else:
            slates = env.kind_candidates[name]
            utilities = belief.utilities(pool.features[slates]).transpose(0, 2, 1)
            expected = acq.mutual_information(kind.query_type.log_likelihoods(
                utilities, belief.delta), belief.weights)
        width = len(expected)
        np.testing.assert_allclose(observation["bits"][start:start + width], expected,
                                   rtol=1e-6)


def test_action_bits_score_the_candidates_under_any_belief():
    env = small_env()
    with pytest.raises(RuntimeError, match="action_bits: call reset"):
        env.action_bits()
    observation, _ = env.reset(seed=3)
    np.testing.assert_allclose(env.action_bits(), observation["bits"], rtol=1e-6)
    updated = copy.deepcopy(env.belief)
    slate = env.kind_candidates["preference"][0]
    updated.update(Query.from_pool(QUERY_KINDS["preference"].query_type, slate,
                                   env.trajectories), 0)
    bits = env.action_bits(updated)
    start = env.action_start["weak"]
    slates = env.kind_candidates["weak"]
    utilities = updated.utilities(env.trajectories.features[slates]).transpose(0, 2, 1)
    expected = acq.mutual_information(QUERY_KINDS["weak"].query_type.log_likelihoods(
        utilities, updated.delta), updated.weights)
    np.testing.assert_allclose(bits[start:start + len(slates)], expected, rtol=1e-12)
    assert not np.allclose(bits, env.action_bits())  # the env's own belief is untouched
    with pytest.raises(TypeError, match="belief: expected a prefgym belief"):
        env.action_bits("belief")
    with pytest.raises(ValueError, match="belief: d = 3"):
        env.action_bits(prefgym.ParticleBelief(3, 8))
    gp = prefgym.make_belief("gp", env.trajectories, 8)
    with pytest.raises(ValueError, match="demonstration's information needs a belief over "
                                         "linear weights"):
        env.action_bits(gp)
    no_demos = small_env(query_kinds=["preference", "best_of_3"])
    no_demos.reset(seed=3)
    assert no_demos.action_bits(gp).shape == (no_demos.action_space.n,)


def test_demonstration_information_hand_computed():
    env = small_env()
    env.reset(seed=4)
    belief, pool = env.belief, env.trajectories
    probabilities = softmax(belief.beta_demo * belief.samples @ pool.features.T, axis=1)
    marginal = belief.weights @ probabilities
    information = (belief.weights @ np.sum(probabilities * np.log2(probabilities / marginal),
                                           axis=1))
    assert demonstration_information(belief, pool) == pytest.approx(information, rel=1e-9)
    with pytest.raises(ValueError, match="^pool: features have d = 3"):  # a matmul error
        demonstration_information(belief, prefgym.TrajectorySet(np.ones((5, 3))))
    with pytest.raises(TypeError, match="^pool: expected a TrajectorySet"):
        demonstration_information(belief, pool.features)


def test_a_demonstration_over_a_large_pool_needs_no_samples_by_pool_array():
    import tracemalloc

    rng = np.random.default_rng(0)
    pool = prefgym.TrajectorySet(rng.standard_normal((20_000, 4)))
    belief = prefgym.ParticleBelief(dim=4, num_samples=200, rng=rng)
    samples, weights = belief.samples.copy(), belief.weights.copy()
    tracemalloc.start()
    bits = demonstration_information(belief, pool)
    belief.add_demonstrations(pool.features[[7]], pool)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 64 * 2**20  # (M, N) utilities, log-probabilities, ...: a 153 MiB peak
    probabilities = softmax(belief.beta_demo * samples @ pool.features.T, axis=1)
    marginal = weights @ probabilities
    information = weights @ np.sum(probabilities * np.log2(probabilities / marginal), axis=1)
    assert bits == pytest.approx(information, rel=1e-9)
    np.testing.assert_allclose(belief.weights, weights * probabilities[:, 7]
                               / (weights * probabilities[:, 7]).sum(), rtol=1e-9)


def test_a_demonstration_conditions_the_belief_on_the_shown_trajectory():
    env = small_env()
    observation, _ = env.reset(seed=5)
    samples, weights = env.belief.samples.copy(), env.belief.weights.copy()
    _, _, _, _, info = env.step(16)
    assert info["kind"] == ["demonstration"] and info["query"] == [()]
    assert isinstance(info["answer"][0], int) and 0 <= info["answer"][0] < 30
    assert info["expected_bits"] == [pytest.approx(float(observation["bits"][16]), rel=1e-6)]
    assert info["seconds_used"] == 30.0 and env.asked_slates == [()]
    # Before any answer the particles are reweighted by the demonstration's likelihood,
    # P(i | w) = softmax_j(β_D w·φ_j) at the shown i.
    likelihood = softmax(env.belief.beta_demo * samples @ env.trajectories.features.T,
                         axis=1)[:, info["answer"][0]]
    np.testing.assert_array_equal(env.belief.samples, samples)
    np.testing.assert_allclose(env.belief.weights, weights * likelihood
                               / (weights * likelihood).sum(), rtol=1e-9)


@pytest.mark.parametrize(("options", "name"), [
    ({"query_kinds": ["pairs"]}, "query_kinds"), ({"query_kinds": []}, "query_kinds"),
    ({"query_kinds": "weak"}, "query_kinds"),
    ({"query_kinds": ["weak", "weak"]}, "query_kinds"),
    ({"query_costs": {"weak": 0.0}}, "query_costs"),
    ({"query_costs": {"ranking_3": 5.0}, "query_kinds": ["weak"]}, "query_costs"),
    ({"time_budget": 5.0}, "time_budget"), ({"time_budget": -1.0}, "time_budget"),
    ({"batch_size": 2}, "batch_size"), ({"action_mode": "slates"}, "action_mode"),
    ({"num_candidates": None}, "num_candidates"),
    ({"candidate_search": True}, "candidate_search: this env draws"),
    ({"focus_candidates": 20}, "focus_candidates: this env draws"),
    ({"belief": "gp"}, "query_kinds"),  # a demonstration needs a linear belief
    ({"pool_size": 2, "query_kinds": ["preference", "best_of_3"]},
     r"query_kinds: best_of_3 show more trajectories than the pool holds \(2\)"),
    ({"query_costs": {"weak": "a"}}, "query_costs: expected numbers"),
    ({"query_costs": {"weak": True}}, "query_costs: expected numbers"),
    # arrays were compared with the one value taken: numpy's "truth value ... ambiguous"
    ({"batch_size": np.array([1, 2])}, "^batch_size: expected an integer, got ndarray"),
    ({"action_mode": np.array(["candidates", "slates"])}, "^action_mode: unknown value"),
    ({"candidate_search": np.array([1, 0])}, "^candidate_search: expected True or False"),
    ({"batch_size": "1"}, "^batch_size: expected an integer, got str"),
])
def test_bad_options_are_named(options, name):
    with pytest.raises((ValueError, TypeError), match=name):
        small_env(**options)


def test_chosen_kinds_and_costs_and_ask_is_refused():
    env = small_env(query_kinds=["weak", "preference"], query_costs={"weak": 4.0},
                    time_budget=12.0)
    observation, _ = env.reset(seed=6)
    assert [kind.name for kind in env.kinds] == ["preference", "weak"]  # registry order
    np.testing.assert_allclose(observation["costs"], np.repeat([6.0, 4.0], 4) / 12.0)
    assert env.budget == 3
    with pytest.raises(TypeError, match="ask"):
        env.ask([0, 1])


def test_information_per_second_takes_the_best_bits_per_second():
    env = small_env()
    observation, _ = env.reset(seed=7)
    seconds = observation["costs"].astype(float)
    assert InformationPerSecondPolicy()(observation, env) == int(np.argmax(
        observation["bits"] / seconds))
    weak = InformationPerSecondPolicy("weak")
    assert weak(observation, env) == 4 + int(np.argmax(observation["bits"][4:8]))
    env = small_env(time_budget=20.0)
    observation, _ = env.reset(seed=7)
    observation, *_ = env.step(12)  # 7 s left: no best-of-three is affordable
    assert InformationPerSecondPolicy("best_of_3")(observation, env) == 8  # wasted


@pytest.mark.parametrize("name", ["mi_per_second", "mutual_information[weak]"])
def test_kind_policies_refuse_an_env_without_kinds_by_name(name):
    env = gym.make("prefgym/Synthetic-v0", num_candidates=8)
    with pytest.raises(ValueError, match=r"needs prefgym/QueryKinds-v0"):
        evaluate(make(name), env, [0])


def test_time_curves_hold_their_last_value_to_the_horizon():
    # One episode: 0.2 before, 0.6 after a question ending at 10 s, 0.8 after one at 25 s;
    # the budget is 40 s. Trapezoids: (0.2+0.6)/2·10 + (0.6+0.8)/2·15 + 0.8·15 = 26.5.
    values = np.array([[0.2, 0.6, 0.8, 0.8]])
    seconds = np.array([[10.0, 25.0, np.nan]])
    np.testing.assert_allclose(area_under_time_curve(values, seconds, 40.0), [26.5 / 40])


def test_evaluate_records_the_persons_time_and_the_area_uses_it():
    env = gym.make("prefgym/QueryKinds-v0", **SMALL, time_budget=40.0)
    result = evaluate(InformationPerSecondPolicy("best_of_3"), env, [0, 1])
    np.testing.assert_array_equal(result.person_seconds[:, :4],
                                  [[10, 20, 30, 40], [10, 20, 30, 40]])
    assert np.isnan(result.person_seconds[:, 4:]).all()
    assert np.all(result.alignment[:, 4:] == result.alignment[:, 4:5])  # held
    expected = area_under_time_curve(result.alignment, result.person_seconds, 40.0)
    np.testing.assert_array_equal(episode_auc(result, env), expected)
    for measure in ("expected_bits", "heldout_accuracy"):  # a number; an IndexError
        with pytest.raises(ValueError, match="^measure: unknown value"):
            episode_auc(result, env, measure)


@pytest.mark.parametrize("name", ["mutual_information", "mutual_information+dpp",
                                  "volume_removal+successive_elimination",
                                  "mutual_information(skips<0.5)", "mi_per_second",
                                  "mutual_information[weak]"])
def test_policy_names_make_the_policy_they_name(name):
    assert make(name).name == name


@pytest.mark.parametrize(("name", "message"), [
    ("mutual_information+fast", "batch method 'fast'"), ("mutual_information[pairs]", "kind"),
    ("volume_removal(skips<0.5)", "skip_ties"), ("mutual_informaton", "policy"),
    ("mutual_information(skips<1.2.3)", "policy: the threshold .* is not a number"),
])
def test_bad_policy_names_are_named(name, message):
    with pytest.raises(ValueError, match=message):
        make(name)


def test_compare_stores_the_persons_time_and_summarises_over_it(tmp_path):
    from prefgym.benchmark import CompareConfig, compare
    from prefgym.report import record_areas, summarize

    config = CompareConfig(envs=("prefgym/QueryKinds-v0",), seeds=2,
                           policies=("mi_per_second", "mutual_information[ranking_3]"),
                           num_candidates=4, action_mode="candidates",
                           env_options={"pool_size": 30, "num_samples": 100,
                                        "time_budget": 40.0})
    episodes = compare(config, out_dir=tmp_path, progress=False)
    ranking = [e for e in episodes if e["policy"] == "mutual_information[ranking_3]"]
    assert [e["person_seconds"][:4] for e in ranking] == [[13, 26, 39, None]] * 2
    assert all(e["time_budget"] == 40.0 for e in episodes)
    rows = {row["policy"]: row for row in summarize(episodes, 1.0)}
    areas = record_areas(ranking, "alignment")
    assert rows["mutual_information[ranking_3]"]["auc"] == pytest.approx(areas.mean(), abs=1e-5)


@pytest.mark.parametrize("kinds, answers", [(None, 30), (["preference", "ranking_3"], 6)])
def test_the_bits_ceiling_is_the_env_questions_not_the_held_out_ones(tmp_path, kinds, answers):
    from prefgym.benchmark import CompareConfig, compare
    from prefgym.report import summarize

    options = {"pool_size": 30, "num_samples": 100, "time_budget": 40.0}
    config = CompareConfig(envs=("prefgym/QueryKinds-v0",), seeds=1,
                           policies=("mi_per_second",), num_candidates=4,
                           action_mode="candidates",
                           env_options={**options, **({"query_kinds": kinds} if kinds else {})})
    episodes = compare(config, out_dir=tmp_path, progress=False)
    # the pair's 1 bit (the held-out kind) was printed: a demonstration has N = 30
    # answers, a ranking of three 6
    assert summarize(episodes, 1.0)[0]["bits_ceiling"] == round(math.log2(answers), 5)
    assert small_env(**({"query_kinds": kinds} if kinds else {})).observation_space[
        "bits"].high.max() == np.float32(math.log2(answers))


def test_a_refused_reset_keeps_the_time_spent_and_a_user_who_cannot_demonstrate_is_refused():
    env = QueryKindsEnv()
    env.reset(seed=0)
    for _ in range(3):
        env.step(int(np.flatnonzero(env.action_masks())[0]))
    spent = env.seconds_used
    with pytest.raises(ValueError, match="true_weights"):
        env.reset(options={"true_weights": [1.0]})
    assert env.seconds_used == spent > 0  # was zeroed before the refusal

    class Answerer:  # answers, but cannot demonstrate
        def respond(self, query, rng):
            return 0

    with pytest.raises(ValueError, match=r"options\['user'\]: this env offers demonstrations"):
        QueryKindsEnv(reward="info_gain").reset(seed=0, options={"user": Answerer()})


def test_rgb_array_frames_after_every_kind_of_question():
    # a demonstration (no slate) raised IndexError; triples drew 2 of their 3 members
    env = QueryKindsEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frames = []
    for name in ("demonstration", "best_of_3", "preference", "ranking_3", "weak"):
        env.step(env.action_start[name])
        frames.append(env.render())
    assert all(frame.shape == (360, 640, 3) for frame in frames)
    assert len({frame.tobytes() for frame in frames}) == len(frames)
    bars = env._picture.bars
    assert len(bars) == 3  # the largest kind's members


def test_the_renders_show_the_time_spent_of_the_time_budget():
    # they showed "queries 1/30" only: the 30 questions the cheapest kind fits, while a
    # demonstration had spent 30 of the 180 s and the episode ends when the time does
    text = QueryKindsEnv(render_mode="ansi", pool_size=30, num_samples=100)
    picture = QueryKindsEnv(render_mode="rgb_array", pool_size=30, num_samples=100)
    for env in (text, picture):
        env.reset(seed=0)
        env.step(env.action_start["demonstration"])
        env.step(env.action_start["preference"])
    assert text.render().startswith("queries 2/30   seconds 36/180   alignment ")
    picture.render()
    assert picture._picture.heading.get_text().startswith("queries 2/30   seconds 36/180   ")


def test_the_text_render_before_reset_names_the_kinds_env():
    # it said "QuerySelectionEnv (not reset)", the base env's name
    assert QueryKindsEnv(render_mode="ansi").render() == "QueryKindsEnv (not reset)\n"


def test_the_budget_holds_every_question_the_time_pays_for():
    # 0.3 / 0.1 is 2.9999999999999996 in floats: the budget was 2 and the episode ended with
    # 0.1 s and four legal actions left
    env = QueryKindsEnv(query_kinds=("preference",), query_costs={"preference": 0.1},
                        time_budget=0.3, pool_size=10, num_candidates=4)
    assert env.budget == 3
    observation, _ = env.reset(seed=0)
    for step in range(3):
        observation, _, terminated, _, info = env.step(int(observation["action_mask"].argmax()))
        assert terminated == (step == 2)
    assert info["num_queries"] == 3 and not observation["action_mask"].any()


def test_each_slate_kind_gets_c_candidates_of_its_own_size():
    # a pool of 6 has 15 pairs and 20 triples: the triples' lists were cut to the pairs' 15
    env = QueryKindsEnv(pool_size=6, num_candidates=16)
    sizes = {name: len(slates) for name, slates in env.kind_candidates.items()}
    assert sizes == {"preference": 15, "weak": 15, "best_of_3": 16, "ranking_3": 16}
    assert env.observation_space["best_of_3_candidates"].shape[0] == 16
    ranked = QueryKindsEnv(pool_size=3, query_type="ranking", query_size=3)
    assert {name: len(slates) for name, slates in ranked.kind_candidates.items()} == {
        "preference": 3, "weak": 3, "best_of_3": 1, "ranking_3": 1}


def test_an_env_of_demonstrations_only_renders_and_passes_the_checker():
    # with no slate kind the picture divided by a largest slate of 0
    env = gym.make("prefgym/QueryKinds-v0", query_kinds=("demonstration",), pool_size=30,
                   num_samples=100, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker's render warnings are not the point
        check_env(env)
    env.reset(seed=0)
    env.step(0)
    assert env.render().shape == (360, 640, 3)


def test_a_time_budget_of_more_questions_than_an_episode_holds_is_refused():
    with pytest.raises(ValueError, match="^time_budget: 1e[+]06 s holds 1,000,000 questions"):
        QueryKindsEnv(query_kinds=("preference",), query_costs={"preference": 1.0},
                      time_budget=1e6)
    assert QueryKindsEnv(query_kinds=("preference",), query_costs={"preference": 1.0},
                         time_budget=1e6, budget=50).budget == 50


@pytest.mark.parametrize("change, error, named", [
    (lambda observation: None, TypeError, r"observation: expected the env's observation"),
    (lambda observation: {k: v for k, v in observation.items() if k != "bits"}, ValueError,
     r"observation: expected the env's keys .*'bits'"),
    (lambda observation: {**observation, "action_mask": observation["action_mask"][:-1]},
     ValueError, r"observation\['action_mask'\]: expected shape \(17,\) \(the env's actions\), "
                 r"got \(16,\)"),
])
def test_the_per_second_policy_names_an_observation_not_the_envs(change, error, named):
    # a missing key was a KeyError, a short mask numpy's "operands could not be broadcast"
    env = gym.make("prefgym/QueryKinds-v0", **SMALL)
    observation, _ = env.reset(seed=0)
    with pytest.raises(error, match=f"^{named}"):
        make("mi_per_second")(change(observation), env)


@pytest.mark.parametrize("seed, error", [("x", TypeError), (True, TypeError), (-1, ValueError)])
def test_the_per_second_policy_reset_names_a_bad_seed(seed, error):
    # taken silently, where every other policy's reset(seed) names it
    with pytest.raises(error, match=r"^seed: expected an int ≥ 0 or None"):
        make("mi_per_second").reset(seed)
