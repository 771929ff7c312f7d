"""Simulated people with any reward: SoftmaxUser.reward, FunctionUser, prefgym.people."""

from __future__ import annotations

import math
import pickle
from collections import Counter

import numpy as np
import pytest

from prefgym import Preference, Query, TrajectorySet
from prefgym.beliefs import sample_unit_sphere
from prefgym.people import PEOPLE, linear_spread, make_person, people_for
from prefgym.queries import FullRanking
from prefgym.sources import load_pool
from prefgym.users import FunctionUser, NoisyTeacher, SoftmaxUser, answer_probabilities

DOMAIN_PEOPLE = {"driver_speed_band": "driver", "mountaincar_height": "mountaincar"}


def _linear_r2(features: np.ndarray, rewards: np.ndarray) -> float:
    """R² of the least-squares fit of ``rewards`` on [features, 1]."""
    design = np.column_stack([features, np.ones(len(features))])
    coefficients, *_ = np.linalg.lstsq(design, rewards, rcond=None)
    return 1.0 - np.var(rewards - design @ coefficients) / np.var(rewards)


def _quadratic(features: np.ndarray) -> np.ndarray:
    return features[:, 0] ** 2 - features[:, 1]


@pytest.fixture(scope="module")
def synthetic() -> TrajectorySet:
    return TrajectorySet(np.random.default_rng(0).standard_normal((1000, 4)))


@pytest.fixture(scope="module")
def pools() -> dict[str, TrajectorySet]:
    return {domain: load_pool(domain) for domain in ("driver", "mountaincar")}


# --------------------------------------------------------------------------- SoftmaxUser.reward


def test_softmax_reward_is_the_linear_reward_of_any_leading_shape() -> None:
    user = SoftmaxUser([3.0, 4.0])
    rows = np.array([[[1.0, 0.0], [0.0, 1.0]], [[1.0, 1.0], [2.0, -1.0]]])  # (2, 2, 2)
    np.testing.assert_allclose(user.reward(rows), [[0.6, 0.8], [1.4, 0.4]], rtol=1e-15)
    np.testing.assert_array_equal(user.reward(rows[0, 0]), np.float64(0.6))
    with pytest.raises(ValueError, match="features: the rows have d = 3"):
        user.reward(np.ones((2, 3)))
    with pytest.raises(TypeError, match="features"):
        user.reward([["a", "b"]])


class _Squared(SoftmaxUser):
    """A subclass that changes only ``reward``."""

    def reward(self, features):
        return np.square(np.asarray(features)[..., 0]) * 3.0


def test_a_subclass_reward_drives_answers_and_demonstrations() -> None:
    user = _Squared([1.0, 0.0], beta=1.0)
    query = Query(Preference(2), np.array([[-2.0, 0.0], [1.0, 0.0]]))
    # Linear w·φ would prefer the second (1 > −2); the overridden reward 12 vs 3 the first.
    np.testing.assert_allclose(user.rewards(query), [12.0, 3.0])
    expected = answer_probabilities(Preference(2), np.array([12.0, 3.0]), 1.0, 1.0)
    np.testing.assert_allclose(user.response_probabilities(query), expected, rtol=1e-15)
    pool = TrajectorySet(np.array([[-2.0, 0.0], [1.0, 0.0]]))
    demos = user.demonstrate(pool, np.random.default_rng(0), 200)
    assert sum(d.index == 0 for d in demos) >= 195  # P(0) = 1 / (1 + e^−9)


def test_linear_people_stay_bit_identical(rng: np.random.Generator) -> None:
    weights = sample_unit_sphere(1, 3, rng)[0]
    features = rng.standard_normal((5, 3))
    query = Query(FullRanking(5), features)
    for user in (SoftmaxUser(weights, 2.0), NoisyTeacher(weights, 2.0)):
        assert np.array_equal(user.rewards(query), features @ user.weights)
    pool = TrajectorySet(rng.standard_normal((30, 3)))
    seeded = [SoftmaxUser(weights).demonstrate(pool, np.random.default_rng(4), 10)
              for _ in range(2)]
    assert [d.index for d in seeded[0]] == [d.index for d in seeded[1]]


