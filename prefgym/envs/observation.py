"""What the query-selection env shows a policy: the belief and the candidate queries.

- ``belief``: a fixed-size summary — mean direction (d), upper triangle of the covariance,
  effective sample size / M, queries used / budget — clipped to [−1, 1].
- With a candidate list: ``candidates`` (C, K, d) features, ``action_mask`` (C,), and
  ``utilities`` (C, K, 2): for each slate member, the belief's mean and standard deviation
  of its utility advantage ``u_k − mean_j u_j`` over the rest of its slate. These are
  statistics of ``belief.utilities``, so they mean the same for any kind of belief; a
  linear belief (``u = β·w·φ``) gets them in closed form from the first two moments of
  β·w, d² numbers per member instead of M (:func:`linear_member_statistics`).
Masked or padded candidates are all zeros. ``utilities`` are clipped to their box: its
bound is exact for a linear belief (``2β·max‖φ‖``), but a network ensemble's utilities
are not bounded by the features.

A belief that is not over linear weights (a Gaussian process, an ensemble) is summarised by
each sample's best linear fit over the pool (:func:`fitted_weights`): the summary of a
linear belief whose samples are those fits, while the candidates' statistics come from its
utilities themselves.

The encoder works on stacks of E beliefs (:meth:`ObservationEncoder.encode_stack`): the
vector env encodes all its envs in one call, the single env is the stack of one.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from prefgym.beliefs import (
    Belief,
    UtilityBelief,
    effective_sample_sizes,
    mean_directions,
    weighted_covariances,
)
from prefgym.trajectories import TrajectorySet

_CHUNK_ELEMENTS = 1 << 17


def _deviation(second: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """The standard deviation ``sqrt(E[x²] − E[x]²)`` from the first two moments, at least 0
    (rounding can leave the difference slightly negative)."""
    return np.sqrt(np.maximum(second - mean**2, 0.0))


def linear_member_statistics(features: np.ndarray, samples: np.ndarray, betas: np.ndarray,
                             weights: np.ndarray) -> np.ndarray:
    """:func:`member_statistics` of E linear beliefs at once, from the moments of β·w.

    A member's advantage ``β·w·a_k`` with ``a_k = φ_k − mean_j φ_j`` has mean
    ``a_k·Σ_m π_m β_m w_m`` and second moment ``a_kᵀ (Σ_m π_m β_m² w_m w_mᵀ) a_k``.

    Parameters
    ----------
    features : ndarray, shape (E, C, K, d)
        The members' features.
    samples : ndarray, shape (E, M, d)
    betas, weights : ndarray, shape (E, M)

    Returns
    -------
    ndarray, shape (E, C, K, 2)
        Mean and standard deviation of each member's advantage under its belief.
    """
    count, num, size, dim = features.shape
    scaled = weights * betas
    first = np.matmul(scaled[:, None, :], samples).transpose(0, 2, 1)  # (E, d, 1)
    second = np.matmul((samples * (scaled * betas)[..., None]).transpose(0, 2, 1), samples)
    # Slices and one (C·K, d) product per belief: numpy reduces over tiny axes and
    # multiplies stacks of tiny matrices slowly.
    centre = features[:, :, 0].copy()
    for member in range(1, size):
        centre += features[:, :, member]
    advantages = (features - (centre / size)[:, :, None]).reshape(count, num * size, dim)
    out = np.empty((count, num * size, 2))
    out[..., 0] = np.matmul(advantages, first)[..., 0]
    spread = np.matmul(advantages, second)
    moments = spread[..., 0] * advantages[..., 0]
    for axis in range(1, dim):
        moments += spread[..., axis] * advantages[..., axis]
    out[..., 1] = _deviation(moments, out[..., 0])
    return out.reshape(count, num, size, 2)


def fitted_weights(belief: UtilityBelief, pool: TrajectorySet) -> tuple[np.ndarray, np.ndarray]:
    """Each sample's best linear fit over the pool: least squares of its utilities on the
    features (both centred over the pool), as unit directions (M, d) and their lengths (M,)
    — what a linear belief's samples and β would be (a linear belief gives back its own)."""
    features = pool.features
    centred = features - features.mean(axis=0)
    utilities = belief.utilities(features)  # (N, M)
    coefficients = np.linalg.lstsq(centred, utilities - utilities.mean(axis=0), rcond=None)[0]
    lengths = np.linalg.norm(coefficients, axis=0)
    directions = coefficients.T / np.where(lengths > 0, lengths, 1.0)[:, None]
    return directions, lengths


