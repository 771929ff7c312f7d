"""GaussianProcessBelief: the Laplace approximation against BoTorch's PairwiseGP and against a
brute-force importance-sampling posterior, the pathwise function samples against the exact
Laplace predictive, every query type, hyperparameter fitting, learning, the optimizer, and
bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from prefgym.gaussian_process import GaussianProcessBelief, SingularKernelError
from prefgym.kernels import FourierFeatures
from prefgym.optimizer import QueryOptimizer
from prefgym.queries import EQUAL, FullRanking, Preference, Query, WeakComparison
from prefgym.trajectories import TrajectorySet


def _answer_log_likelihood(history, points, latent, beta=1.0, delta=1.0):
    """Σ log P(answer | β·f) over the history, with ``latent`` (n, S) at ``points`` → (S,)."""
    keys = {p.tobytes(): i for i, p in enumerate(points)}
    total = np.zeros(latent.shape[1])
    for query, answer in history:
        members = [keys[np.ascontiguousarray(row).tobytes()] for row in query.features]
        log_p = query.query_type.log_likelihoods(beta * latent[members].T, delta)  # (S, R)
        total += log_p[:, query.query_type.response_index(answer)]
    return total


def _jittered_gram(belief, points):
    """The prior covariance of the latent points with the belief's jitter, (n, n)."""
    gram = belief.covariance(points, points)
    return gram + belief.jitter * (belief.outputscale + belief.linear_variance) * np.eye(
        len(points))


def _log_posterior_gradient(belief):
    """Gradient of log p(answers | f) + log N(f; 0, K + jitter) at the Laplace mode (n,)."""
    points = belief.latent_points
    gram = _jittered_gram(belief, points)
    mode = belief.latent_mean
    keys = {p.tobytes(): i for i, p in enumerate(points)}
    gradient = -np.linalg.solve(gram, mode)
    for query, answer in belief.history:
        members = [keys[np.ascontiguousarray(row).tobytes()] for row in query.features]
        kind = query.query_type
        grad, _ = kind.log_likelihood_derivatives(
            belief.beta * mode[members], np.array(kind.response_index(answer)), belief.delta)
        np.add.at(gradient, members, belief.beta * grad)
    return gradient


def _laplace_evidence(belief):
    """log p(answers | f̂) − ½ f̂ᵀK⁻¹f̂ − ½ log det(K Σ⁻¹), from the public views only."""
    points = belief.latent_points
    gram = _jittered_gram(belief, points)
    mode = belief.latent_mean
    fit = _answer_log_likelihood(belief.history, points, mode[:, None], belief.beta,
                                 belief.delta)[0]
    _, log_det_gram = np.linalg.slogdet(gram)
    _, log_det_cov = np.linalg.slogdet(belief.latent_covariance)
    return fit - 0.5 * mode @ np.linalg.solve(gram, mode) - 0.5 * (log_det_gram - log_det_cov)


def _pairs_by_rule(points, reward, count, rng):
    """``count`` random pairs of rows, each answered by the larger ``reward``."""
    out = []
    values = reward(points)
    for _ in range(count):
        i, j = rng.choice(len(points), 2, replace=False)
        out.append((i, j, 0 if values[i] > values[j] else 1))
    return out


