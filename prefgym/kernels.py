"""Covariance kernels over trajectory features, and random functions drawn from them.

The Gaussian-process belief (:mod:`prefgym.gaussian_process`) and the GP-drawn simulated
people (:mod:`prefgym.people`) both work with these:

- :func:`kernel_matrix` — ``k(x, y)`` of a stationary kernel, ``"rbf"``
  (``σ²·exp(−r²/2)``) or ``"matern52"`` (``σ²·(1 + √5 r + 5r²/3)·exp(−√5 r)``), with
  ``r = ‖x − y‖ / ℓ``.
- :class:`FourierFeatures` — random Fourier features (Rahimi & Recht, 2007):
  ``ψ(x) = σ·√(2/D)·cos(Ω x / ℓ + b)`` with the rows of Ω drawn from the kernel's spectral
  density (Gaussian for the RBF, a Student-t with 5 degrees of freedom for Matérn-5/2), so
  ``ψ(x)·ψ(y) → k(x, y)`` as D grows (error ~ σ²/√D) and ``x ↦ ψ(x)·θ`` with
  ``θ ~ N(0, I_D)`` is (approximately) a draw from the GP — a function defined everywhere,
  evaluated at any points at O(D·d) each.
- :func:`median_lengthscale` — the median distance between feature rows, the usual default ℓ.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prefgym._validation import (
    as_feature_matrix,
    as_feature_rows,
    as_generator,
    choice,
    positive_float,
    positive_int,
)

KERNELS = ("rbf", "matern52")
"""Names of the stationary kernels."""


def _check_kernel(kernel: str, lengthscale: float, outputscale: float) -> tuple[str, float, float]:
    return (choice(kernel, "kernel", KERNELS), positive_float(lengthscale, "lengthscale"),
            positive_float(outputscale, "outputscale"))


def squared_distances(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``‖left_i − right_j‖²`` from the Gram matrix, clipped at 0 (rounding can make the
    expansion slightly negative): (n, d), (m, d) → (n, m). Both are first centred on
    ``left``'s mean, so features far from 0 keep their distances (shifted by 10⁸, an
    N(0, I) pool's came out as 0 and its kernel as 1)."""
    centre = left.mean(axis=0) if len(left) else 0.0
    left, right = left - centre, right - centre
    squared = (np.square(left).sum(1)[:, None] + np.square(right).sum(1)[None]
               - 2.0 * left @ right.T)
    return np.maximum(squared, 0.0)


def kernel_matrix(kernel: str, left: np.ndarray, right: np.ndarray, lengthscale: float,
                  outputscale: float = 1.0) -> np.ndarray:
    """``k(left_i, right_j)`` of a stationary kernel: (n, d), (m, d) → (n, m)."""
    kernel, lengthscale, outputscale = _check_kernel(kernel, lengthscale, outputscale)
    left = _rows(left, "left")
    right = _rows(right, "right", left.shape[1])
    scaled = squared_distances(left, right) / lengthscale**2  # r²
    if kernel == "rbf":
        return outputscale * np.exp(-0.5 * scaled)
    root = np.sqrt(5.0 * scaled)
    return outputscale * (1.0 + root + 5.0 * scaled / 3.0) * np.exp(-root)


def _rows(value: Any, name: str, dim: int | None = None) -> np.ndarray:
    """Finite rows (n ≥ 0, d) — of d = ``dim`` when given — or an error naming ``name``."""
    rows = as_feature_rows(value, dim, name)
    if rows.ndim != 2:
        raise ValueError(f"{name}: expected shape (n, d), got {rows.shape}")
    return rows


class FourierFeatures:
    """Random Fourier features of a stationary kernel: ``ψ(x)``, (..., d) → (..., D).

    Parameters
    ----------
    kernel : {"rbf", "matern52"}
    dim : int
        Feature dimension d of the inputs.
    num_features : int
        D.
    rng : numpy.random.Generator
        Draws the frequencies Ω (D, d) and phases b (D,) once; ``lengthscale`` and
        ``outputscale`` may be changed afterwards (Ω is stored unscaled), which stretches
        every function drawn with these features instead of drawing new ones.
    lengthscale, outputscale : float
        ℓ and σ² of the kernel.
    """

    def __init__(self, kernel: str, dim: int, num_features: int, rng: np.random.Generator,
                 lengthscale: float = 1.0, outputscale: float = 1.0) -> None:
        self.kernel, self.lengthscale, self.outputscale = _check_kernel(
            kernel, lengthscale, outputscale)
        self.dim = positive_int(dim, "dim")
        self.num_features = positive_int(num_features, "num_features")
        rng = as_generator(rng)
        frequencies = rng.standard_normal((self.num_features, self.dim))
        if self.kernel == "matern52":  # Student-t with 2ν = 5 degrees of freedom
            frequencies *= np.sqrt(5.0 / rng.chisquare(5.0, size=(self.num_features, 1)))
        self._frequencies = frequencies
        self._phases = rng.uniform(0.0, 2.0 * np.pi, size=self.num_features)

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """ψ of each row: (..., d) → (..., D)."""
        features = as_feature_rows(features, self.dim)
        projected = features @ (self._frequencies.T / self.lengthscale)
        projected += self._phases
        np.cos(projected, out=projected)
        projected *= np.sqrt(2.0 * self.outputscale / self.num_features)
        return projected


def median_lengthscale(features: np.ndarray, max_points: int = 1000) -> float:
    """The median Euclidean distance between distinct rows of ``features`` (N, d) — of the
    first ``max_points`` rows for a large pool; 1 when every row is the same."""
    points = as_feature_matrix(features, "features")[:positive_int(max_points, "max_points")]
    # equal rows by value (+ 0.0: −0.0 is 0.0), not by a small squared distance: the Gram
    # expansion leaves rounding of ~1e-15·‖x‖² between a row and its copy
    ids = np.unique(points + 0.0, axis=0, return_inverse=True)[1].ravel()
    upper = squared_distances(points, points)[np.triu(ids[:, None] != ids[None], k=1)]
    return float(np.median(np.sqrt(upper))) if upper.size else 1.0