def member_statistics(belief: UtilityBelief, pool: TrajectorySet, slates: np.ndarray) -> np.ndarray:
    """Mean and standard deviation over the belief of each member's utility advantage.

    Parameters
    ----------
    belief : UtilityBelief
        Any belief: only its utilities and weights are used (a linear
        :class:`~prefgym.beliefs.Belief`: its samples, β and weights, in closed form).
    pool : TrajectorySet
    slates : ndarray, shape (C, K)

    Returns
    -------
    ndarray, shape (C, K, 2)
        ``[..., 0]``: ``E_π[u_k − s]``, ``[..., 1]``: ``sd_π[u_k − s]`` with s the slate's
        mean utility.
    """
    if isinstance(belief, Belief):
        return linear_member_statistics(pool.features[slates][None], belief.samples[None],
                                        belief.betas[None], belief.weights[None])[0]
    count, size = slates.shape
    weights = belief.weights
    out = np.empty((count, size, 2))
    if len(pool) ** 2 <= 4 * count * size:
        # Many candidates for the pool: second moments from the Gram matrix E_π[u_i u_j].
        utilities = belief.utilities(pool.features)  # (N, M)
        gram = (utilities * weights) @ utilities.T  # (N, N)
        centring = np.eye(size) - 1.0 / size
        mean_utility = utilities @ weights  # (N,)
        out[..., 0] = mean_utility[slates] @ centring
        moments = gram[slates[:, :, None], slates[:, None, :]]  # (C, K, K)
        second = np.einsum("kl,clm,km->ck", centring, moments, centring)
        out[..., 1] = _deviation(second, out[..., 0])
        return out
    chunk = max(1, _CHUNK_ELEMENTS // (size * belief.num_samples))
    for start in range(0, count, chunk):
        span = slice(start, start + chunk)
        block = belief.utilities(pool.features[slates[span]])  # (c, K, M)
        if size == 2:  # the members' advantages are ±(u_0 − u_1)/2
            half = 0.5 * (block[:, 0] - block[:, 1])
            mean = half @ weights
            spread = _deviation(np.square(half) @ weights, mean)
            out[span, 0, 0], out[span, 1, 0] = mean, -mean
            out[span, :, 1] = spread[:, None]
            continue
        advantage = block - block.sum(axis=1, keepdims=True) * (1.0 / size)
        mean = advantage @ weights
        out[span, :, 0] = mean
        out[span, :, 1] = _deviation(np.square(advantage) @ weights, mean)
    return out


class ObservationEncoder:
    """The observation space of one env, and the observations in it.

    Parameters
    ----------
    pool : TrajectorySet
    budget : int
    size : int
        K.
    num_candidates : int or None
        C for a candidate list; None when the env takes slates straight from the pool.
    feature_bound : float
        Bound on |features| (the ``candidates`` box).
    utility_bound : float
        Bound on |utility advantages| (the ``utilities`` box).
    """

    def __init__(self, pool: TrajectorySet, budget: int, size: int, num_candidates: int | None,
                 feature_bound: float, utility_bound: float) -> None:
        dim = pool.dim
        self.budget = budget
        self.num_candidates = num_candidates
        self._utility_bound = utility_bound
        self._triu = np.triu_indices(dim)
        parts: dict[str, spaces.Space] = {
            "belief": spaces.Box(-1.0, 1.0, (dim + dim * (dim + 1) // 2 + 2,), np.float32)}
        if num_candidates is not None:
            parts["candidates"] = spaces.Box(-feature_bound, feature_bound,
                                             (num_candidates, size, dim), np.float32)
            parts["utilities"] = spaces.Box(-utility_bound, utility_bound,
                                            (num_candidates, size, 2), np.float32)
            parts["action_mask"] = spaces.MultiBinary(num_candidates)
        self.space = spaces.Dict(parts)

    def encode(self, belief: UtilityBelief, pool: TrajectorySet, used: int,
               candidate_slates: np.ndarray | None = None,
               candidate_mask: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """One env's observation; the candidate parts only with a candidate list."""
        slates = None if candidate_slates is None else candidate_slates[None]
        statistics = None
        if isinstance(belief, Belief):
            samples, betas = belief.samples, belief.betas
        else:
            samples, betas = fitted_weights(belief, pool)
            if slates is not None:
                statistics = member_statistics(belief, pool, candidate_slates)[None]
        stacked = self.encode_stack(
            samples[None], betas[None], belief.weights[None], np.array([used]), pool, slates,
            None if candidate_mask is None else candidate_mask[None], statistics)
        return {name: part[0] for name, part in stacked.items()}

    def encode_stack(self, samples: np.ndarray, betas: np.ndarray, weights: np.ndarray,
                     used: np.ndarray, pool: TrajectorySet,
                     candidate_slates: np.ndarray | None = None,
                     candidate_mask: np.ndarray | None = None,
                     statistics: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The observations of E envs with linear beliefs, each part stacked (E, ...).

        Parameters
        ----------
        samples : ndarray, shape (E, M, d)
        betas, weights : ndarray, shape (E, M)
        used : ndarray, shape (E,)
            Queries used so far.
        pool : TrajectorySet
        candidate_slates : ndarray, shape (E, C, K), optional
        candidate_mask : ndarray of int8, shape (E, C), optional
        statistics : ndarray, shape (E, C, K, 2), optional
            The candidates' :func:`member_statistics`, when they are not those of the
            linear beliefs given (a non-linear belief's own).
        """
        covariances = weighted_covariances(samples, weights)
        summary = np.concatenate([
            mean_directions(samples, weights),
            covariances[:, self._triu[0], self._triu[1]],
            (effective_sample_sizes(weights) / samples.shape[1])[:, None],
            (used / self.budget)[:, None],
        ], axis=1)
        observation = {"belief": np.clip(summary, -1.0, 1.0).astype(np.float32)}
        if self.num_candidates is None:
            return observation
        hidden = candidate_mask == 0
        features = pool.features[candidate_slates]
        if statistics is None:
            statistics = linear_member_statistics(features, samples, betas, weights)
        if hidden.any():
            features[hidden] = 0.0
            statistics[hidden] = 0.0
        observation.update({"candidates": features.astype(np.float32),
                            "utilities": np.clip(statistics, -self._utility_bound,
                                                 self._utility_bound).astype(np.float32),
                            "action_mask": candidate_mask.copy()})
        return observation