# --------------------------------------------------------------------------- 1. BoTorch
@pytest.mark.parametrize(("jitter", "tolerance"), [(1e-8, 1e-6), (1e-6, 2e-5)])
def test_laplace_agrees_with_botorch_pairwise_gp(jitter, tolerance):
    """Same model as PairwiseGP + PairwiseLogitLikelihood (P(winner) = σ(f_w − f_l), β = 1)
    with a fixed ScaleKernel(RBFKernel()). Measured: max |Δmean| 1.2e-8, max |Δcov| 1.6e-8
    with jitter 1e-8 on our side; 1.2e-6 / 1.6e-6 with our default jitter 1e-6·σ², which we
    always add to K_nn while BoTorch adds none to a positive-definite K (its jitter is only a
    fallback). So "agree" = within 1e-6 (jitter 1e-8) and 2e-5 (jitter 1e-6), absolute,
    with the means up to ~1.7 and the variances ~0.9."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("botorch")
    import gpytorch
    from botorch.models import PairwiseGP
    from botorch.models.likelihoods.pairwise import PairwiseLogitLikelihood

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (10, 2))
    lengthscale, outputscale = 0.7, 1.5
    rule = _pairs_by_rule(points, lambda x: np.sin(3 * x[:, 0]) + x[:, 1] ** 2, 20, rng)
    belief = GaussianProcessBelief(2, 20, lengthscale=lengthscale, outputscale=outputscale,
                                   jitter=jitter, rng=1)
    comparisons = []
    for i, j, answer in rule:
        belief.update(Query(Preference(2), points[[i, j]]), answer)
        comparisons.append((i, j) if answer == 0 else (j, i))  # [winner, loser]
    order = [int(np.flatnonzero((points == row).all(axis=1))[0]) for row in belief.latent_points]
    assert sorted(order) == list(range(10))

    kernel = gpytorch.kernels.ScaleKernel(gpytorch.kernels.RBFKernel()).double()
    kernel.base_kernel.lengthscale = torch.tensor(lengthscale, dtype=torch.float64)
    kernel.outputscale = torch.tensor(outputscale, dtype=torch.float64)
    model = PairwiseGP(torch.tensor(points), torch.tensor(comparisons),
                       likelihood=PairwiseLogitLikelihood(), covar_module=kernel)
    model.eval()
    assert kernel.base_kernel.lengthscale.item() == pytest.approx(lengthscale, rel=1e-12)
    assert kernel.outputscale.item() == pytest.approx(outputscale, rel=1e-12)
    with torch.no_grad():
        posterior = model.posterior(torch.tensor(points[order]))
        mean = posterior.mean.numpy().ravel()
        covariance = posterior.covariance_matrix.numpy()
        utility = model.utility.numpy()[order]
    assert np.abs(mean).max() > 0.5  # the answers moved the posterior well away from 0
    np.testing.assert_allclose(belief.latent_mean, mean, atol=tolerance, rtol=0)
    np.testing.assert_allclose(belief.latent_mean, utility, atol=tolerance, rtol=0)
    np.testing.assert_allclose(belief.latent_covariance, covariance, atol=tolerance, rtol=0)
    # the same points' posterior through our own exact predictive
    our_mean, our_cov = belief.posterior(points[order])
    np.testing.assert_allclose(our_mean, mean, atol=tolerance, rtol=0)
    np.testing.assert_allclose(our_cov, covariance, atol=tolerance, rtol=0)


# --------------------------------------------------------------------------- 2. importance sampling
def test_laplace_close_to_importance_sampling_posterior():
    """Prior draws N(0, K) at the latent points, weighted by the exact likelihood of every
    answer (preferences, a weak comparison, a ranking). With 8 answers the posterior is near
    Gaussian; measured gaps: means 0.02–0.05 sd (Laplace is a bit too cautious), covariance
    entries ≤ 0.03 (variances 0.63–0.79). Measured here (9 latent points, ESS 1.25e5):
    mean gap 0.036 sd, covariance gap 0.025 (0.020 with another IS seed, so ~0.005 of it
    is MC error; the importance mean's own sd is < 0.003 sd). Tolerances: means 0.08 sd,
    covariances 0.05; and the posterior must be far from the prior (|mean| up to 0.48 sd,
    covariance moved by 0.36) so the comparison is not vacuous."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (12, 2))
    belief = GaussianProcessBelief(2, 10, lengthscale=0.8, outputscale=1.0, rng=0)
    for _ in range(6):
        i, j = rng.choice(12, 2, replace=False)
        belief.update(Query(Preference(2), points[[i, j]]), int(rng.integers(2)))
    belief.update(Query(WeakComparison(), points[[2, 5]]), EQUAL)
    belief.update(Query(FullRanking(3), points[[1, 7, 9]]), (2, 0, 1))
    latent = belief.latent_points
    assert len(latent) <= 20
    gram = belief.covariance(latent, latent)
    draws = np.linalg.cholesky(gram + 1e-9 * np.eye(len(latent))) @ (
        np.random.default_rng(100).standard_normal((len(latent), 250_000)))
    log_w = _answer_log_likelihood(belief.history, latent, draws)
    weights = np.exp(log_w - log_w.max())
    weights /= weights.sum()
    ess = 1.0 / np.sum(weights**2)
    mean = draws @ weights
    covariance = (draws * weights) @ draws.T - np.outer(mean, mean)
    sd = np.sqrt(np.diag(covariance))
    assert ess > 1e5
    mean_gap = np.abs(belief.latent_mean - mean) / sd
    cov_gap = np.abs(belief.latent_covariance - covariance)
    assert mean_gap.max() <= 0.08, mean_gap.max()
    assert cov_gap.max() <= 0.05, cov_gap.max()
    # not vacuous: the posterior is far from the prior on the same scale
    assert (np.abs(mean) / sd).max() > 0.3
    assert np.abs(gram - covariance).max() > 0.1


# --------------------------------------------------------------------------- 3. pathwise samples
def _belief_with_answers(num_samples=200, num_features=512, answers=12, seed=0, **kw):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-1, 1, (40, 2))
    belief = GaussianProcessBelief(2, num_samples, lengthscale=0.6, outputscale=1.3,
                                   num_features=num_features, beta=2.0, rng=seed, **kw)
    for i, j, answer in _pairs_by_rule(points, lambda x: np.cos(2 * x[:, 0]) - x[:, 1],
                                       answers, rng):
        belief.update(Query(Preference(2), points[[i, j]]), answer)
    return belief


