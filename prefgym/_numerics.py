"""Stable log-sum-exp, softmax and softplus, the reductions under every likelihood, and the
power-of-two rescaling that keeps squares of far-from-unit values finite.

Written here rather than taken from SciPy because they sit in the hottest loops:
``scipy.special.logsumexp`` took 2× as long on a (1000, 200, 3) block and 20× as long on a
3-vector (argument handling), and ``np.logaddexp(0, x)`` 5× as long as this softplus
(numpy 2.4, scipy 1.17, one core).
"""

from __future__ import annotations

import numpy as np


def logsumexp(values: np.ndarray) -> np.ndarray:
    """``log Σ exp`` over the last axis of finite values, without overflow: (..., n) → (...)."""
    top = values.max(axis=-1)
    return top + np.log(np.exp(values - top[..., None]).sum(axis=-1))


def softmax(values: np.ndarray) -> np.ndarray:
    """``exp(x − max x) / Σ`` over the last axis, row by row: (..., n) → (..., n) — a
    belief's weights from its log weights, a softmax choice's shares of its utilities."""
    shares = np.exp(values - values.max(axis=-1, keepdims=True))
    shares /= shares.sum(axis=-1, keepdims=True)  # in place: no second array of the shape
    return shares


def softplus(values: np.ndarray) -> np.ndarray:
    """``log(1 + e^x)`` without overflow, elementwise."""
    return np.maximum(values, 0.0) + np.log1p(np.exp(-np.abs(values)))


SAFE_SCALE = (1e-100, 1e100)
"""Magnitudes whose squares (and sums of them) stay normal floats."""


def scale_exponent(values: np.ndarray) -> int:
    """0 for values whose squares neither overflow nor underflow (ordinary features), else
    the power of two that brings their largest magnitude into [0.5, 1): ``np.ldexp`` by it
    is exact, so sums of squares keep their bits."""
    # the largest and the negated smallest, not max |values|: no copy of a pool's utilities
    largest = float(np.maximum(np.max(values), -np.min(values))) if values.size else 0.0
    if largest == 0.0 or SAFE_SCALE[0] <= largest <= SAFE_SCALE[1]:
        return 0
    return int(np.frexp(largest)[1])


def rescaled(values: np.ndarray) -> tuple[np.ndarray, int]:
    """``values`` times ``2^-e`` and ``e``, the :func:`scale_exponent`: the same array
    (no copy) for ordinary values, else an exact power-of-two rescaling of it."""
    exponent = scale_exponent(values)
    return (np.ldexp(values, -exponent) if exponent else values), exponent
