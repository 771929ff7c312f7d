"""Beliefs against exact grid posteriors in d = 2, and their bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import angle_gap, angle_of, grid_posterior_mean_angle

import prefgym as pg

TRUE_ANGLE = 40.0
QUERY_TYPES = [
    pg.Preference(2),
    pg.Preference(3),
    pg.WeakComparison(),
    pg.FullRanking(3),
]


def fixed_answers(kind: pg.QueryType, num: int = 15, seed: int = 7):
    """15 answers of a β = 1 person with w* at 40°, to queries over a 2-D pool."""
    rng = np.random.default_rng(seed)
    pool = pg.TrajectorySet(1.5 * rng.standard_normal((60, 2)))
    truth = np.array([np.cos(np.radians(TRUE_ANGLE)), np.sin(np.radians(TRUE_ANGLE))])
    user = pg.SoftmaxUser(truth, beta=1.0, delta=0.5)
    answers = []
    for _ in range(num):
        slate = rng.choice(len(pool), size=kind.size, replace=False)
        query = pg.Query.from_pool(kind, slate, pool)
        answers.append((query, user.respond(query, rng)))
    return pool, answers


def make_belief(cls, **options):
    if cls is pg.ParticleBelief:
        return pg.ParticleBelief(2, 4000, delta=0.5, rng=np.random.default_rng(1), **options)
    return pg.MCMCBelief(2, delta=0.5, rng=np.random.default_rng(1), **options)  # its defaults


@pytest.mark.parametrize("cls", [pg.ParticleBelief, pg.MCMCBelief])
@pytest.mark.parametrize("kind", QUERY_TYPES, ids=repr)
def test_posterior_mean_matches_exact_grid(cls, kind):
    _, answers = fixed_answers(kind)
    exact = grid_posterior_mean_angle(answers, beta=1.0, delta=0.5)
    belief = make_belief(cls)
    for query, answer in answers:
        belief.update(query, answer)
    assert belief.num_answers == 15
    assert angle_gap(angle_of(belief.mean), exact) < 3.0
    # The data really moved the belief: the exact posterior is nowhere near uniform.
    assert angle_gap(exact, TRUE_ANGLE) < 45.0


@pytest.mark.parametrize("cls", [pg.ParticleBelief, pg.MCMCBelief])
def test_demonstrations_match_exact_grid(cls):
    pool, answers = fixed_answers(pg.Preference(2), num=10)
    truth = np.array([np.cos(np.radians(TRUE_ANGLE)), np.sin(np.radians(TRUE_ANGLE))])
    demos = pg.SoftmaxUser(truth, beta_demo=1.0).demonstrate(pool, np.random.default_rng(3), 3)
    demo_features = np.stack([d.features for d in demos])
    exact = grid_posterior_mean_angle(
        answers, demonstrations=demo_features, pool=pool.features, beta_demo=1.0
    )
    belief = make_belief(cls, beta_demo=1.0)
    belief.add_demonstrations(demos, pool)
    for query, answer in answers:
        belief.update(query, answer)
    assert angle_gap(angle_of(belief.mean), exact) < 3.0


def test_learned_beta_matches_joint_grid():
    _, answers = fixed_answers(pg.Preference(2), num=15)
    theta = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    log_beta = np.linspace(np.log(0.1), np.log(10.0), 200)
    w = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    log_post = np.zeros((len(log_beta), len(theta)))
    for query, answer in answers:
        u = np.exp(log_beta)[:, None, None] * (w @ query.features.T)[None]
        log_post += query.query_type.log_likelihoods(u)[..., answer]
    post = np.exp(log_post - log_post.max())
    exact_log_beta = (post.sum(axis=1) @ log_beta) / post.sum()
    exact_angle = np.degrees(np.arctan2(post.sum(0) @ np.sin(theta), post.sum(0) @ np.cos(theta)))

    belief = pg.ParticleBelief(2, 4000, learn_beta=True, rng=np.random.default_rng(2))
    for query, answer in answers:
        belief.update(query, answer)
    assert angle_gap(angle_of(belief.mean), exact_angle) < 3.0
    assert abs(belief.weights @ np.log(belief.betas) - exact_log_beta) < 0.15
    assert np.ptp(belief.betas) > 0  # β really is sampled


def test_particle_bookkeeping(rng):
    belief = pg.ParticleBelief(3, 500, ess_threshold=0.01, rng=rng)
    assert belief.samples.shape == (500, 3)
    np.testing.assert_allclose(np.linalg.norm(belief.samples, axis=1), 1.0)
    assert belief.weights.sum() == pytest.approx(1.0)
    assert belief.effective_sample_size == pytest.approx(500.0)
    np.testing.assert_allclose(belief.betas, 1.0)
    assert np.linalg.norm(belief.mean) == pytest.approx(1.0)
    assert belief.covariance.shape == (3, 3)
    np.testing.assert_allclose(belief.covariance, belief.covariance.T)

    pool = pg.TrajectorySet(np.array([[5.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    query = pg.Query.from_pool(pg.Preference(2), [0, 1], pool)
    before = belief.samples.copy()
    belief.update(query, 0)
    # One answer reweights each particle by its likelihood σ(5·w_1), nothing else.
    expected = 1 / (1 + np.exp(-5.0 * before[:, 0]))
    np.testing.assert_array_equal(belief.samples, before)
    np.testing.assert_allclose(belief.weights, expected / expected.sum())
    ess = expected.sum() ** 2 / np.square(expected).sum()
    assert belief.effective_sample_size == pytest.approx(ess)
    assert belief.mean[0] > 0.3
    assert belief.history == [(query, 0)]


def test_resampling_keeps_particles_on_the_sphere(rng):
    belief = pg.ParticleBelief(4, 300, rng=rng)
    pool = pg.TrajectorySet(5 * rng.standard_normal((30, 4)))
    truth = np.array([1.0, 0.0, 0.0, 0.0])
    user = pg.SoftmaxUser(truth, beta=2.0)
    for _ in range(40):
        query = pg.Query.from_pool(pg.Preference(2), rng.choice(30, 2, replace=False), pool)
        belief.update(query, user.respond(query, rng))
    np.testing.assert_allclose(np.linalg.norm(belief.samples, axis=1), 1.0)
    assert belief.effective_sample_size >= 0.5 * 300  # resampled whenever it fell below
    assert pg.alignment(belief, truth) > 0.9
    # log_density is prior + all-data log-likelihood at each particle.
    manual = np.zeros(300)
    for query, answer in belief.history:
        u = belief.samples @ query.features.T
        manual += query.query_type.log_likelihoods(u)[:, answer]
    np.testing.assert_allclose(belief.log_density(), manual)


def test_mcmc_aprel_settings_are_kept_by_name(rng):
    belief = pg.MCMCBelief.aprel(3, rng=rng)
    assert (belief.burn_in, belief.thin, belief.proposal_scale, belief.num_samples) == (
        200, 20, 0.05, 100)
    np.testing.assert_allclose(belief.weights, 0.01)
    assert belief.effective_sample_size == pytest.approx(100.0)
    assert pg.MCMCBelief.aprel(3, num_samples=50).num_samples == 50  # options still apply


def _random_answers(kind: pg.QueryType, seed: int, num: int = 15):
    """``num`` answers of a β = 1 person with a random w* to random queries over a 2-D pool."""
    rng = np.random.default_rng(seed)
    pool = pg.TrajectorySet(1.5 * rng.standard_normal((60, 2)))
    user = pg.SoftmaxUser(pg.sample_unit_sphere(1, 2, rng)[0], beta=1.0, delta=0.5)
    answers = []
    for _ in range(num):
        query = pg.Query.from_pool(kind, rng.choice(60, kind.size, replace=False), pool)
        answers.append((query, user.respond(query, rng)))
    return answers


def test_default_mcmc_is_accurate_where_the_reference_settings_are_not():
    gaps = {"default": [], "aprel": []}
    for seed in range(8):
        kind = QUERY_TYPES[seed % len(QUERY_TYPES)]
        answers = _random_answers(kind, 100 + seed)
        exact = grid_posterior_mean_angle(answers, beta=1.0, delta=0.5)
        for name, belief in (("default", pg.MCMCBelief(2, delta=0.5, rng=seed)),
                             ("aprel", pg.MCMCBelief.aprel(2, delta=0.5, rng=seed))):
            for query, answer in answers:
                belief.update(query, answer)
            gaps[name].append(angle_gap(angle_of(belief.mean), exact))
    assert max(gaps["default"]) < 3.0 and np.mean(gaps["default"]) < 1.5
    # The reference's small fixed step mixes too slowly on these broad posteriors.
    assert max(gaps["aprel"]) > 4.0 and np.mean(gaps["aprel"]) > 2 * np.mean(gaps["default"])


def test_log_prior_is_used(rng):
    # A prior concentrated near +x pulls the particles there with no data at all.
    belief = pg.ParticleBelief(2, 2000, log_prior=lambda w: 20.0 * w[:, 0], rng=rng)
    assert angle_gap(angle_of(belief.mean), 0.0) < 3.0
    mcmc = pg.MCMCBelief(2, 200, log_prior=lambda w: 20.0 * w[:, 0], rng=rng)
    assert angle_gap(angle_of(mcmc.mean), 0.0) < 3.0


@pytest.mark.parametrize(
    "options, name",
    [
        ({"dim": 1}, "dim"),
        ({"num_samples": 0}, "num_samples"),
        ({"beta": 0.0}, "beta"),
        ({"beta": -1.0}, "beta"),
        ({"delta": 0.0}, "delta"),
        ({"beta_demo": -2.0}, "beta_demo"),
        ({"beta_range": (5.0, 1.0)}, "beta_range"),
        ({"beta_range": (1.0, 2.0, 3.0)}, "beta_range"),
        ({"log_prior": lambda w: np.full(len(w), np.nan)}, "log_prior: .* got NaN"),
        ({"log_prior": lambda w: np.full(len(w), -np.inf)}, "log_prior: it is −inf at every"),
    ],
)
def test_bad_options_are_rejected(options, name):
    arguments = {"dim": 2, **options}
    for cls in (pg.ParticleBelief, pg.MCMCBelief):
        with pytest.raises(ValueError, match=name):
            cls(**arguments)


@pytest.mark.parametrize("kind", ["particles", "mcmc", "gp", "ensemble"])
def test_utilities_refuse_non_finite_features(kind):
    # they were NaN or ±inf, silently (the GP's with a RuntimeWarning from its cosines)
    belief = pg.make_belief(kind, pg.TrajectorySet(np.eye(2)), num_samples=4, rng=0)
    for bad in ([[np.nan, 1.0]], [[np.inf, 1.0]], np.full((2, 3, 2), -np.inf)):
        with pytest.raises(ValueError, match="^features: contains NaN or infinite values$"):
            belief.utilities(bad)
    assert belief.utilities([[0.5, 1.0]]).shape == (1, 4)


def test_bad_beta_ranges_features_and_demonstrations_are_named():
    for bad in (None, 5):  # "object of type 'NoneType' has no len()"
        with pytest.raises(TypeError, match="^beta_range: expected .low, high."):
            pg.ParticleBelief(2, learn_beta=True, beta_range=bad)
    belief = pg.ParticleBelief(3, 50, rng=0)
    with pytest.raises(ValueError, match="^features: expected shape .* d = 3"):  # matmul's
        belief.utilities(np.ones((5, 2)))
    np.testing.assert_array_equal(belief.utilities([[1.0, 0.0, 0.0]]),  # a list: no .reshape
                                  belief.utilities(np.array([[1.0, 0.0, 0.0]])))
    pool = pg.TrajectorySet(np.eye(3))
    mixed = [pg.Demonstration(np.ones(3)), pg.Demonstration(np.ones(2))]
    with pytest.raises(ValueError, match="^demonstrations: expected d = 3 features each"):
        belief.add_demonstrations(mixed, pool)
    # a generator was consumed by the type check and then had no len()
    belief.add_demonstrations((pg.Demonstration(row) for row in np.eye(3)[:2]), pool)
    listed = pg.ParticleBelief(3, 50, rng=0)
    listed.add_demonstrations([pg.Demonstration(row) for row in np.eye(3)[:2]], pool)
    np.testing.assert_array_equal(belief.weights, listed.weights)
    before = belief.weights.copy()
    belief.add_demonstrations(np.empty((0, 3)), pool)  # nothing ("the pool is empty")
    np.testing.assert_array_equal(belief.weights, before)


@pytest.mark.parametrize("bad", [None, 3, 2.5, True])
def test_demonstrations_that_are_not_iterable_are_named(bad):
    # they were "'NoneType' object is not iterable"
    belief = pg.ParticleBelief(3, 20, rng=0)
    with pytest.raises(TypeError, match="^demonstrations: expected Demonstration objects"):
        belief.add_demonstrations(bad, pg.TrajectorySet(np.eye(3)))
    assert belief.num_answers == 0


def test_an_ess_threshold_of_zero_is_refused():
    with pytest.raises(ValueError, match=r"ess_threshold: expected a number in \(0, 1\]"):
        pg.ParticleBelief(2, 10, ess_threshold=0)


def test_bad_update_changes_nothing(rng):
    belief = pg.ParticleBelief(2, 100, rng=rng)
    pool = pg.TrajectorySet(rng.standard_normal((5, 2)))
    query = pg.Query.from_pool(pg.Preference(2), [0, 1], pool)
    samples, weights = belief.samples.copy(), belief.weights.copy()
    for answer in (2, -1, None, "0", 0.5):
        with pytest.raises(ValueError, match="answer"):
            belief.update(query, answer)
    other = pg.Query(pg.Preference(2), np.ones((2, 3)))
    with pytest.raises(ValueError, match="query"):
        belief.update(other, 0)
    with pytest.raises(TypeError, match="query"):
        belief.update((0, 1), 0)
    assert belief.num_answers == 0 and belief.history == []
    np.testing.assert_array_equal(belief.samples, samples)
    np.testing.assert_array_equal(belief.weights, weights)


def test_a_prior_with_a_zero_region_survives_demonstrations_and_mcmc():
    # −inf − (−inf) made every particle weight NaN after a demonstration; MCMC kept chains
    # that started where the prior is zero as posterior samples
    import warnings

    from prefgym.queries import Demonstration

    half = lambda samples: np.where(samples[:, 0] > -0.3, 0.0, -np.inf)  # noqa: E731
    belief = pg.ParticleBelief(2, 1000, log_prior=half, rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        belief.add_demonstrations([Demonstration([1.0, 0.0])], pg.TrajectorySet(np.eye(2)))
    assert np.isfinite(belief.weights).all() and belief.effective_sample_size > 100
    assert np.all(belief.weights[belief.samples[:, 0] <= -0.3] == 0)
    cap = lambda samples: np.where(samples[:, 0] > 0.99, 0.0, -np.inf)  # noqa: E731
    for mcmc in (pg.MCMCBelief(2, log_prior=cap, rng=0), pg.MCMCBelief.aprel(2, log_prior=cap,
                                                                              rng=0)):
        assert np.isfinite(mcmc.log_density()).all() and mcmc.samples[:, 0].min() > 0.99
        mcmc.update(pg.Query(pg.Preference(2), np.array([[1.0, 0.2], [0.0, 1.0]])), 0)
        assert np.isfinite(mcmc.log_density()).all()


def test_a_query_keeps_its_own_copy_of_the_features():
    buffer = np.array([[1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    query = pg.Query(pg.Preference(2), buffer[:2])
    assert buffer.flags.writeable  # the caller's array stayed writable
    buffer[:2] = [[0.0, 1.0], [1.0, 0.0]]  # reused: the answered query must not follow it
    np.testing.assert_array_equal(query.features, [[1.0, 0.0], [0.0, 1.0]])
    for steps, error in ((np.ones((7, 3, 5)), ValueError), (np.full((2, 3, 2), np.nan),
                                                           ValueError)):
        with pytest.raises(error, match="step_features"):
            pg.Query(pg.Preference(2), np.eye(2), step_features=steps)


@pytest.mark.parametrize("cls", [pg.ParticleBelief, pg.MCMCBelief])
@pytest.mark.parametrize("demonstrated", [False, True])
def test_a_failed_update_leaves_the_belief_as_it_was(cls, demonstrated):
    # a log_prior that failed while the moves ran (NaN there, an interrupt) left the answer
    # counted (num_answers and history one longer) without the refit: asked again, twice
    armed = [False]

    def log_prior(samples):
        if armed[0]:
            raise FloatingPointError("the prior failed")
        return np.zeros(len(samples))

    pool = pg.TrajectorySet(np.eye(3))
    belief, twin = (cls(3, 200, log_prior=log_prior, rng=5) for _ in range(2))
    query = pg.Query(pg.Preference(2), np.array([[30.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    for each in (belief, twin):
        each.update(query, 1)
    before = (belief.samples.copy(), belief.weights.copy(), belief.log_density())
    armed[0] = True
    with pytest.raises(FloatingPointError):
        if demonstrated:
            belief.add_demonstrations(np.array([[0.0, 0.0, 1.0]]), pool)
        else:
            belief.update(query, 0)  # the other answer: the particles must move
    assert belief.num_answers == 1 and len(belief.history) == 1
    for kept, now in zip(before, (belief.samples, belief.weights, belief.log_density()),
                         strict=True):
        np.testing.assert_array_equal(now, kept)
    armed[0] = False  # the same call again gives what it gives a belief that never failed
    for each in (belief, twin):
        if demonstrated:
            each.add_demonstrations(np.array([[0.0, 0.0, 1.0]]), pool)
        else:
            each.update(query, 0)
    assert belief.num_answers == twin.num_answers == 2 - demonstrated
    np.testing.assert_array_equal(belief.samples, twin.samples)
    np.testing.assert_array_equal(belief.log_density(), twin.log_density())


def test_a_demonstration_keeps_its_own_copy_of_the_features():
    buffer = np.array([1.0, 0.0, 2.0])
    demonstration = pg.Demonstration(buffer, 4)
    buffer[:] = [0.0, 1.0, 0.0]  # reused for the next one: the shown one must not follow
    np.testing.assert_array_equal(demonstration.features, [1.0, 0.0, 2.0])
    assert not demonstration.features.flags.writeable  # frozen, as a Query's features


@pytest.mark.parametrize("cls", [pg.ParticleBelief, pg.MCMCBelief])
def test_learned_betas_stay_in_a_narrow_range(cls):
    # a log-β step of 0.1·N(0, 1) reflected once left [1, 1.02]: 94 % of the samples were
    # outside it after 30 answers (the least 0.42)
    belief = cls(2, 500, learn_beta=True, beta_range=(1.0, 1.02), rng=1)
    _, answers = fixed_answers(pg.Preference(2), num=30)
    for query, answer in answers:
        belief.update(query, answer)
    assert 1.0 <= belief.betas.min() and belief.betas.max() <= 1.02


def test_answer_groups_stack_each_type_in_order_and_copies_are_independent():
    from prefgym.beliefs import AnswerGroups

    pairs, triples = pg.Preference(), pg.FullRanking(3)
    store = AnswerGroups()
    store.add(triples, 4, np.arange(3))
    store.add(pairs, 1, np.array([5, 6]))
    store.add(triples, 0, np.array([7, 8, 9]))
    twin = store.copy()
    store.add(pairs, 0, np.array([1, 2]))
    (kind_a, responses_a, members_a), (kind_b, responses_b, members_b) = store.groups()
    assert (kind_a, kind_b) == (triples, pairs)  # in order of each type's first answer
    assert responses_a.tolist() == [4, 0] and members_a.tolist() == [[0, 1, 2], [7, 8, 9]]
    assert responses_b.tolist() == [1, 0] and members_b.tolist() == [[5, 6], [1, 2]]
    assert store.num_answers == 4 and twin.num_answers == 3
    assert twin.groups()[1][1].tolist() == [1]  # the copy did not see the later answer


@pytest.mark.parametrize(
    "arguments, error, message",
    [
        ((5, 3, None), TypeError, "^rng: expected a numpy.random.Generator"),  # AttributeError
        ((5, 3, 0), TypeError, "^rng: expected a numpy.random.Generator"),
        ((2.5, 3, np.random.default_rng(0)), TypeError, "^num: expected an integer"),
        ((-1, 3, np.random.default_rng(0)), ValueError, "^num: expected an integer ≥ 0"),
        ((5, True, np.random.default_rng(0)), TypeError, "^dim: expected an integer"),
        ((5, 0, np.random.default_rng(0)), ValueError, "^dim: expected an integer ≥ 1"),
    ],
)
def test_sample_unit_sphere_names_a_bad_argument(arguments, error, message):
    with pytest.raises(error, match=message):
        pg.sample_unit_sphere(*arguments)
    assert pg.sample_unit_sphere(np.int64(2), 3, np.random.default_rng(0)).shape == (2, 3)


def test_a_negative_seed_is_named():
    # numpy's "expected non-negative integer" named nothing (beliefs, users, simulate, ...)
    pool = pg.TrajectorySet(np.eye(3))
    query = pg.Query.from_pool(pg.Preference(), (0, 1), pool)
    calls = [lambda: pg.ParticleBelief(3, 10, rng=-1),
             lambda: pg.SoftmaxUser([1.0, 0.0, 0.0]).respond(query, -1),
             lambda: pg.simulate(pool, pg.SoftmaxUser([1.0, 0.0, 0.0]), pg.QueryOptimizer(),
                                 pg.ParticleBelief(3, 10, rng=0), 1, rng=-1)]
    for call in calls:
        with pytest.raises(ValueError, match="^rng: expected an int ≥ 0 or None, got -1$"):
            call()
    assert pg.ParticleBelief(3, 10, rng=np.int64(0)).num_samples == 10


@pytest.mark.parametrize("rng, kind", [("x", "str"), (1.5, "float"), (True, "bool")])
def test_an_rng_that_is_not_one_is_named_with_its_type(rng, kind):
    # as_generator's message said what it expected, not what it got (clone's seed uses it too)
    with pytest.raises(TypeError, match=r"^rng: expected a numpy\.random\.Generator, an int "
                                        rf"seed or None, got {kind}$"):
        pg.ParticleBelief(3, 10, rng=rng)