def test_samples_interpolate_latent_samples():
    belief = _belief_with_answers()
    latent = belief.latent_points
    values = belief.utilities(latent) / belief.beta
    # the latent samples f_{n,m} themselves (private: L·a_m), ≈ up to the jitter on K_nn
    expected = belief._cholesky @ belief._sample_whitened
    assert np.abs(values - expected).max() <= 1e-3
    # and log_density is the log posterior of exactly those values
    gram = belief.covariance(latent, latent) + belief.jitter * belief.outputscale * np.eye(
        len(latent))
    prior = -0.5 * np.einsum("nm,nm->m", expected, np.linalg.solve(gram, expected))
    likelihood = _answer_log_likelihood(belief.history, latent, expected, belief.beta)
    np.testing.assert_allclose(belief.log_density(), prior + likelihood, atol=1e-8, rtol=1e-9)


def test_samples_match_exact_laplace_predictive():
    """M = 4000 samples, D = 4096 features, 30 new points. The mean has MC error only
    (E[ψ(x)θ] = 0 exactly): tolerance 4.5·sd/√M per point. A covariance entry has MC sd
    ≤ √((C_ii C_jj + C_ij²)/M) ≤ σ²·√(2/M) ≈ 0.029 and Fourier error ~ σ²·√(2/D) ≈ 0.029:
    tolerance 4·(both) = 0.23. Measured: mean error ≤ 1.57 sd/√M, covariance error 0.059
    (scripts/gp_approximation_error.py splits the two errors for D = 128…2048)."""
    belief = _belief_with_answers(num_samples=4000, num_features=4096)
    new = np.random.default_rng(5).uniform(-1.2, 1.2, (30, 2))
    samples = belief.utilities(new) / belief.beta
    mean, covariance = belief.posterior(new)
    sd = np.sqrt(np.diag(covariance))
    mean_error = np.abs(samples.mean(axis=1) - mean)
    assert np.all(mean_error <= 4.5 * sd / np.sqrt(4000)), (mean_error / sd * np.sqrt(4000)).max()
    scale = belief.outputscale
    cov_error = np.abs(np.cov(samples) - covariance)
    assert cov_error.max() <= 4 * scale * (np.sqrt(2 / 4000) + np.sqrt(2 / 4096)), cov_error.max()
    # the answers moved the posterior: its variances are well below the prior's
    assert np.diag(covariance).min() < 0.8 * scale


