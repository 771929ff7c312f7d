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
    batch, count, size, dim = candidates.shape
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
    # Σ = R Rᵀ with R = V √Λ, so cᵀΣc = ‖Rᵀc‖². One matmul centres each slate and projects
    # its members onto [m | R | I]: columns m·c, Rᵀc and c itself (written this way it is
    # several times faster than separate reductions over the short slate axis).
    eigenvalues, eigenvectors = torch.linalg.eigh(covariance)
    root = eigenvectors * torch.sqrt(torch.clamp(eigenvalues, min=0.0))[:, None, :]
    identity = torch.eye(dim, dtype=belief.dtype, device=belief.device).expand(batch, -1, -1)
    basis = torch.cat([mean[:, :, None], root, identity], dim=2)  # (B, d, 1 + 2d)
    centring = torch.eye(size, dtype=belief.dtype, device=belief.device) - 1.0 / size
    weights = torch.einsum("kl,bej->blekj", centring, basis).reshape(
        batch, size * dim, size * (1 + 2 * dim))
    projected = (candidates.reshape(batch, count, size * dim) @ weights).reshape(
        batch, count, size, 1 + 2 * dim)
    selector = torch.zeros(2 * dim, 2, dtype=belief.dtype, device=belief.device)
    selector[:dim, 0] = selector[dim:, 1] = 1.0
    squares = projected[..., 1:].square() @ selector  # (B, C, K, 2): cᵀΣc, ‖c‖²
    members = torch.cat([projected[..., :1], torch.sqrt(torch.clamp(squares, min=0.0))], dim=3)
    globals_ = torch.stack([spread, belief[:, -2], belief[:, -1]], dim=1)
    return Invariants(members, globals_, mask.to(members.dtype))


class CandidateInvariants(BaseFeaturesExtractor):
    """sb3 features extractor (no parameters): observation dict → :class:`Invariants`."""

    def __init__(self, observation_space: gym.spaces.Dict) -> None:
        super().__init__(observation_space, features_dim=MEMBER_FEATURES)

    def forward(self, observations: dict[str, torch.Tensor]) -> Invariants:  # type: ignore[override]
        return candidate_invariants(observations["belief"], observations["candidates"],
                                    observations["action_mask"])