# --------------------------------------------------------------------------- FunctionUser


def test_function_user_answers_by_the_softmax_of_its_reward() -> None:
    draws, beta = 20_000, 1.5
    user = FunctionUser(_quadratic, beta=beta, dim=2, name="quadratic")
    query = Query(FullRanking(3), np.array([[1.0, 0.0], [0.5, 1.0], [-1.5, 0.5]]))
    rewards = _quadratic(query.features)  # 1, −0.75, 1.75
    np.testing.assert_allclose(user.rewards(query), rewards)
    probabilities = answer_probabilities(FullRanking(3), rewards, beta, 1.0)
    np.testing.assert_allclose(user.response_probabilities(query), probabilities, rtol=1e-15)
    rng = np.random.default_rng(7)
    counts = Counter(user.respond(query, rng) for _ in range(draws))
    responses = FullRanking(3).responses
    for response, p in zip(responses, probabilities, strict=True):
        sd = math.sqrt(p * (1.0 - p) / draws)
        assert abs(counts.get(response, 0) / draws - p) <= 3 * sd, (response, p)
    assert user.weights is None
    assert repr(user) == "FunctionUser('quadratic', d=2, beta=1.5, delta=1.0)"


def test_function_user_pair_frequency_matches_the_sigmoid() -> None:
    draws = 20_000
    user = FunctionUser(lambda f: 2.0 * np.sin(f[:, 0]))
    query = Query(Preference(2), np.array([[0.3, 9.0], [1.2, -9.0]]))
    gap = 2.0 * (np.sin(0.3) - np.sin(1.2))
    first = 1.0 / (1.0 + math.exp(-gap))
    rng = np.random.default_rng(11)
    freq = np.mean([user.respond(query, rng) == 0 for _ in range(draws)])
    assert abs(freq - first) <= 3 * math.sqrt(first * (1 - first) / draws)


def test_function_user_reward_calls_once_and_keeps_the_leading_shape() -> None:
    calls = []

    def reward_fn(rows):
        calls.append(rows.shape)
        return rows.sum(axis=1)

    user = FunctionUser(reward_fn)
    np.testing.assert_allclose(user.reward(np.ones((2, 3, 4))), np.full((2, 3), 4.0))
    assert calls == [(6, 4)]
    assert user.dim is None
    pool = TrajectorySet(np.eye(3) * 5.0)
    demos = user.demonstrate(pool, np.random.default_rng(0), 3)
    assert len(demos) == 3