def test_utilities_deterministic_and_shapes():
    belief = _belief_with_answers(num_samples=64)
    rows = np.random.default_rng(1).standard_normal((7, 2))
    first, second = belief.utilities(rows), belief.utilities(rows)
    np.testing.assert_array_equal(first, second)
    assert first.shape == (7, 64)
    slates = np.random.default_rng(2).standard_normal((5, 3, 2))
    batched = belief.utilities(slates)
    assert batched.shape == (5, 3, 64)
    np.testing.assert_allclose(batched[2, 1], belief.utilities(slates[2, 1:2])[0], atol=1e-12)
    assert belief.utilities(rows[0]).shape == (64,)
    # an update draws new functions
    belief.update(Query(Preference(2), rows[:2]), 0)
    assert not np.allclose(belief.utilities(rows), first)
    with pytest.raises(ValueError, match="features"):
        belief.utilities(np.zeros((3, 5)))


def test_prior_samples_have_prior_moments():
    belief = GaussianProcessBelief(2, 4000, lengthscale=0.5, outputscale=2.0,
                                   num_features=4096, rng=3)
    rows = np.random.default_rng(4).uniform(-1, 1, (10, 2))
    samples = belief.utilities(rows)
    mean, covariance = belief.posterior(rows)
    np.testing.assert_array_equal(mean, 0.0)
    assert np.abs(np.cov(samples) - covariance).max() <= 4 * 2.0 * (
        np.sqrt(2 / 4000) + np.sqrt(2 / 4096))
    assert belief.latent_points.shape == (0, 2)


# --------------------------------------------------------------------------- 4. query types / mode
QUERIES = [
    (Preference(2), [0, 1]),
    (Preference(3), [0, 1, 2]),
    (WeakComparison(), [0, 1, EQUAL]),
    (FullRanking(3), [(0, 1, 2), (2, 1, 0), (1, 0, 2)]),
]


@pytest.mark.parametrize(("kind", "answers"), QUERIES, ids=["pref2", "pref3", "weak", "rank3"])
def test_every_query_type_and_mode_is_a_maximum(kind, answers):
    rng = np.random.default_rng(8)
    points = rng.uniform(-1, 1, (15, 3))
    belief = GaussianProcessBelief(3, 50, lengthscale=0.9, beta=1.5, delta=0.7, rng=2)
    for t in range(10):
        slate = rng.choice(15, kind.size, replace=False)
        belief.update(Query(kind, points[slate]), answers[t % len(answers)])
    assert belief.num_answers == 10
    n = len(belief.latent_points)
    assert belief.latent_mean.shape == (n,) and belief.latent_covariance.shape == (n, n)
    assert np.abs(belief.latent_mean).max() > 0.05  # not the prior mode
    gradient = _log_posterior_gradient(belief)
    assert np.abs(gradient).max() <= 1e-8, np.abs(gradient).max()  # measured ≤ 1e-12
    # a maximum: moving the mode in any of a few directions lowers the log posterior
    points_ = belief.latent_points
    gram = belief.covariance(points_, points_) + belief.jitter * np.eye(n)

    def log_post(f):
        return (_answer_log_likelihood(belief.history, points_, f[:, None], belief.beta,
                                       belief.delta)[0] - 0.5 * f @ np.linalg.solve(gram, f))

    best = log_post(belief.latent_mean)
    for direction in np.random.default_rng(0).standard_normal((5, n)):
        assert log_post(belief.latent_mean + 0.05 * direction) < best
    # the covariance is the inverse negative Hessian: symmetric PD, smaller than the prior's
    cov = belief.latent_covariance
    np.testing.assert_allclose(cov, cov.T, atol=1e-12)
    assert np.linalg.eigvalsh(cov).min() > 0
    assert np.linalg.eigvalsh(gram - cov).min() > -1e-8
    probabilities = belief.response_probabilities(Query(kind, points[:kind.size]))
    assert probabilities.shape == (kind.num_responses,)
    assert probabilities.sum() == pytest.approx(1.0)


