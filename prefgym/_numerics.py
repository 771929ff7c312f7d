"""Stable log-sum-exp and softplus, the two reductions under every likelihood.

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


def softplus(values: np.ndarray) -> np.ndarray:
    """``log(1 + e^x)`` without overflow, elementwise."""
    return np.maximum(values, 0.0) + np.log1p(np.exp(-np.abs(values)))
