"""Non-linear people and beliefs end to end: the env (every query type x belief, rewards,
info keys, errors, determinism, observation), compare with several beliefs, and the CLI."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import scipy.stats
from conftest import prefgym_in_process
from gymnasium.utils.env_checker import check_env

import prefgym  # noqa: F401  (registers the envs)
from prefgym.belief_factory import BELIEFS, LINEAR_BELIEFS
from prefgym.benchmark import CompareConfig, compare
from prefgym.envs.observation import fitted_weights, member_statistics
from prefgym.metrics import answer_accuracy, mean_utilities
from prefgym.policies import make as make_policy
from prefgym.report import format_table, summarize
from prefgym.users import FunctionUser

SYNTH = "prefgym/Synthetic-v0"
SMALL = {"particles": 40, "mcmc": 20, "gp": 16, "ensemble": 3}


def _env(belief="particles", person="linear", budget=3, **options):
    options.setdefault("pool_size", 30)
    options.setdefault("num_candidates", 16)
    return gym.make(SYNTH, budget=budget, belief=belief, person=person,
                    num_samples=SMALL[belief], **options)


def _episode(env, seed):
    """Run a whole episode choosing candidate 0 each step; (reset info, step results)."""
    _, info = env.reset(seed=seed)
    steps = []
    done = False
    while not done:
        _, reward, done, truncated, step_info = env.step(0)
        assert not truncated
        steps.append((reward, step_info))
    return info, steps


def _same(a, b):
    """Infos equal, NaN == NaN, arrays elementwise."""
    assert a.keys() == b.keys()
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, np.ndarray) or isinstance(x, list | tuple):
            np.testing.assert_array_equal(np.asarray(x, dtype=object if key in ("query", "answer")
                                                     else None),
                                          np.asarray(y, dtype=object if key in ("query", "answer")
                                                     else None), err_msg=key)
        elif isinstance(x, float) and np.isnan(x):
            assert np.isnan(y), key
        else:
            assert x == y, key


# ---------------------------------------------------------------- 1. query types x beliefs
QUERY_TYPES = [("preference", 2), ("preference", 3), ("weak", 2), ("ranking", 3)]


@pytest.mark.parametrize("belief", BELIEFS)
@pytest.mark.parametrize(("query_type", "size"), QUERY_TYPES)
def test_every_query_type_with_every_belief(belief, query_type, size):
    env = _env(belief, query_type=query_type, query_size=size)
    info, steps = _episode(env, seed=3)
    assert len(steps) == 3
    for _, step_info in [(None, info), *steps]:
        assert -1.0 <= step_info["kendall_tau"] <= 1.0
        assert 0.0 <= step_info["regret"] <= 1.0
    last = steps[-1][1]
    assert last["num_queries"] == 3
    answered = sum(a is not None for _, s in steps for a in s["answer"])
    assert answered >= 1
    assert env.unwrapped.belief.num_answers == answered
    assert ("alignment" in last) == (belief in LINEAR_BELIEFS)


# ---------------------------------------------------------------- 2. env checker
@pytest.mark.parametrize("env_id, kwargs", [
    (SYNTH, {"person": "gp", "belief": "gp", "num_samples": 16, "pool_size": 30}),
    (SYNTH, {"belief": "ensemble", "num_samples": 3, "pool_size": 30}),
    ("prefgym/Driver-v0", {"person": "driver_speed_band", "num_samples": 40}),
])
def test_check_env(env_id, kwargs):
    env = gym.make(env_id, budget=4, num_candidates=16, **kwargs)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize(("env_id", "person"), [("prefgym/Driver-v0", "driver_speed_band"),
                                                ("prefgym/MountainCar-v0", "mountaincar_height")])
def test_domain_person_on_its_pool(env_id, person):
    env = gym.make(env_id, budget=3, num_candidates=16, person=person, num_samples=40)
    assert env.unwrapped.reward_mode == "ranking"
    info, steps = _episode(env, seed=0)
    assert "alignment" not in info and -1 <= info["kendall_tau"] <= 1
    assert type(env.unwrapped.user).__name__ == "FunctionUser"
    assert env.unwrapped.user.weights is None
    assert 0.0 <= steps[-1][1]["heldout_accuracy"] <= 1.0


# ---------------------------------------------------------------- 3. rewards
@pytest.mark.parametrize("belief", ["particles", "gp"])
def test_ranking_reward_sums_to_change_in_tau(belief):
    env = _env(belief, person="gp", budget=5, reward="ranking")
    assert env.unwrapped.reward_mode == "ranking"
    info, steps = _episode(env, seed=11)
    total = sum(reward for reward, _ in steps)
    change = steps[-1][1]["kendall_tau"] - info["kendall_tau"]
    assert total == pytest.approx(change, abs=1e-12)
    # each step's reward is that step's change
    taus = [info["kendall_tau"]] + [s["kendall_tau"] for _, s in steps]
    np.testing.assert_allclose([r for r, _ in steps], np.diff(taus), atol=1e-12)
    assert any(r != 0.0 for r, _ in steps) or len(set(taus)) == 1


@pytest.mark.parametrize(("belief", "person", "expected"), [
    ("particles", "linear", "alignment"), ("mcmc", "linear", "alignment"),
    ("particles", "gp", "ranking"), ("gp", "linear", "ranking"),
    ("ensemble", "linear", "ranking"), ("gp", "gp", "ranking")])
def test_default_reward(belief, person, expected):
    assert _env(belief, person=person).unwrapped.reward_mode == expected


def test_alignment_reward_with_gp_person_refused():
    with pytest.raises(ValueError, match="^reward:"):
        _env("particles", person="gp", reward="alignment")
    with pytest.raises(ValueError, match="^reward:"):
        _env("gp", person="linear", reward="alignment")


# ---------------------------------------------------------------- 4. info keys
def test_info_keys_linear_and_gp_person():
    _, info = _env().reset(seed=0)
    for key in ("alignment", "mean_cosine", "kendall_tau", "regret"):
        assert key in info and np.isfinite(info[key]), key
    _, info = _env(person="gp").reset(seed=0)
    assert "alignment" not in info and "mean_cosine" not in info
    assert "kendall_tau" in info and "regret" in info
    _, steps = _episode(_env(person="gp"), seed=0)
    assert "alignments" not in steps[-1][1] and "kendall_taus" in steps[-1][1]


def test_function_user_through_options():
    env = _env("gp", reward="ranking")
    user = FunctionUser(lambda x: np.sin(x[:, 0]) + x[:, 1] ** 2, dim=4)
    _, info = env.reset(seed=1, options={"user": user})
    assert env.unwrapped.user is user
    pool = env.unwrapped.trajectories
    truth = user.reward(pool.features)
    expected = scipy.stats.kendalltau(mean_utilities(env.unwrapped.belief, pool.features),
                                      truth).statistic
    assert info["kendall_tau"] == pytest.approx(expected, abs=1e-12)
    rewards, done = [], False
    while not done:
        _, reward, done, _, info = env.step(0)
        rewards.append(reward)
    assert "heldout_accuracy" not in info  # a given user is never asked held-out questions
    assert np.isfinite(sum(rewards))


def test_user_without_reward_and_ranking_refused():
    class Responder:
        weights = None

        def respond(self, query, rng):
            return 0

    env = _env("gp", reward="ranking")
    with pytest.raises(ValueError, match="user"):
        env.reset(seed=0, options={"user": Responder()})


@pytest.mark.parametrize("belief", ["particles", "gp", "ensemble"])
def test_heldout_accuracy_last_step_only(belief):
    env = _env(belief, person="gp", budget=4)
    info, steps = _episode(env, seed=5)
    assert "heldout_accuracy" not in info
    for _, step_info in steps[:-1]:
        assert "heldout_accuracy" not in step_info
    accuracy = steps[-1][1]["heldout_accuracy"]
    assert 0.0 <= accuracy <= 1.0
    heldout = env.unwrapped._heldout
    assert len(heldout.responses) > 50
    kind = heldout.query_type
    queries = [prefgym.Query(kind, features) for features in heldout.features]
    answers = [kind.answer(int(r)) for r in heldout.responses]
    assert accuracy == answer_accuracy(env.unwrapped.belief, queries, answers)


# ---------------------------------------------------------------- 5. tau and regret by hand
def test_tau_and_regret_by_hand_gp_person_ensemble():
    env = _env("ensemble", person="gp", budget=6)
    env.reset(seed=2)
    for action in range(3):
        _, _, _, _, info = env.step(action)
    belief, pool, user = env.unwrapped.belief, env.unwrapped.trajectories, env.unwrapped.user
    estimate = mean_utilities(belief, pool.features)
    np.testing.assert_allclose(estimate, belief.utilities(pool.features) @ belief.weights,
                               atol=1e-12)
    truth = user.reward(pool.features)
    tau = scipy.stats.kendalltau(estimate, truth).statistic
    assert info["kendall_tau"] == pytest.approx(tau, abs=1e-12)
    chosen = truth[int(np.argmax(estimate))]
    regret = (truth.max() - chosen) / (truth.max() - truth.min())
    assert info["regret"] == pytest.approx(regret, abs=1e-12)
    assert info["kendall_taus"] == [info["kendall_tau"]]


# ---------------------------------------------------------------- 6. errors
def test_domain_person_on_synthetic_pool():
    with pytest.raises(ValueError, match="driver_speed_band") as error:
        _env(person="driver_speed_band")
    assert "person" in str(error.value) and "driver" in str(error.value)


def test_unknown_names():
    with pytest.raises(ValueError, match="belief") as error:
        gym.make(SYNTH, pool_size=30, belief="kalman")
    assert "kalman" in str(error.value)
    with pytest.raises(ValueError, match="person") as error:
        gym.make(SYNTH, pool_size=30, person="nobody")
    assert "nobody" in str(error.value)


def test_function_user_names_non_finite_features_not_its_reward():
    user = FunctionUser(lambda x: x[:, 0] ** 2, dim=2)
    with pytest.raises(ValueError, match="^features: contains NaN"):
        user.reward([[np.nan, 1.0]])


def test_an_ensemble_of_one_is_refused_when_the_env_is_made():
    with pytest.raises(ValueError, match=r"num_samples: expected an integer ≥ 2, got 1"):
        gym.make(SYNTH, pool_size=30, belief="ensemble", num_samples=1)  # was: at reset


def test_gp_belief_checks_the_rows_it_is_given():
    from prefgym.gaussian_process import GaussianProcessBelief

    belief = GaussianProcessBelief(2, 5, rng=0)
    belief.update(prefgym.Query(prefgym.Preference(2), np.array([[0.0, 0.0], [1.0, 1.0]])), 0)
    with pytest.raises(ValueError, match=r"features: expected rows of d = 2"):
        belief.posterior(np.ones((3, 4)))  # was read as 6 rows of 2
    with pytest.raises(ValueError, match="features: contains NaN"):
        belief.posterior([[np.nan, 0.0]])
    with pytest.raises(ValueError, match="right: expected rows of d = 2"):
        belief.covariance(np.ones((2, 2)), np.ones((2, 3)))
    belief.update(prefgym.Query(prefgym.Preference(2), np.array([[-0.0, -0.0], [2.0, 1.0]])), 0)
    assert len(belief.latent_points) == 3  # −0.0 is 0.0: one latent point


def test_gp_utilities_of_memory_numpy_does_not_own_are_not_cached():
    from prefgym.gaussian_process import GaussianProcessBelief

    buffer = bytearray(np.zeros(8).tobytes())
    flat = np.frombuffer(buffer, dtype=np.float64)
    flat.flags.writeable = False
    rows = flat.reshape(4, 2)
    belief = GaussianProcessBelief(2, 3, rng=0)
    belief.utilities(rows)
    buffer[:] = np.full(8, 5.0).tobytes()  # written behind the read-only array's back
    np.testing.assert_array_equal(belief.utilities(rows), belief.utilities(rows.copy()))


def test_gp_defaults_on_a_pool_without_spread_name_the_pool():
    constant = prefgym.TrajectorySet(np.ones((5, 3)))
    with pytest.raises(ValueError, match="pool: every trajectory has the same features"):
        prefgym.make_belief("gp", constant, 8)
    assert prefgym.make_belief("gp", constant, 8, outputscale=1.0).num_samples == 8


def test_unknown_person_error_names_the_person_option():
    with pytest.raises(ValueError, match="^person:"):
        gym.make(SYNTH, pool_size=30, person="nobody")


@pytest.mark.parametrize(("option", "value"), [("num_demonstrations", 2), ("learn_beta", True)])
@pytest.mark.parametrize("belief", ["gp", "ensemble"])
def test_linear_only_options_refused(belief, option, value):
    with pytest.raises(ValueError, match=f"^{option}:"):
        _env(belief, **{option: value})


def test_teacher_and_true_weights_with_gp_person():
    with pytest.raises(ValueError, match="^teacher:"):
        _env(person="gp", teacher={"mistake_rate": 0.1})
    env = _env(person="gp")
    with pytest.raises(ValueError, match="true_weights"):
        env.reset(seed=0, options={"true_weights": np.ones(4) / 2})


@pytest.mark.parametrize(("kwargs", "named"), [
    ({"person": "gp"}, "^person:"), ({"belief": "gp"}, "^belief:"),
    ({"belief": "ensemble"}, "^belief:"), ({"person": "gp", "belief": "gp"}, "^(belief|person):")])
def test_vector_env_refuses_nonlinear(kwargs, named):
    with pytest.raises(ValueError, match=named):
        gym.make_vec(SYNTH, num_envs=2, vectorization_mode="vector_entry_point",
                     pool_size=30, **kwargs)


# ---------------------------------------------------------------- 7. determinism
@pytest.mark.parametrize("belief", ["gp", "ensemble"])
def test_same_seed_same_episode(belief):
    first = _episode(_env(belief, person="gp"), seed=8)
    second = _episode(_env(belief, person="gp"), seed=8)
    _same(first[0], second[0])
    for (r1, i1), (r2, i2) in zip(first[1], second[1], strict=True):
        assert r1 == r2
        _same(i1, i2)
    other = _episode(_env(belief, person="gp"), seed=9)
    assert (other[0]["kendall_tau"] != first[0]["kendall_tau"]
            or [i["query"] for _, i in other[1]] != [i["query"] for _, i in first[1]])


# ---------------------------------------------------------------- 8. observation
@pytest.mark.parametrize("belief", ["gp", "ensemble"])
def test_observation_of_nonlinear_belief(belief):
    env = _env(belief, person="gp", budget=5)
    env.reset(seed=4)
    obs, *_ = env.step(0)
    obs, *_ = env.step(1)
    inner = env.unwrapped
    pool, b = inner.trajectories, inner.belief
    directions, lengths = fitted_weights(b, pool)
    assert directions.shape == (b.num_samples, pool.dim)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
    mean = b.weights @ directions
    mean /= np.linalg.norm(mean)
    head = obs["belief"][:pool.dim]
    assert np.linalg.norm(head) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(head, mean.astype(np.float32), atol=1e-6)
    slates = inner.candidate_slates
    mask = inner.candidate_mask.astype(bool)
    expected = member_statistics(b, pool, slates).astype(np.float32)
    expected[~mask] = 0.0
    np.testing.assert_array_equal(obs["utilities"], expected)
    assert obs["utilities"].dtype == np.float32
    assert inner.observation_space.contains(obs)


@pytest.mark.parametrize("belief", LINEAR_BELIEFS)
def test_fitted_weights_of_linear_belief(belief):
    env = _env(belief)
    env.reset(seed=6)
    env.step(0)
    b, pool = env.unwrapped.belief, env.unwrapped.trajectories
    directions, lengths = fitted_weights(b, pool)
    np.testing.assert_allclose(directions, b.samples, atol=1e-8)
    np.testing.assert_allclose(lengths, b.betas * np.linalg.norm(b.samples, axis=1), atol=1e-8)


# ---------------------------------------------------------------- 9. compare
@pytest.fixture(scope="module")
def compared():
    config = CompareConfig(envs=(SYNTH,), policies=("mutual_information", "random"), seeds=2,
                           budget=3, beliefs=("particles", "gp"), person="gp",
                           num_candidates=50, env_options={"pool_size": 30})
    return config, compare(config, progress=False)


def test_compare_records(compared):
    _, records = compared
    assert len(records) == 8
    seen = {(r["belief"], r["policy"], r["seed"]) for r in records}
    assert seen == {(b, p, s) for b in ("particles", "gp")
                    for p in ("mutual_information", "random") for s in (0, 1)}
    for r in records:
        assert len(r["kendall_tau"]) == 4 and all(-1 <= t <= 1 for t in r["kendall_tau"])
        assert len(r["regret"]) == 4
        assert r["alignment"] == [None] * 4
        assert r["mean_cosine"] == [None] * 4
        assert 0.0 <= r["heldout_accuracy"] <= 1.0
    # the two beliefs are really different beliefs
    assert ({tuple(r["kendall_tau"]) for r in records if r["belief"] == "particles"}
            != {tuple(r["kendall_tau"]) for r in records if r["belief"] == "gp"})


def test_compare_pairs_beliefs_by_seed(compared):
    """Seed s is the same person (same reward over the pool) and, for the random policy,
    the same first slate under every belief: replay the compare's own env settings."""
    config, _ = compared
    policy = make_policy("random", config.batch_method, num_candidates=config.num_candidates)
    for seed in range(2):
        people, firsts = [], []
        for belief in config.beliefs:
            env = gym.make(SYNTH, **config.env_kwargs(policy.action_mode, belief))
            observation, _ = env.reset(seed=seed)
            policy.reset(seed)
            people.append(env.unwrapped.user.reward(env.unwrapped.trajectories.features))
            _, _, _, _, info = env.step(policy(observation, env))
            firsts.append(info["query"])
        np.testing.assert_array_equal(people[0], people[1])
        assert firsts[0] == firsts[1]
    assert not np.array_equal(people[0], _other_person(config, policy))