# --------------------------------------------------------------------------- 5. hyperparameters
def _gp_person_answers(seed, count=40, beta=3.0, true_lengthscale=0.4):
    """A GP person (RBF, ℓ = 0.4, σ² = 1, drawn with 2000 Fourier features) on 60 points of
    [-1, 1]², answering ``count`` random pairs with P(first) = σ(β·(r_i − r_j))."""
    rng = np.random.default_rng(seed)
    person = FourierFeatures("rbf", 2, 2000, np.random.default_rng(seed + 1),
                             true_lengthscale, 1.0)
    theta = np.random.default_rng(seed + 2).standard_normal(2000)
    points = rng.uniform(-1, 1, (60, 2))
    reward = person(points) @ theta
    out = []
    for _ in range(count):
        i, j = rng.choice(60, 2, replace=False)
        p_first = 1.0 / (1.0 + np.exp(-beta * (reward[i] - reward[j])))
        out.append((Query(Preference(2), points[[i, j]]), int(rng.random() > p_first)))
    return out


def _fitted_and_fixed(answers):
    fitted = GaussianProcessBelief(2, 20, lengthscale=2.0, outputscale=1.0,
                                   fit_hyperparameters=True, beta=3.0, rng=1)
    fixed = GaussianProcessBelief(2, 20, lengthscale=2.0, outputscale=1.0, beta=3.0, rng=1)
    for query, answer in answers:
        fitted.update(query, answer)
        fixed.update(query, answer)
    return fitted, fixed


def test_fit_hyperparameters_moves_towards_true_lengthscale():
    """True ℓ = 0.4, start ℓ = 2.0 (5× too long). Measured: the fit ends at ℓ = 0.365,
    σ² = 0.83, and the Laplace evidence (computed here from the public views) is −23.22 at
    the fit vs −27.92 at the start values on the same 40 answers. Required: ℓ in
    (0.2, 0.8) — within 2× of the truth, from 5× — and evidence ≥ start + 2."""
    fitted, fixed = _fitted_and_fixed(_gp_person_answers(21))
    assert 0.2 < fitted.lengthscale < 0.8, fitted.lengthscale
    assert fixed.lengthscale == 2.0 and fixed.outputscale == 1.0
    assert _laplace_evidence(fitted) >= _laplace_evidence(fixed) + 2.0


def test_fit_hyperparameters_does_not_end_below_the_set_values():
    """Was a bug: L-BFGS-B warm-started only from the previous fit ran to the lengthscale
    bound (ℓ = 200, σ² = 0.14), where the evidence is flat, and ended at −27.73 < −27.35
    (the set values (2, 1)). The fit now starts from the previous fit, the set values and a
    coarse log grid and keeps the best point. Measured: ℓ = 0.384, σ² = 6.28, evidence
    −19.89."""
    fitted, fixed = _fitted_and_fixed(_gp_person_answers(1))
    assert _laplace_evidence(fitted) >= _laplace_evidence(fixed) + 5.0
    assert fitted.lengthscale < 1.0


@pytest.mark.parametrize("seed", [1, 3, 5])
def test_fit_never_ends_below_the_set_values_or_the_previous_fit(seed):
    """After every answer the fitted evidence is ≥ that of the set values and of the
    previous answer's fit, both on the same answers — also for the fitted linear variance
    (the third amplitude, fitted when set > 0); and the fit stays inside 100× of the set."""
    belief = GaussianProcessBelief(2, 10, lengthscale=2.0, outputscale=1.0,
                                   linear_variance=0.5, fit_hyperparameters=True, beta=3.0,
                                   rng=1)
    for query, answer in _gp_person_answers(seed, count=25):
        before = (belief.lengthscale, belief.outputscale, belief.linear_variance)
        belief.update(query, answer)
        after = (belief.lengthscale, belief.outputscale, belief.linear_variance)
        fitted = belief._fit_state(*after)
        assert fitted >= belief._fit_state(2.0, 1.0, 0.5) - 1e-8
        assert fitted >= belief._fit_state(*before) - 1e-8
        belief._fit_state(*after)
        for value, set_value in zip(after, (2.0, 1.0, 0.5), strict=True):
            assert set_value / 100 * (1 - 1e-9) <= value <= set_value * 100 * (1 + 1e-9)


