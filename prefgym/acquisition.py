"""Acquisition functions: how informative a candidate query is under the current belief.

Two families, each a small pure function:

- **Scores over candidate likelihoods** (any query type): take ``log_probs`` of shape
  ``(C, M, R)`` — log P(response r | candidate c, sample m) — and sample weights ``π`` (M,),
  and return one score per candidate (C,), to be maximised: :func:`mutual_information`,
  :func:`volume_removal` (and :func:`random_scores`, which ignores the belief).
- **Planners over belief samples** (they plan over the pool: each sample's best trajectory):
  :func:`disagreement`, :func:`regret` (pairs only) and :func:`thompson`; they return slates
  of pool indices with their scores. No slate ever shows a trajectory twice.
"""

from __future__ import annotations

import numpy as np
from scipy.special import xlogy

_LOG_FLOOR = np.finfo(np.float64).min  # stands in for log 0 so that 0·log 0 = 0
_DISAGREEMENT_LAMBDA = 0.01

SCORE_ACQUISITIONS = ("mutual_information", "volume_removal", "random")
PLANNER_ACQUISITIONS = ("disagreement", "regret", "thompson")
ACQUISITIONS = SCORE_ACQUISITIONS + PLANNER_ACQUISITIONS


def predictive(log_probs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Belief-averaged answer probabilities ``p̄_{c,r} = Σ_m π_m P_{c,m,r}``: (C, M, R) → (C, R)."""
    return np.matmul(np.exp(log_probs).transpose(0, 2, 1), weights)


def mutual_information(log_probs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Mutual information between the answer and w, in bits, shape (C,).

    ``I = Σ_m π_m Σ_r P_{m,r} log2(P_{m,r} / p̄_r)``, with 0·log 0 = 0.
    """
    finite = np.maximum(log_probs, _LOG_FLOOR)
    probs = np.exp(finite)
    marginal = np.matmul(probs.transpose(0, 2, 1), weights)
    # Σ_m π_m Σ_r P log P as one matrix-vector product over the flattened (M·R) axis.
    finite *= probs
    conditional = finite.reshape(len(finite), -1) @ np.repeat(weights, finite.shape[2])
    information = (conditional - xlogy(marginal, marginal).sum(axis=1)) / np.log(2.0)
    return np.maximum(information, 0.0)


def volume_removal(log_probs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Expected removed volume ``1 − Σ_r p̄_r²``, shape (C,).

    Maximising it prefers queries whose answers are hard to predict. (The reference
    maximises ``Σ_r p̄_r²`` instead — the most predictable query — a sign error.)
    """
    marginal = predictive(log_probs, weights)
    return 1.0 - np.square(marginal).sum(axis=1)


def random_scores(num_candidates: int, rng: np.random.Generator) -> np.ndarray:
    """Independent uniform scores, shape (C,): picking the top ones is uniform sampling."""
    return rng.random(num_candidates)


def best_trajectories(samples: np.ndarray, pool_features: np.ndarray) -> np.ndarray:
    """Each sample's highest-reward trajectory: (M, d), (N, d) → (M,) indices."""
    return np.argmax(samples @ pool_features.T, axis=1)


def _unique_slates(
    first: np.ndarray, second: np.ndarray, scores: np.ndarray, pool_size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Distinct unordered pairs, each with its best score: (P,) ×3 → (S, 2), (S,)."""
    low, high = np.minimum(first, second), np.maximum(first, second)
    order = np.argsort(-scores, kind="stable")
    _, keep = np.unique(low[order] * pool_size + high[order], return_index=True)
    keep = order[keep]
    return np.stack([low[keep], high[keep]], axis=1), scores[keep]


def _sample_pairs(num: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(num, k=1)


def _relative_density(log_density: np.ndarray) -> np.ndarray:
    """Posterior density at each sample, rescaled so that the largest is 1 (no underflow)."""
    return np.exp(log_density - log_density.max())


def disagreement(
    samples: np.ndarray,
    log_density: np.ndarray,
    pool_features: np.ndarray,
    lam: float = _DISAGREEMENT_LAMBDA,
) -> tuple[np.ndarray, np.ndarray]:
    """Katz et al.'s disagreement over pairs of belief samples (pairwise queries).

    For samples a, b the score is ``ρ_a·ρ_b + λ·‖w_a − w_b‖`` (ρ: posterior density, max 1)
    and the query pairs the best trajectory under ``w_a`` with the best under ``w_b``.

    Parameters
    ----------
    samples : ndarray, shape (M, d)
    log_density : ndarray, shape (M,)
        Unnormalised log posterior density at each sample.
    pool_features : ndarray, shape (N, d)
    lam : float
        Weight λ of the disagreement term.

    Returns
    -------
    slates : ndarray, shape (S, 2)
        Distinct pairs of pool indices (S may be 0 if every sample plans the same trajectory).
    scores : ndarray, shape (S,)
    """
    best = best_trajectories(samples, pool_features)
    density = _relative_density(log_density)
    a, b = _sample_pairs(samples.shape[0])
    differ = best[a] != best[b]
    a, b = a[differ], b[differ]
    scores = density[a] * density[b] + lam * np.linalg.norm(samples[a] - samples[b], axis=1)
    return _unique_slates(best[a], best[b], scores, pool_features.shape[0])


def regret(
    samples: np.ndarray, log_density: np.ndarray, pool_features: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Wilde et al.'s regret over pairs of belief samples (pairwise queries).

    For samples a, b with planned trajectories ξ_a, ξ_b the score is
    ``ρ_a·ρ_b·[(R_a(ξ_a) − R_a(ξ_b)) + (R_b(ξ_b) − R_b(ξ_a))]`` with ``R_a(ξ) = w_a·φ(ξ)``:
    how much each reward loses by following the other's plan. A difference of rewards,
    not the reference's ratio (which assumes rewards are positive).

    Shapes as for :func:`disagreement`.
    """
    rewards = samples @ pool_features.T  # (M, N)
    best = np.argmax(rewards, axis=1)
    density = _relative_density(log_density)
    a, b = _sample_pairs(samples.shape[0])
    differ = best[a] != best[b]
    a, b = a[differ], b[differ]
    loss = (rewards[a, best[a]] - rewards[a, best[b]]) + (rewards[b, best[b]] - rewards[b, best[a]])
    scores = density[a] * density[b] * loss
    return _unique_slates(best[a], best[b], scores, pool_features.shape[0])


def thompson(
    samples: np.ndarray,
    weights: np.ndarray,
    pool_features: np.ndarray,
    size: int,
    rng: np.random.Generator,
    best: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """One Thompson-sampling slate of ``size`` distinct trajectories.

    Samples are drawn by their weights π (not re-weighted by density); each proposes its
    best trajectory; duplicates are drawn again (up to 10·K draws in all), and any places
    still empty are filled with distinct random trajectories.

    Returns
    -------
    slate : ndarray, shape (size,)
    score : float
        Belief mass of the samples whose best trajectory is in the slate.

    ``best`` (M,), each sample's best trajectory, may be passed to skip recomputing it
    when drawing several slates from one belief.
    """
    if best is None:
        best = best_trajectories(samples, pool_features)
    drawn = rng.choice(samples.shape[0], size=10 * size, p=weights)
    proposals = best[drawn]
    _, first_seen = np.unique(proposals, return_index=True)
    slate = proposals[np.sort(first_seen)][:size]
    if slate.size < size:
        unused = np.setdiff1d(np.arange(pool_features.shape[0]), slate)
        slate = np.concatenate([slate, rng.choice(unused, size=size - slate.size, replace=False)])
    return slate, float(weights[np.isin(best, slate)].sum())
