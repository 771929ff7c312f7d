"""prefgym.kernels: closed-form kernel values, random Fourier features, median lengthscale."""

from __future__ import annotations

import numpy as np
import pytest

from prefgym.kernels import FourierFeatures, kernel_matrix, median_lengthscale

# Points on a line at distances 0, 1, 2, 3 from the origin, so r = distance / ℓ.
LINE = np.array([[0.0, 0.0], [0.6, 0.8], [1.2, 1.6], [0.0, 3.0]])  # |x_i| = 0, 1, 2, 3


def test_rbf_closed_form():
    # ℓ = 2, σ² = 1.5: k(r) = 1.5·exp(−r²/2) at r = 0, 0.5, 1, 1.5
    got = kernel_matrix("rbf", LINE[:1], LINE, lengthscale=2.0, outputscale=1.5)[0]
    expected = [1.5, 1.5 * 0.8824969025845955, 1.5 * 0.6065306597126334,
                1.5 * 0.32465246735834974]
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_matern52_closed_form():
    # ℓ = 1, σ² = 2: k(r) = 2·(1 + √5 r + 5r²/3)·exp(−√5 r); hand values at r = 1, 2, 3
    got = kernel_matrix("matern52", LINE[:1], LINE, lengthscale=1.0, outputscale=2.0)[0]
    expected = [2.0,
                2.0 * (1 + 2.23606797749979 + 5 / 3) * 0.10687792566038573,  # 1.047988
                2.0 * (1 + 4.47213595499958 + 20 / 3) * 0.01142289099346694,  # 0.277320
                2.0 * (1 + 6.708203932499369 + 15.0) * 0.0012208548944264495]  # 0.055447
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    np.testing.assert_allclose(got[1:], [1.0479882176636406, 0.27732043827700853,
                                         0.05544684382925161], rtol=1e-9)


@pytest.mark.parametrize("kernel", ["rbf", "matern52"])
def test_kernel_matrix_symmetric_psd(kernel):
    rng = np.random.default_rng(0)
    points = rng.standard_normal((40, 3))
    matrix = kernel_matrix(kernel, points, points, lengthscale=0.8, outputscale=1.3)
    assert matrix.shape == (40, 40)
    np.testing.assert_allclose(matrix, matrix.T, atol=1e-14)
    np.testing.assert_allclose(np.diag(matrix), 1.3, atol=1e-12)
    assert np.linalg.eigvalsh(matrix).min() > -1e-10
    assert np.all(matrix <= 1.3 + 1e-12) and np.all(matrix > 0)
    # rectangular blocks agree with the square matrix
    np.testing.assert_allclose(
        kernel_matrix(kernel, points[:5], points[5:12], 0.8, 1.3), matrix[:5, 5:12], atol=1e-14)


@pytest.mark.parametrize("kernel", ["rbf", "matern52"])
def test_fourier_features_converge_to_kernel(kernel):
    # ψ(x)·ψ(y) = σ²/D Σ_j [cos(ω_j·(x−y)/ℓ) + cos(ω_j·(x+y)/ℓ + 2b_j)]: an average of D
    # i.i.d. terms of variance ≤ σ⁴·(1 + 1/2) ≤ 2σ⁴, so its sd is ≤ σ²·√(2/D) and 4 sd
    # is 4σ²√(2/D) ≈ 0.040σ² at D = 20000 (a 1e-4 chance per entry under a Gaussian tail).
    rng = np.random.default_rng(1)
    points = rng.standard_normal((15, 3))
    lengthscale, outputscale, count = 1.1, 0.7, 20000
    features = FourierFeatures(kernel, 3, count, np.random.default_rng(2), lengthscale,
                               outputscale)
    psi = features(points)
    assert psi.shape == (15, count)
    approx = psi @ psi.T
    exact = kernel_matrix(kernel, points, points, lengthscale, outputscale)
    bound = 4 * outputscale * np.sqrt(2 / count)
    error = np.abs(approx - exact)
    assert error.max() <= bound
    # and it is a real approximation, not a coincidence: with D = 20 it is far off
    rough = FourierFeatures(kernel, 3, 20, np.random.default_rng(2), lengthscale, outputscale)
    assert np.abs(rough(points) @ rough(points).T - exact).max() > 5 * error.max()


def test_fourier_features_batch_axes_and_determinism():
    points = np.random.default_rng(3).standard_normal((2, 5, 4))
    first = FourierFeatures("matern52", 4, 64, np.random.default_rng(9))
    second = FourierFeatures("matern52", 4, 64, np.random.default_rng(9))
    other = FourierFeatures("matern52", 4, 64, np.random.default_rng(10))
    assert first(points).shape == (2, 5, 64)
    np.testing.assert_array_equal(first(points), second(points))
    assert not np.allclose(first(points), other(points))
    np.testing.assert_allclose(first(points)[1], first(points[1]), atol=1e-14)


def test_changing_lengthscale_rescales_same_frequencies():
    points = np.random.default_rng(4).standard_normal((6, 2))
    features = FourierFeatures("rbf", 2, 128, np.random.default_rng(5), 1.0, 1.0)
    before = features(points)
    features.lengthscale = 2.5
    features.outputscale = 4.0
    # same Ω and b: ψ_{ℓ=2.5, σ²=4}(x) = 2·ψ_{ℓ=1, σ²=1}(x / 2.5)
    np.testing.assert_allclose(features(points * 2.5), 2.0 * before, atol=1e-12)
    assert not np.allclose(features(points), 2.0 * before)