def test_fit_cost_at_30_answers():
    """One update with fitting at 30 answers (d = 4, 200 samples, linear variance fitted).
    Measured: ~37 ms CPU (vs ~3.7 ms without fitting); required ≤ 150 ms (slow machines)."""
    import time

    rng = np.random.default_rng(0)
    points = rng.standard_normal((300, 4))
    belief = GaussianProcessBelief(4, 200, lengthscale=1.4, linear_variance=0.25,
                                   fit_hyperparameters=True, rng=0)
    costs = []
    for _ in range(30):
        i, j = rng.choice(300, 2, replace=False)
        start = time.process_time()
        belief.update(Query(Preference(2), points[[i, j]]), int(rng.integers(2)))
        costs.append(time.process_time() - start)
    assert np.mean(costs[-5:]) <= 0.15, costs[-5:]


# --------------------------------------------------------------------------- 6. learning
def test_learns_a_nonlinear_reward():
    """40 random pairs answered by a softmax person (β = 4) with the reward
    sin(2.5 x₀) + x₁² − x₂/2 on a 500×3 pool. Measured over 4 seeds: the learned mean's
    Kendall τ 0.60–0.76, the prior mean's (a random smooth function) −0.21…0.25.
    Required: τ > 0.45 and τ > prior τ + 0.3."""
    rng = np.random.default_rng(31)
    features = rng.uniform(-1, 1, (500, 3))
    pool = TrajectorySet(features)
    true = np.sin(2.5 * features[:, 0]) + features[:, 1] ** 2 - 0.5 * features[:, 2]
    belief = GaussianProcessBelief(3, 200, lengthscale=0.8, beta=4.0, rng=31)
    prior_tau = scipy.stats.kendalltau(belief.utilities(features) @ belief.weights,
                                       true).statistic
    for _ in range(40):
        slate = rng.choice(500, 2, replace=False)
        logits = 4.0 * true[slate]
        p = np.exp(logits - logits.max())
        belief.update(Query.from_pool(Preference(2), slate, pool),
                      int(rng.choice(2, p=p / p.sum())))
    tau = scipy.stats.kendalltau(belief.utilities(features) @ belief.weights, true).statistic
    assert tau > 0.45, tau
    assert tau > prior_tau + 0.3, (tau, prior_tau)


# --------------------------------------------------------------------------- 7. optimizer
def test_works_with_the_query_optimizer():
    rng = np.random.default_rng(41)
    pool = TrajectorySet(rng.uniform(-1, 1, (200, 3)))
    belief = GaussianProcessBelief(3, 64, lengthscale=0.8, rng=3)
    for _ in range(3):
        selection = QueryOptimizer("mutual_information", query_type="preference",
                                   num_candidates=300).select(belief, pool, rng)
        assert len(selection.queries) == 1 and selection.slates.shape == (1, 2)
        assert np.all(np.isfinite(selection.scores)) and selection.scores[0] > 0
        belief.update(selection.queries[0], 0)
    for method in ("dpp", "medoids"):
        selection = QueryOptimizer("mutual_information", method, 3, query_type="preference",
                                   num_candidates=300).select(belief, pool, rng)
        assert selection.slates.shape == (3, 2)
        assert len({tuple(sorted(s)) for s in selection.slates.tolist()}) == 3
        for query in selection.queries:
            belief.update(query, 1)
    assert belief.num_answers == 9


# --------------------------------------------------------------------------- 8. bad input
@pytest.mark.parametrize(("kwargs", "name"), [
    ({"lengthscale": 0.0}, "lengthscale"),
    ({"lengthscale": -1.0}, "lengthscale"),
    ({"kernel": "laplace"}, "kernel"),
    ({"num_samples": 0}, "num_samples"),
    ({"linear_variance": -0.1}, "linear_variance"),
    ({"num_features": 0}, "num_features"),
    ({"outputscale": 0.0}, "outputscale"),
])
def test_bad_constructor_arguments(kwargs, name):
    kwargs = {"num_samples": 10, **kwargs}
    with pytest.raises(ValueError, match=name):
        GaussianProcessBelief(2, **kwargs)