@pytest.mark.parametrize("bad, message", [
    (lambda f: f.sum(), r"reward_fn: expected it to return shape \(2,\)"),
    (lambda f: f, r"reward_fn: expected it to return shape \(2,\)"),
    (lambda f: np.full(len(f), np.nan), "reward_fn: returned NaN"),
    (lambda f: ["x"] * len(f), "reward_fn: expected it to return a float array"),
])
def test_function_user_refuses_a_bad_reward(bad, message) -> None:
    query = Query(Preference(2), np.array([[1.0, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match=message):
        FunctionUser(bad).respond(query, np.random.default_rng(0))


def test_function_user_argument_errors() -> None:
    with pytest.raises(TypeError, match="reward_fn"):
        FunctionUser(np.ones(3))
    with pytest.raises(ValueError, match="beta"):
        FunctionUser(_quadratic, beta=0.0)
    with pytest.raises(ValueError, match="dim"):
        FunctionUser(_quadratic, dim=0)
    user = FunctionUser(_quadratic, dim=2)
    query = Query(Preference(2), np.ones((2, 3)))
    with pytest.raises(ValueError, match="query: its features have d = 3"):
        user.respond(query, np.random.default_rng(0))
    with pytest.raises(ValueError, match="pool: its features have d = 3"):
        user.demonstrate(TrajectorySet(np.ones((4, 3))), np.random.default_rng(0))


# --------------------------------------------------------------------------- make_person


def test_linear_person_is_exactly_the_envs_draw(synthetic) -> None:
    person = make_person("linear", synthetic, np.random.default_rng(21), beta=2.0, delta=0.5)
    expected = sample_unit_sphere(1, synthetic.dim, np.random.default_rng(21))[0]
    assert type(person) is SoftmaxUser
    assert np.array_equal(person.weights, SoftmaxUser(expected).weights)
    assert (person.beta, person.delta) == (2.0, 0.5)
    given = make_person("linear", synthetic, np.random.default_rng(0), true_weights=[0, 0, 3, 4])
    np.testing.assert_allclose(given.weights, [0, 0, 0.6, 0.8])


def test_gp_person_is_fixed_by_its_seed_and_spread_like_a_linear_one(synthetic) -> None:
    features = synthetic.features
    first = make_person("gp", synthetic, np.random.default_rng(3))
    again = make_person("gp", synthetic, np.random.default_rng(3))
    other = make_person("gp", synthetic, np.random.default_rng(4))
    rewards = first.reward(features)
    assert isinstance(first, FunctionUser) and first.weights is None and first.name == "gp"
    assert np.array_equal(rewards, again.reward(features))
    assert np.corrcoef(rewards, other.reward(features))[0, 1] < 0.9
    target = math.sqrt(np.trace(np.cov(features.T, bias=True)) / synthetic.dim)
    assert abs(np.std(rewards) - target) < 1e-12
    assert abs(linear_spread(features) - target) < 1e-12
    # A function of the features: new points get values, the same point the same value.
    point = np.random.default_rng(9).standard_normal((1, 4))
    assert np.array_equal(first.reward(np.vstack([point, features[:3]]))[1:], rewards[:3])
    assert np.isfinite(first.reward(point)).all()
    assert pickle.loads(pickle.dumps(first)).reward(point) == first.reward(point)


def test_gp_person_of_a_large_pool_needs_no_pool_by_features_array() -> None:
    import tracemalloc

    pool = TrajectorySet(np.random.default_rng(0).standard_normal((20_000, 4)))
    tracemalloc.start()
    person = make_person("gp", pool, np.random.default_rng(1))
    rewards = person.reward(pool.features)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 64 * 2**20  # ψ of the whole pool, (20,000, 1024) floats, was 156 MiB
    draw = person.reward_fn.raw
    assert np.array_equal(draw(pool.features), draw.fourier(pool.features) @ draw.theta)
    assert abs(np.std(rewards) - linear_spread(pool.features)) < 1e-12


def test_gp_people_are_not_linear(synthetic) -> None:
    scores = [_linear_r2(synthetic.features,
                         make_person("gp", synthetic, np.random.default_rng(s)).reward(
                             synthetic.features)) for s in range(10)]
    assert max(scores) <= 0.7, scores
    assert min(scores) > 0.0


@pytest.mark.parametrize("name", sorted(DOMAIN_PEOPLE))
def test_domain_people_on_their_bundled_pools(name, pools) -> None:
    pool = pools[DOMAIN_PEOPLE[name]]
    assert name in people_for(pool)
    for seed in range(3):
        person = make_person(name, pool, np.random.default_rng(seed), beta=3.0)
        rewards = person.reward(pool.features)
        assert person.weights is None and person.beta == 3.0
        assert rewards.shape == (len(pool),) and np.isfinite(rewards).all()
        assert abs(np.std(rewards) - linear_spread(pool.features)) < 1e-12
        assert _linear_r2(pool.features, rewards) < 0.8


def _standardisation(pool):
    """The bundled pool's feature mean and scale (raw = features·scale + mean)."""
    record = pool.metadata[0]["pool"]
    return np.array(record["mean"]), np.array(record["scale"])


def test_driver_person_follows_its_formula(pools) -> None:
    pool = pools["driver"]
    person = make_person("driver_speed_band", pool, np.random.default_rng(0))
    band = np.random.default_rng(0).uniform(2.5, 3.5)
    mean, scale = _standardisation(pool)

    def at(lane, speed_error, heading, proximity, collision, off_road):
        raw = np.array([[lane, speed_error, heading, proximity, collision, off_road]])
        return person.reward((raw - mean) / scale)[0]

    gain = at(0, 0, 0, 0, 0, 0) - at(0, 0, 0, 0, 1, 0)  # = 3 raw units
    unit = gain / 3.0
    assert gain > 0
    assert at(0, band - 0.5, 0, 0, 0, 0) == pytest.approx(at(0, 0, 0, 0, 0, 0), abs=1e-9)
    assert at(0, band + 2.0, 0, 0, 0, 0) == pytest.approx(at(0, 0, 0, 0, 0, 0) - unit, abs=1e-9)
    assert at(0, band + 4.0, 0, 0, 0, 0) == pytest.approx(at(0, 0, 0, 0, 0, 0) - 4 * unit,
                                                          abs=1e-9)
    assert at(0, 0, 0.5, 0, 0, 0) == pytest.approx(at(0, 0, 0, 0, 0, 0), abs=1e-9)
    assert at(0, 0, 0.5, 0.4, 0, 0) == pytest.approx(at(0, 0, 0, 0.4, 0, 0) - 4 * unit,
                                                     abs=1e-9)
    assert at(3, 0, 0, 0, 0, 1) == pytest.approx(at(0, 0, 0, 0, 0, 0) - 2 * unit, abs=1e-9)


def test_mountaincar_person_follows_its_formula(pools) -> None:
    pool = pools["mountaincar"]
    person = make_person("mountaincar_height", pool, np.random.default_rng(5))
    threshold = np.random.default_rng(5).uniform(0.44, 0.47)
    mean, scale = _standardisation(pool)

    def at(min_position, max_position, mean_speed):
        raw = np.array([[min_position, max_position, mean_speed]])
        return person.reward((raw - mean) / scale)[0]

    unit = at(-0.5, threshold + 0.05, 0.0) - at(-0.5, threshold, 0.0)
    assert unit > 0
    assert at(-1.2, -0.5, 0.0) == pytest.approx(at(-0.5, threshold - 0.01, 0.0), abs=1e-9)
    assert at(-0.5, threshold + 0.1, 0.0) == pytest.approx(at(-0.5, threshold, 0.0) + 2 * unit,
                                                          abs=1e-9)
    assert at(-0.5, 0.0, 0.03) == pytest.approx(at(-0.5, 0.0, 0.0) + 0.3 * unit, abs=1e-9)


@pytest.mark.parametrize("name", sorted(DOMAIN_PEOPLE))
def test_domain_people_refuse_other_pools(name, pools, synthetic) -> None:
    other = "mountaincar" if DOMAIN_PEOPLE[name] == "driver" else "driver"
    expected = f"person: .*domain '{DOMAIN_PEOPLE[name]}'.*domain '{other}'"
    with pytest.raises(ValueError, match=expected):
        make_person(name, pools[other], np.random.default_rng(0))
    assert name not in people_for(pools[other])
    with pytest.raises(ValueError, match="no single domain"):
        make_person(name, synthetic, np.random.default_rng(0))
    home = pools[DOMAIN_PEOPLE[name]]
    stripped = TrajectorySet(home.features, [{"domain": DOMAIN_PEOPLE[name]}] * len(home),
                             home.feature_names)
    with pytest.raises(ValueError, match="standardisation"):
        make_person(name, stripped, np.random.default_rng(0))


def test_a_nan_standardisation_is_reported_as_nan(pools) -> None:
    """Every record carrying the same NaN scale (in records of their own, as a format-1 file
    or a hand-made pool has them) is a NaN, not 'different standardisations'."""
    home = pools["driver"]
    records = [dict(record, pool=dict(record["pool"], scale=[float("nan")] * home.dim))
               for record in home.metadata]
    pool = TrajectorySet(home.features, records, home.feature_names)
    with pytest.raises(ValueError, match=r"^pool \(metadata 'pool' scale\): contains NaN"):
        make_person("driver_speed_band", pool, np.random.default_rng(0))
    assert "driver_speed_band" not in people_for(pool)
    records[5] = dict(records[5], pool=dict(home.metadata[5]["pool"]))  # one finite, others NaN
    with pytest.raises(ValueError, match=r"^pool \(metadata 'pool' scale\): contains NaN"):
        make_person("driver_speed_band", TrajectorySet(home.features, records, home.feature_names),
                    np.random.default_rng(0))
    records = [dict(record, pool=dict(record["pool"])) for record in home.metadata]
    records[5]["pool"]["scale"] = [2.0] * home.dim  # finite, but another standardisation
    with pytest.raises(ValueError, match="^pool: its trajectories carry different "
                                         "standardisations"):
        make_person("driver_speed_band", TrajectorySet(home.features, records, home.feature_names),
                    np.random.default_rng(0))


def test_make_person_argument_errors(synthetic) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="person: unknown person 'nobody'.*linear, gp"):
        make_person("nobody", synthetic, rng)
    with pytest.raises(TypeError, match="pool"):
        make_person("gp", synthetic.features, rng)
    with pytest.raises(TypeError, match="rng"):
        make_person("gp", synthetic, 0)
    with pytest.raises(ValueError, match="true_weights: only the 'linear'"):
        make_person("gp", synthetic, rng, true_weights=[1, 0, 0, 0])
    with pytest.raises(ValueError, match="true_weights"):
        make_person("linear", synthetic, rng, true_weights=[1, 0])
    with pytest.raises(ValueError, match="beta"):
        make_person("linear", synthetic, rng, beta=-1.0)
    assert people_for(synthetic) == ["linear", "gp", "gp_smooth"]
    assert set(PEOPLE) >= {"linear", "gp", *DOMAIN_PEOPLE}


def test_make_person_names_bad_teacher_options(synthetic) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(TypeError, match="teacher: expected a dict of NoisyTeacher options"):
        make_person("linear", synthetic, rng, teacher="abc")
    with pytest.raises(ValueError, match=r"teacher: unknown NoisyTeacher option\(s\)"):
        make_person("linear", synthetic, rng, teacher={"bogus": 1})


def test_check_person_returns_the_name_or_refuses(pools, synthetic) -> None:
    from prefgym.people import check_person

    assert check_person("gp", synthetic) == "gp"
    assert check_person("driver_speed_band", pools["driver"]) == "driver_speed_band"
    with pytest.raises(ValueError, match=r"unknown person 'GP'; .*; did you mean gp\?$"):
        check_person("GP", synthetic)
    with pytest.raises(ValueError, match=r"unknown person 'gp_smoth'; .*; did you mean "
                                         r"gp_smooth\?$"):
        check_person("gp_smoth", synthetic)
    with pytest.raises(ValueError, match="domain 'driver'"):
        check_person("mountaincar_height", pools["driver"])


@pytest.mark.parametrize("name", ["linear", "gp"])
@pytest.mark.parametrize("kind", [Preference(2), FullRanking(3)])
def test_draw_responses_gives_what_respond_gives_one_by_one(name, kind) -> None:
    rng = np.random.default_rng(5)
    pool = TrajectorySet(rng.standard_normal((60, 3)))
    person = make_person(name, pool, np.random.default_rng(1), beta=2.0)
    slates = np.stack([rng.choice(60, kind.size, replace=False) for _ in range(200)])
    drawn = person.draw_responses(kind, pool.features[slates], np.random.default_rng(9))
    one_by_one = np.random.default_rng(9)
    answers = [kind.response_index(person.respond(Query.from_pool(kind, slate, pool),
                                                  one_by_one)) for slate in slates]
    np.testing.assert_array_equal(drawn, answers)
    assert len(set(answers)) > 1


def test_a_linear_teacher_is_made_from_the_same_draw_normalised_once(synthetic) -> None:
    options = {"mistake_rate": 0.2, "equal_threshold": 0.1}
    teacher = make_person("linear", synthetic, np.random.default_rng(4), teacher=options)
    draw = sample_unit_sphere(1, synthetic.dim, np.random.default_rng(4))[0]
    assert isinstance(teacher, NoisyTeacher) and teacher.mistake_rate == 0.2
    np.testing.assert_array_equal(teacher.weights, NoisyTeacher(draw, **options).weights)
    with pytest.raises(ValueError, match="teacher: .*'gp'"):
        make_person("gp", synthetic, np.random.default_rng(4), teacher=options)
