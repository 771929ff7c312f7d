"""What the query-selection env shows a policy: the belief and the candidate queries.

- ``belief``: a fixed-size summary — mean direction (d), upper triangle of the covariance,
  effective sample size / M, queries used / budget — clipped to [−1, 1].
- With a candidate list: ``candidates`` (C, K, d) features, ``action_mask`` (C,), and
  ``utilities`` (C, K, 2): for each slate member, the belief's mean and standard deviation
  of its utility advantage ``u_k − mean_j u_j`` over the rest of its slate. These come from
  ``belief.utilities`` alone, so they mean the same for any kind of belief.
Masked or padded candidates are all zeros.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from prefgym.beliefs import Belief, UtilityBelief
from prefgym.trajectories import TrajectorySet

_CHUNK_ELEMENTS = 1 << 17


def member_statistics(belief: UtilityBelief, pool: TrajectorySet, slates: np.ndarray) -> np.ndarray:
    """Mean and standard deviation over the belief of each member's utility advantage.

    Parameters
    ----------
    belief : UtilityBelief
        Any belief: only its utilities and weights are used.
    pool : TrajectorySet
    slates : ndarray, shape (C, K)

    Returns
    -------
    ndarray, shape (C, K, 2)
        ``[..., 0]``: ``E_π[u_k − s]``, ``[..., 1]``: ``sd_π[u_k − s]`` with s the slate's
        mean utility.
    """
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
        out[..., 1] = np.sqrt(np.maximum(second - out[..., 0] ** 2, 0.0))
        return out
    chunk = max(1, _CHUNK_ELEMENTS // (size * belief.num_samples))
    for start in range(0, count, chunk):
        span = slice(start, start + chunk)
        block = belief.utilities(pool.features[slates[span]])  # (c, K, M)
        if size == 2:  # the members' advantages are ±(u_0 − u_1)/2
            half = 0.5 * (block[:, 0] - block[:, 1])
            mean = half @ weights
            spread = np.sqrt(np.maximum(np.square(half) @ weights - mean**2, 0.0))
            out[span, 0, 0], out[span, 1, 0] = mean, -mean
            out[span, :, 1] = spread[:, None]
            continue
        advantage = block - block.sum(axis=1, keepdims=True) * (1.0 / size)
        mean = advantage @ weights
        out[span, :, 0] = mean
        out[span, :, 1] = np.sqrt(np.maximum(np.square(advantage) @ weights - mean**2, 0.0))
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

    def encode(self, belief: Belief, pool: TrajectorySet, used: int,
               candidate_slates: np.ndarray | None = None,
               candidate_mask: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The observation; the candidate parts only with a candidate list."""
        summary = np.concatenate([
            belief.mean,
            belief.covariance[self._triu],
            [belief.effective_sample_size / belief.num_samples, used / self.budget],
        ])
        observation = {"belief": np.clip(summary, -1.0, 1.0).astype(np.float32)}
        if self.num_candidates is None:
            return observation
        hidden = candidate_mask == 0
        features = pool.features[candidate_slates]
        features[hidden] = 0.0
        statistics = member_statistics(belief, pool, candidate_slates)
        statistics[hidden] = 0.0
        observation.update({"candidates": features.astype(np.float32),
                            "utilities": statistics.astype(np.float32),
                            "action_mask": candidate_mask.copy()})
        return observation