def test_flags_are_true_or_false():
    with pytest.raises(TypeError, match="fit_hyperparameters: expected True or False"):
        GaussianProcessBelief(2, num_samples=10, fit_hyperparameters="no")


def test_failed_updates_leave_state_unchanged():
    belief = _belief_with_answers(num_samples=32, answers=5)
    rows = np.random.default_rng(9).standard_normal((6, 2))
    before = (list(belief.history), belief.latent_points, belief.utilities(rows),
              belief.latent_mean, belief.latent_covariance)
    bad = [
        (Query(Preference(2), np.zeros((2, 3))), 0, ValueError),   # wrong d
        ("not a query", 0, TypeError),
        (Query(Preference(2), rows[:2] + 5.0), 2, ValueError),      # answer out of range
        (Query(Preference(2), rows[:2] + 5.0), True, ValueError),   # a bool is no index
        (Query(WeakComparison(), rows[2:4] + 5.0), "same", ValueError),
        (Query(FullRanking(3), rows[:3] + 5.0), (0, 0, 1), ValueError),
    ]
    for query, answer, error in bad:
        with pytest.raises(error):
            belief.update(query, answer)
        assert belief.history == before[0]
        np.testing.assert_array_equal(belief.latent_points, before[1])
        np.testing.assert_array_equal(belief.utilities(rows), before[2])
        np.testing.assert_array_equal(belief.latent_mean, before[3])
        np.testing.assert_array_equal(belief.latent_covariance, before[4])
    # and it still works after the failures
    belief.update(Query(Preference(2), rows[:2] + 5.0), 1)
    assert belief.num_answers == 6 and len(belief.latent_points) == len(before[1]) + 2


def test_an_update_whose_fit_fails_in_scipy_leaves_state_unchanged():
    # features so large that the linear kernel overflows: scipy's "array must not contain
    # infs or NaNs" (a ValueError, not a LinAlgError) left the answer and its two latent
    # points in the belief, unnamed
    belief = GaussianProcessBelief(2, 16, linear_variance=1.0, rng=0)
    rows = np.random.default_rng(9).standard_normal((6, 2))
    belief.update(Query(Preference(2), rows[:2]), 0)
    before = (belief.latent_points, belief.utilities(rows), belief.rng.bit_generator.state)
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(
            ValueError, match="^query: the Laplace fit failed"):
        belief.update(Query(Preference(2), np.array([[1e160, 0.0], [0.0, 1e160]])), 0)
    assert belief.num_answers == 1 and len(belief.history) == 1
    np.testing.assert_array_equal(belief.latent_points, before[0])
    np.testing.assert_array_equal(belief.utilities(rows), before[1])
    assert belief.rng.bit_generator.state == before[2]


def test_a_newton_fit_that_finds_no_mode_is_refused_with_the_belief_unchanged():
    # |u| ~ 1e5 (β = 30, features ~1e4), past the likelihoods' 1e4: Newton's steps
    # overshoot, and after 100 of them the fit of A > B then B > A kept a point that is no
    # mode (by symmetry the mode has f̂_0 = f̂_1) — silently
    rows = np.random.default_rng(0).standard_normal((2, 2)) * 1e4
    belief = GaussianProcessBelief(2, 16, beta=30.0, lengthscale=1e4, outputscale=1e8, rng=0)
    belief.update(Query(Preference(2), rows), 0)
    before = (belief.latent_mean, belief.utilities(rows))
    with pytest.raises(ValueError, match="^query: the Laplace fit failed .*found no mode"):
        belief.update(Query(Preference(2), rows), 1)
    assert belief.num_answers == 1
    np.testing.assert_array_equal(belief.latent_mean, before[0])
    np.testing.assert_array_equal(belief.utilities(rows), before[1])


