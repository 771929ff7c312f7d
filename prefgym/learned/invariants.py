"""What a learned policy sees: each candidate's slate measured against the belief.

Each slate member is described by three numbers that depend neither on the feature
dimension d, nor on the order of the features, nor on the order of the slate — all read
from the env's observation:

- the belief's mean of the member's utility advantage ``u_k − mean_j u_j`` over its slate
  (``observation["utilities"][..., 0]``, from ``belief.utilities``);
- the belief's standard deviation of that advantage (``[..., 1]``): how uncertain it is;
- ``‖c‖`` with ``c = φ_k −`` the slate's mean features: how different the member is from
  the rest of its slate.

For a linear belief with β = 1 the first two are ``m·c`` and ``√(cᵀΣc)`` (m, Σ: mean and
covariance of w). With three belief globals (tr Σ, effective sample size / M, budget used)
this lets one network trained at d = 4 act on any pool, and on any number of candidates.
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

#: Numbers per slate member and per belief.
MEMBER_FEATURES = 3
GLOBAL_FEATURES = 3


class Invariants(NamedTuple):
    """Invariant features of a batch of observations.

    Attributes
    ----------
    members : Tensor, shape (B, C, K, MEMBER_FEATURES)
    globals : Tensor, shape (B, GLOBAL_FEATURES)
    mask : Tensor, shape (B, C)
        1.0 for a candidate that may be asked.
    """

    members: torch.Tensor
    globals: torch.Tensor
    mask: torch.Tensor


def candidate_invariants(
    belief: torch.Tensor, candidates: torch.Tensor, utilities: torch.Tensor, mask: torch.Tensor
) -> Invariants:
    """Invariant features of candidates under a belief (see the module docstring).

    Parameters
    ----------
    belief : Tensor, shape (B, d + d(d+1)/2 + 2)
        The env's belief summary: μ, upper triangle of Σ (row-major), ESS / M, used / budget.
    candidates : Tensor, shape (B, C, K, d)
    utilities : Tensor, shape (B, C, K, 2)
        The env's mean and s.d. of each member's utility advantage.
    mask : Tensor, shape (B, C)

    Returns
    -------
    Invariants
    """
    if candidates.ndim != 4:  # was "not enough values to unpack", naming nothing
        raise ValueError(f"candidates: expected shape (B, C, K, d), got {tuple(candidates.shape)}")
    batch, count, size, dim = candidates.shape
    expected = dim + dim * (dim + 1) // 2 + 2
    if belief.shape != (batch, expected):
        raise ValueError(f"belief: expected shape ({batch}, {expected}) for d = {dim}, "
                         f"got {tuple(belief.shape)}")
    if utilities.shape != (batch, count, size, 2):
        raise ValueError(f"utilities: expected shape {(batch, count, size, 2)}, "
                         f"got {tuple(utilities.shape)}")
    if mask.shape != (batch, count):  # one of another shape was taken as it was
        raise ValueError(f"mask: expected shape {(batch, count)}, got {tuple(mask.shape)}")
    rows, cols = torch.triu_indices(dim, dim)
    spread = belief[:, dim:expected - 2][:, rows == cols].sum(dim=1)  # tr Σ
    centred = candidates - candidates.mean(dim=2, keepdim=True)
    distinct = torch.linalg.vector_norm(centred, dim=3, keepdim=True)
    members = torch.cat([utilities, distinct], dim=3)
    globals_ = torch.stack([spread, belief[:, -2], belief[:, -1]], dim=1)
    return Invariants(members, globals_, mask.to(members.dtype))


class CandidateInvariants(BaseFeaturesExtractor):
    """sb3 features extractor (no parameters): observation dict → :class:`Invariants`."""

    def __init__(self, observation_space: gym.spaces.Dict) -> None:
        super().__init__(observation_space, features_dim=MEMBER_FEATURES)

    def forward(self, observations: dict[str, torch.Tensor]) -> Invariants:  # type: ignore[override]
        return candidate_invariants(observations["belief"], observations["candidates"],
                                    observations["utilities"], observations["action_mask"])
