"""QueryType.log_likelihood_derivatives against finite differences of log_likelihoods."""

from __future__ import annotations

import numpy as np
import pytest

from prefgym.queries import FullRanking, Preference, WeakComparison

CASES = [
    (Preference(2), 1.0),
    (Preference(3), 1.0),
    (WeakComparison(), 0.3),
    (WeakComparison(), 1.0),
    (WeakComparison(), 2.5),
    (FullRanking(3), 1.0),
    (FullRanking(4), 1.0),
]
IDS = ["pref2", "pref3", "weak0.3", "weak1", "weak2.5", "rank3", "rank4"]


def _log_lik(kind, utilities, responses, delta):
    log_p = kind.log_likelihoods(utilities, delta)
    return np.take_along_axis(log_p, responses[..., None], axis=-1)[..., 0]


def _finite_differences(kind, utilities, responses, delta, step=1e-4):
    """Central differences: gradient (..., K) and Hessian (..., K, K)."""
    size = utilities.shape[-1]
    eye = np.eye(size) * step
    grad = np.empty(utilities.shape)
    hess = np.empty(utilities.shape + (size,))
    for k in range(size):
        up = _log_lik(kind, utilities + eye[k], responses, delta)
        down = _log_lik(kind, utilities - eye[k], responses, delta)
        grad[..., k] = (up - down) / (2 * step)
        for j in range(size):
            pp = _log_lik(kind, utilities + eye[k] + eye[j], responses, delta)
            pm = _log_lik(kind, utilities + eye[k] - eye[j], responses, delta)
            mp = _log_lik(kind, utilities - eye[k] + eye[j], responses, delta)
            mm = _log_lik(kind, utilities - eye[k] - eye[j], responses, delta)
            hess[..., k, j] = (pp - pm - mp + mm) / (4 * step * step)
    return grad, hess


@pytest.mark.parametrize(("kind", "delta"), CASES, ids=IDS)
def test_derivatives_match_finite_differences_with_batch_axes(kind, delta):
    rng = np.random.default_rng(7)
    shape = (3, 5)  # (M, n) leading axes
    utilities = 2.0 * rng.standard_normal(shape + (kind.size,))
    responses = rng.integers(0, kind.num_responses, size=shape)
    grad, hess = kind.log_likelihood_derivatives(utilities, responses, delta)
    assert grad.shape == shape + (kind.size,)
    assert hess.shape == shape + (kind.size, kind.size)
    fd_grad, fd_hess = _finite_differences(kind, utilities, responses, delta)
    # central differences: O(h²) ≈ 1e-8 truncation, rounding ~ 1e-16/h² ≈ 1e-8 for the Hessian
    np.testing.assert_allclose(grad, fd_grad, atol=1e-7, rtol=1e-6)
    np.testing.assert_allclose(hess, fd_hess, atol=2e-6, rtol=1e-5)
    assert np.array_equal(hess, np.swapaxes(hess, -1, -2))
    eigenvalues = np.linalg.eigvalsh(hess)
    assert eigenvalues.max() <= 1e-12


@pytest.mark.parametrize(("kind", "delta"), CASES, ids=IDS)
def test_every_response_matches_finite_differences(kind, delta):
    rng = np.random.default_rng(3)
    responses = np.arange(kind.num_responses)
    utilities = rng.standard_normal((kind.num_responses, kind.size))
    grad, hess = kind.log_likelihood_derivatives(utilities, responses, delta)
    fd_grad, fd_hess = _finite_differences(kind, utilities, responses, delta)
    np.testing.assert_allclose(grad, fd_grad, atol=1e-7, rtol=1e-6)
    np.testing.assert_allclose(hess, fd_hess, atol=2e-6, rtol=1e-5)


def test_preference_closed_form():
    # P(first) = σ(u0 − u1): d/du0 log σ(g) = σ(−g), d²/du0² = −σ(g)σ(−g)
    u = np.array([0.7, -0.4])
    grad, hess = Preference(2).log_likelihood_derivatives(u, np.array(0))
    g = 1.1
    s = 1.0 / (1.0 + np.exp(-g))
    np.testing.assert_allclose(grad, [1 - s, -(1 - s)], rtol=1e-12)
    np.testing.assert_allclose(hess, -s * (1 - s) * np.array([[1, -1], [-1, 1]]), rtol=1e-12)
    # a utility shift leaves the derivatives unchanged, and the gradient sums to zero
    grad2, hess2 = Preference(2).log_likelihood_derivatives(u + 100.0, np.array(0))
    np.testing.assert_allclose(grad2, grad, atol=1e-12)
    np.testing.assert_allclose(hess2, hess, atol=1e-12)


@pytest.mark.parametrize(("kind", "delta"), CASES, ids=IDS)
def test_stable_for_large_utilities(kind, delta):
    rng = np.random.default_rng(11)
    utilities = rng.uniform(-1e4, 1e4, size=(4, 6, kind.size))
    utilities[0, 0] = 1e4 * np.sign(np.arange(kind.size) - 0.5)  # extreme spread
    utilities[0, 1] = 1e4  # all equal and huge
    responses = rng.integers(0, kind.num_responses, size=(4, 6))
    responses[0, :kind.num_responses] = np.arange(min(kind.num_responses, 6))[:6]
    grad, hess = kind.log_likelihood_derivatives(utilities, responses, delta)
    assert np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))
    # bounded: each stage's softmax gradient is at most 1 in size (K stages at most)
    assert np.abs(grad).max() <= kind.size + 1e-9
    assert np.linalg.eigvalsh(hess).max() <= 1e-9
    # all-equal utilities: the shift-invariant answer at u = 0
    ref_grad, ref_hess = kind.log_likelihood_derivatives(
        np.zeros(kind.size), responses[0, 1], delta)
    np.testing.assert_allclose(grad[0, 1], ref_grad, atol=1e-12)
    np.testing.assert_allclose(hess[0, 1], ref_hess, atol=1e-12)
