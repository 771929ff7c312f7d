"""What a learned policy sees: each candidate's slate measured against the belief.

The env observes the belief by its mean direction μ and covariance Σ, and each candidate by
the raw features of its K trajectories. A linear reward w·φ only ever meets a slate through
projections, so each slate member is described by three numbers that do not depend on the
feature dimension d, on the order of the features, or on the order of the slate:

- ``m·c``: the member's expected utility advantage, with c = φ_k − mean of the slate and
  m = μ·√(1 − tr Σ) the belief's (unnormalised) mean of w;
- ``√(cᵀΣc)``: how uncertain that advantage is under the belief;
- ``‖c‖``: how different the member is from the rest of its slate.

Together with three belief globals (tr Σ, effective sample size / M, budget used) this lets
one network trained at d = 4 act on any pool, and on any number of candidates.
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
    belief: torch.Tensor, candidates: torch.Tensor, mask: torch.Tensor
) -> Invariants:
    """Invariant features of candidates under a belief (see the module docstring).

    Parameters
    ----------
    belief : Tensor, shape (B, d + d(d+1)/2 + 2)
        The env's belief summary: μ, upper triangle of Σ (row-major), ESS / M, used / budget.
    candidates : Tensor, shape (B, C, K, d)
    mask : Tensor, shape (B, C)

    Returns
    -------
    Invariants
    """
    batch, _, _, dim = candidates.shape
    expected = dim + dim * (dim + 1) // 2 + 2
    if belief.shape != (batch, expected):
        raise ValueError(f"belief: expected shape ({batch}, {expected}) for d = {dim}, "
                         f"got {tuple(belief.shape)}")
    rows, cols = torch.triu_indices(dim, dim)
    covariance = belief.new_zeros(batch, dim, dim)
    upper = belief[:, dim:expected - 2]
    covariance[:, rows, cols] = upper
    covariance[:, cols, rows] = upper
    spread = torch.diagonal(covariance, dim1=1, dim2=2).sum(dim=1)
    mean = belief[:, :dim] * torch.sqrt(torch.clamp(1.0 - spread, min=0.0))[:, None]
    centred = candidates - candidates.mean(dim=2, keepdim=True)
    advantage = torch.einsum("bckd,bd->bck", centred, mean)
    variance = (torch.einsum("bckd,bde->bcke", centred, covariance) * centred).sum(dim=3)
    members = torch.stack([advantage, torch.sqrt(torch.clamp(variance, min=0.0)),
                           torch.linalg.vector_norm(centred, dim=3)], dim=3)
    globals_ = torch.stack([spread, belief[:, -2], belief[:, -1]], dim=1)
    return Invariants(members, globals_, mask.to(members.dtype))


class CandidateInvariants(BaseFeaturesExtractor):
    """sb3 features extractor (no parameters): observation dict → :class:`Invariants`."""

    def __init__(self, observation_space: gym.spaces.Dict) -> None:
        super().__init__(observation_space, features_dim=MEMBER_FEATURES)

    def forward(self, observations: dict[str, torch.Tensor]) -> Invariants:  # type: ignore[override]
        return candidate_invariants(observations["belief"], observations["candidates"],
                                    observations["action_mask"])