def test_median_lengthscale_hand_examples():
    # 1-d points 0, 1, 3: distances 1, 3, 2 → median 2
    assert median_lengthscale(np.array([[0.0], [1.0], [3.0]])) == pytest.approx(2.0)
    # LINE: pairwise distances 1, 2, 3, 1, √(0.6² + 2.2²), √(1.2² + 1.4²) → median of six
    distances = [1, 2, 3, 1, np.hypot(0.6, 2.2), np.hypot(1.2, 1.4)]
    assert median_lengthscale(LINE) == pytest.approx(np.median(distances), rel=1e-12)
    # duplicates are not distances: [0, 0, 2] → the two distances 2, 2
    assert median_lengthscale(np.array([[0.0], [0.0], [2.0]])) == pytest.approx(2.0)
    assert median_lengthscale(np.ones((4, 3))) == 1.0
    # only the first max_points rows count
    assert median_lengthscale(np.array([[0.0], [1.0], [10.0], [20.0]]),
                              max_points=2) == pytest.approx(1.0)


def test_median_lengthscale_leaves_out_every_pair_of_equal_rows():
    # a row and its copy came out ~4e-8 apart (rounding of the Gram expansion, above the
    # 1e-24 cut-off) for 135 of the 900 copy pairs: the median fell to 2.845 from 2.866
    base = np.random.default_rng(0).standard_normal((20, 5))
    pool = np.repeat(base, 10, axis=0)  # every trajectory ten times
    distances = np.linalg.norm(pool[:, None] - pool[None], axis=-1)
    different = np.repeat(np.arange(20), 10)
    upper = np.triu(different[:, None] != different[None], k=1)
    expected = np.median(distances[upper])
    assert median_lengthscale(pool) == pytest.approx(expected, rel=1e-12)
    assert median_lengthscale(np.repeat(base * 1e3, 3, axis=0)) == pytest.approx(
        1e3 * median_lengthscale(base), rel=1e-9)
    assert median_lengthscale(np.array([[0.0, 1.0], [-0.0, 1.0], [0.0, 3.0]])) == 2.0


@pytest.mark.parametrize("lengthscale", [0.0, -1.0])
def test_bad_lengthscale(lengthscale):
    with pytest.raises(ValueError, match="lengthscale"):
        kernel_matrix("rbf", LINE, LINE, lengthscale)
    with pytest.raises(ValueError, match="lengthscale"):
        FourierFeatures("rbf", 2, 8, np.random.default_rng(0), lengthscale)


def test_bad_kernel_and_sizes():
    with pytest.raises(ValueError, match="kernel"):
        kernel_matrix("laplace", LINE, LINE, 1.0)
    with pytest.raises(ValueError, match="kernel"):
        FourierFeatures("periodic", 2, 8, np.random.default_rng(0))
    with pytest.raises(ValueError, match="num_features"):
        FourierFeatures("rbf", 2, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="outputscale"):
        kernel_matrix("rbf", LINE, LINE, 1.0, outputscale=0.0)


def test_bad_rows_are_named():
    rng = np.random.default_rng(0)
    for left, right, message in ((np.ones(3), np.ones((2, 3)), r"left: expected shape \(n, d\)"),
                                 (np.ones((2, 3)), np.ones((2, 4)), "right: .*d = 3"),
                                 ([[np.nan]], [[0.0]], "left: contains NaN")):
        with pytest.raises(ValueError, match=message):
            kernel_matrix("rbf", left, right, 1.0)
    assert kernel_matrix("rbf", np.ones((0, 2)), np.ones((3, 2)), 1.0).shape == (0, 3)
    with pytest.raises(TypeError, match="rng"):
        FourierFeatures("rbf", 2, 8, "seed")
    assert FourierFeatures("rbf", 2, 8, 0)(np.ones((1, 2))).shape == (1, 8)  # an int seeds it
    with pytest.raises(ValueError, match="features: .*d = 2"):
        FourierFeatures("rbf", 2, 8, rng)(np.ones((1, 3)))


def test_distances_and_kernels_do_not_change_when_the_features_are_shifted():
    # the Gram expansion cancelled: shifted by 1e8 the kernel of an N(0, I) pool was all ~1
    # and its median distance 2.83 instead of 2.13
    points = np.random.default_rng(0).standard_normal((50, 3))
    for shift in (1e6, 1e8):
        np.testing.assert_allclose(kernel_matrix("rbf", points + shift, points + shift, 1.0),
                                   kernel_matrix("rbf", points, points, 1.0), atol=1e-6)
        assert median_lengthscale(points + shift) == pytest.approx(median_lengthscale(points),
                                                                   rel=1e-6)


def test_kernel_matrix_takes_lists():  # read left.shape of the list
    np.testing.assert_allclose(kernel_matrix("rbf", [[0.0, 1.0]], [[1.0, 1.0]], 1.0),
                               [[np.exp(-0.5)]])