def test_the_fits_own_named_error_passes_through_with_the_belief_unchanged(monkeypatch):
    # it was re-worded as "the Laplace fit failed ... features this far apart need a smaller
    # output scale", advice that is wrong for a kernel matrix singular even with jitter
    belief = GaussianProcessBelief(2, 16, rng=0)
    rows = np.random.default_rng(9).standard_normal((4, 2))
    belief.update(Query(Preference(2), rows[:2]), 0)
    before = belief.utilities(rows)
    singular = "features: the asked trajectories' kernel matrix is singular even with jitter"

    def fails(*args):
        raise SingularKernelError(singular)

    monkeypatch.setattr(belief, "_fit_state", fails)
    with pytest.raises(ValueError, match=f"^{singular}$"):
        belief.update(Query(Preference(2), rows[2:]), 1)
    monkeypatch.undo()
    assert belief.num_answers == 1
    np.testing.assert_array_equal(belief.utilities(rows), before)


def test_a_value_error_that_is_not_the_fits_passes_through_unworded(monkeypatch):
    # every ValueError of the update was caught as "the Laplace fit failed ... features this
    # far apart", hiding a bug in the sampling (or the answer store) behind wrong advice
    belief = GaussianProcessBelief(2, 16, rng=0)
    rows = np.random.default_rng(9).standard_normal((4, 2))
    belief.update(Query(Preference(2), rows[:2]), 0)
    before = belief.utilities(rows)

    def fails():
        raise ValueError("a bug in the sampling")

    monkeypatch.setattr(belief, "_draw_samples", fails)
    with pytest.raises(ValueError, match="^a bug in the sampling$"):
        belief.update(Query(Preference(2), rows[2:]), 1)
    monkeypatch.undo()
    assert belief.num_answers == 1
    np.testing.assert_array_equal(belief.utilities(rows), before)


def test_utilities_of_frozen_rows_are_kept_until_the_next_update():
    rng = np.random.default_rng(3)
    pool = TrajectorySet(rng.standard_normal((40, 3)))  # read-only features
    belief = GaussianProcessBelief(3, 20, lengthscale=1.0, rng=0)
    first = belief.utilities(pool.features)
    first[:] = 0.0  # the caller's copy: the kept result is not touched
    again = belief.utilities(pool.features)
    assert np.abs(again).max() > 0
    np.testing.assert_array_equal(again, belief.utilities(pool.features[:]))
    writable = pool.features.copy()
    before = belief.utilities(writable)
    writable += 1.0  # a writable array is never taken from the cache
    assert not np.allclose(before, belief.utilities(writable))
    belief.update(Query.from_pool(Preference(2), [0, 1], pool), 0)
    after = belief.utilities(pool.features)
    assert not np.allclose(after, again)
    np.testing.assert_allclose(after, belief._compute_utilities(pool.features))


def test_a_pickled_gp_keeps_no_utilities_cache_of_memory_it_does_not_own():
    # the cache is keyed by the rows' address: a copy kept the key, so another pool that
    # came to live at that address was handed the first pool's utilities
    import pickle

    rng = np.random.default_rng(0)
    belief = GaussianProcessBelief(3, 50, rng=1)
    pool = TrajectorySet(rng.standard_normal((400, 3)))
    belief.update(Query.from_pool(Preference(2), [0, 1], pool), 0)
    belief.utilities(pool.features)  # cached
    copied = pickle.loads(pickle.dumps(belief))
    assert copied._cache is None
    np.testing.assert_array_equal(copied.utilities(pool.features),
                                  belief.utilities(pool.features))


@pytest.mark.parametrize("fit", [False, True])
def test_an_update_whose_fit_fails_leaves_the_belief_as_it_was(fit):
    # features ~1e10 apart: the Laplace Cholesky failed after the answer had been recorded,
    # and every later call failed too
    import pickle

    belief = GaussianProcessBelief(2, 20, linear_variance=0.5, fit_hyperparameters=fit, rng=0)
    far = np.random.default_rng(0).standard_normal((2, 2)) * 1e10
    before = pickle.dumps(belief)
    with pytest.raises(ValueError, match="^query: the Laplace fit failed"):
        belief.update(Query(Preference(2), far), 0)
    assert belief.num_answers == 0 and not belief.history
    assert pickle.dumps(belief) == before
    belief.update(Query(Preference(2), np.eye(2)), 0)  # and it goes on
    assert belief.num_answers == 1