def _other_person(config, policy):
    env = gym.make(SYNTH, **config.env_kwargs(policy.action_mode, "particles"))
    env.reset(seed=0)
    return env.unwrapped.user.reward(env.unwrapped.trajectories.features)


def test_summarize_and_table(compared):
    _, records = compared
    rows = summarize(records, max_bits=1.0)
    assert len(rows) == 4
    assert {(r["belief"], r["policy"]) for r in rows} == {
        (b, p) for b in ("particles", "gp") for p in ("mutual_information", "random")}
    for row in rows:
        assert row["belief"] in ("particles", "gp")
        assert row["auc"] is None and row["auc_low"] is None  # alignment does not apply
        assert row["queries_to_0.9_median"] is None and row["reached_0.9"] is None  # not 0
        assert "alignment@10" not in row and "tau@10" not in row  # budget 3 < 10
        assert row["tau_auc"] is not None and -1 <= row["tau_auc"] <= 1
        assert row["regret@3"] is not None
        assert row["heldout_accuracy"] is not None
    several = format_table(rows)
    assert several.splitlines()[0].split()[:3] == ["env", "belief", "policy"]
    one = format_table([r for r in rows if r["belief"] == "gp"])
    assert one.splitlines()[0].split()[:2] == ["env", "policy"]
    assert "belief" not in one.splitlines()[0]


# ---------------------------------------------------------------- 10. CLI
def _cli(*args):
    return prefgym_in_process("compare", *args)


def test_cli_compare_two_beliefs(tmp_path):
    result = _cli("--env", SYNTH, "--policies", "mutual_information", "--belief", "particles",
                  "gp", "--person", "gp", "--pool-size", "30", "--seeds", "1", "--budget", "3",
                  "--num-candidates", "40", "--out", str(tmp_path), "--quiet")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "ranking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["config"]["beliefs"]) == {"particles", "gp"}
    assert sorted(e["belief"] for e in results["episodes"]) == ["gp", "particles"]
    assert sorted(r["belief"] for r in results["summary"]) == ["gp", "particles"]
    for row in results["summary"]:
        assert row["auc"] is None and row["tau_auc"] is not None
    assert "belief" in result.stdout.splitlines()[0]


def test_cli_bad_belief_and_person(tmp_path):
    bad = _cli("--env", SYNTH, "--belief", "kalman", "--out", str(tmp_path / "a"), "--quiet")
    assert bad.returncode == 2
    lines = [line for line in bad.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and "--belief" in lines[0] and "kalman" in lines[0]
    assert "Traceback" not in bad.stderr
    nobody = _cli("--env", SYNTH, "--person", "nobody", "--pool-size", "30", "--seeds", "1",
                  "--budget", "3", "--out", str(tmp_path / "b"), "--quiet")
    assert nobody.returncode != 0
    assert "Traceback" not in nobody.stderr
    text = [line for line in nobody.stderr.splitlines() if line.strip()]
    assert len(text) == 1 and "nobody" in text[0] and "person" in text[0]


def test_cli_bad_person_names_the_flag(tmp_path):
    nobody = _cli("--env", SYNTH, "--person", "nobody", "--pool-size", "30", "--seeds", "1",
                  "--budget", "3", "--out", str(tmp_path), "--quiet")
    assert nobody.returncode == 2
    assert nobody.stderr.strip().startswith("prefgym: error: --person: unknown person")


def test_measure_ranking_false_leaves_the_ranking_measures_out():
    env = gym.make("prefgym/Synthetic-v0", budget=3, measure_ranking=False)
    _, info = env.reset(seed=0)
    assert {"alignment", "mean_cosine"} <= set(info)
    assert not {"kendall_tau", "regret"} & set(info)
    for _ in range(3):
        *_, info = env.step(env.action_space.sample())
    assert not {"kendall_taus", "regrets", "heldout_accuracy"} & set(info)
    same = gym.make("prefgym/Synthetic-v0", budget=3)  # the episode itself is unchanged
    same.reset(seed=0)
    env.reset(seed=0)
    for _ in range(3):
        action = env.action_space.sample()
        *_, measured = same.step(action)
        *_, unmeasured = env.step(action)
        assert measured["alignments"] == unmeasured["alignments"]
    for options in ({"reward": "ranking"}, {"person": "gp"}, {"belief": "gp"}):
        with pytest.raises(ValueError, match="measure_ranking"):
            gym.make("prefgym/Synthetic-v0", measure_ranking=False, **options)
    with pytest.raises(TypeError, match="measure_ranking"):
        gym.make("prefgym/Synthetic-v0", measure_ranking="no")


def test_paired_differences_by_hand():
    from prefgym.report import format_paired, paired_differences
    from prefgym.stats import paired_difference

    finals = {("mi", "particles"): [0.1, 0.2, 0.3], ("mi", "gp"): [0.3, 0.1, 0.6],
              ("random", "particles"): [0.0, 0.4, 0.2], ("random", "gp"): [None, 0.2, 0.1]}
    episodes = [{"env": "prefgym/Synthetic-v0", "policy": policy, "belief": belief, "seed": seed,
                 "kendall_tau": [0.0, value]}
                for (policy, belief), values in finals.items()
                for seed, value in enumerate(values)]
    rows = {(r["policy"], r["belief"], r["against"]): r for r in paired_differences(episodes)}
    # random · gp has a seed without τ: its two comparisons are left out
    assert set(rows) == {("mi", "gp", "mi · particles"), ("random", "particles", "mi · particles")}
    row = rows["mi", "gp", "mi · particles"]
    mean, low, high = paired_difference(np.array([0.3, 0.1, 0.6]), np.array([0.1, 0.2, 0.3]))
    assert row["tau_difference"] == pytest.approx(mean, abs=1e-4) == pytest.approx(0.4 / 3)
    assert (row["low"], row["high"]) == (round(low, 4), round(high, 4))
    assert row["seeds"] == 3
    assert "mi · gp" in format_paired(list(rows.values()))


def test_ensemble_observations_stay_in_the_observation_space():
    # Trained networks' utility advantages are not bounded by the features (they left the
    # box on these seeds before the encoder clipped them).
    env = gym.make("prefgym/Synthetic-v0", belief="ensemble", person="gp")
    env.action_space.seed(0)
    bound = env.observation_space["utilities"].high.max()
    largest = 0.0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, done, _, _ = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs)
            largest = max(largest, float(np.abs(obs["utilities"]).max()))
    assert largest == pytest.approx(bound)  # reached, and clipped there
