"""A learned policy that chooses the kind of question and the question, under a time budget.

For :class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`. Every slate member of every
kind is described by the same three invariant numbers as in the single-kind policy
(:func:`~prefgym.learned.invariants.candidate_invariants`: mean and s.d. of its utility
advantage under the belief, its distance from the slate's mean), encoded by one shared
member layer and averaged over its slate (pairs and triples alike); a demonstration request,
which shows no slate, has a learned embedding instead. Each action's embedding is joined by
what sets the kinds apart — the kind (one-hot of five), the expected bits, the cost as a
fraction of the time budget, and the bits per second relative to the cheapest kind's
(``bits × min cost / cost``) — and the belief globals (tr Σ, ESS / M, the time used), and a
shared candidate network gives one logit per action. No layer mixes actions, so permuting
the candidates of a kind permutes their logits; any d and any C per kind.
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from prefgym._validation import positive_int
from prefgym.learned.invariants import GLOBAL_FEATURES, MEMBER_FEATURES, candidate_invariants
from prefgym.learned.sb3_policy import CandidatePolicy
from prefgym.learned.scorer import masked_pool
from prefgym.query_kinds import QUERY_KINDS

#: Numbers per action beside its members: kind one-hot, bits, cost, relative bits per second.
ACTION_FEATURES = len(QUERY_KINDS) + 3


def slate_kinds(observation_space: spaces.Space) -> list[str]:
    """The slate kinds whose candidates a QueryKindsEnv observation space holds, in
    :data:`~prefgym.query_kinds.QUERY_KINDS` order (the order of their actions)."""
    names = list(getattr(observation_space, "spaces", {}))
    kinds = [name for name in QUERY_KINDS if f"{name}_candidates" in names]
    if not kinds or "bits" not in names:
        raise TypeError(f"observation_space: expected a QueryKindsEnv observation space with "
                        f"at least one slate kind, got {observation_space}")
    return kinds


class KindFeatures(NamedTuple):
    """Invariant features of a batch of QueryKindsEnv observations.

    Attributes
    ----------
    members : list of Tensor
        Per slate kind, shape (B, C_k, K_k, MEMBER_FEATURES).
    globals : Tensor, shape (B, GLOBAL_FEATURES)
    actions : Tensor, shape (B, A, ACTION_FEATURES)
    mask : Tensor, shape (B, A)
    demonstrations : int
        Actions after the slate kinds' (0, or 1 for the demonstration request).
    """

    members: list[torch.Tensor]
    globals: torch.Tensor
    actions: torch.Tensor
    mask: torch.Tensor
    demonstrations: int


def kind_features(observations: dict[str, torch.Tensor], kinds: list[str]) -> KindFeatures:
    """:class:`KindFeatures` of a batch of observations (dict of (B, ...) tensors)."""
    mask = observations["action_mask"].float()
    members, start, globals_ = [], 0, None
    for name in kinds:
        candidates = observations[f"{name}_candidates"]
        count = candidates.shape[1]
        invariants = candidate_invariants(observations["belief"], candidates,
                                          observations[f"{name}_utilities"],
                                          mask[:, start:start + count])
        members.append(invariants.members)
        globals_ = invariants.globals
        start += count
    bits, costs = observations["bits"], observations["costs"]
    cheapest = costs.amin(dim=1, keepdim=True).clamp(min=1e-6)
    per_second = bits * cheapest / costs.clamp(min=1e-6)
    actions = torch.cat([observations["kinds"], bits[..., None], costs[..., None],
                         per_second[..., None]], dim=2)
    return KindFeatures(members, globals_, actions, mask, mask.shape[1] - start)


class KindInvariants(BaseFeaturesExtractor):
    """sb3 features extractor (no parameters): observation dict → :class:`KindFeatures`."""

    def __init__(self, observation_space: gym.spaces.Dict) -> None:
        self.kinds = slate_kinds(observation_space)
        super().__init__(observation_space, features_dim=MEMBER_FEATURES)

    def forward(self, observations: dict[str, torch.Tensor]) -> KindFeatures:  # type: ignore[override]
        return kind_features(observations, self.kinds)


class KindScorer(nn.Module):
    """One logit per action and a value embedding from :class:`KindFeatures` (sb3's
    ``mlp_extractor``: ``forward`` returns ``(logits, latent_vf)``).

    Parameters
    ----------
    hidden : int
        Width of every hidden layer.
    """

    def __init__(self, hidden: int = 16) -> None:
        super().__init__()
        self.latent_dim_vf = hidden = positive_int(hidden, "hidden")
        self.member_net = nn.Sequential(nn.Linear(MEMBER_FEATURES, hidden), nn.ReLU())
        self.demonstration = nn.Parameter(torch.zeros(hidden))
        self.candidate_net = nn.Sequential(
            nn.Linear(hidden + GLOBAL_FEATURES + ACTION_FEATURES, hidden), nn.ReLU())
        self.logit_layer = nn.Linear(hidden, 1)
        self.value_net = nn.Sequential(nn.Linear(2 * hidden + GLOBAL_FEATURES, hidden),
                                       nn.ReLU())
        nn.init.orthogonal_(self.logit_layer.weight, gain=0.01)  # near-uniform start
        nn.init.zeros_(self.logit_layer.bias)

    def embed(self, features: KindFeatures) -> torch.Tensor:
        """Action embeddings, shape (B, A, hidden)."""
        slates = [self.member_net(members).mean(dim=2) for members in features.members]
        batch = len(features.globals)
        demos = self.demonstration.expand(batch, features.demonstrations, -1)
        slates = torch.cat([*slates, demos], dim=1)
        context = features.globals[:, None, :].expand(-1, slates.shape[1], -1)
        return self.candidate_net(torch.cat([slates, context, features.actions], dim=2))

    def value_latent(self, embedding: torch.Tensor, features: KindFeatures) -> torch.Tensor:
        """Pooled critic embedding (:func:`masked_pool`), shape (B, hidden)."""
        return self.value_net(torch.cat([masked_pool(embedding, features.mask),
                                         features.globals], dim=1))

    def forward(self, features: KindFeatures) -> tuple[torch.Tensor, torch.Tensor]:
        embedding = self.embed(features)
        return self.logit_layer(embedding)[..., 0], self.value_latent(embedding, features)

    def forward_actor(self, features: KindFeatures) -> torch.Tensor:
        return self.logit_layer(self.embed(features))[..., 0]

    def forward_critic(self, features: KindFeatures) -> torch.Tensor:
        return self.value_latent(self.embed(features), features)


class KindPolicy(CandidatePolicy):
    """:class:`CandidatePolicy` for :class:`~prefgym.envs.query_kinds_env.QueryKindsEnv`:
    one logit per action (a candidate of some kind, or the demonstration request).

    Parameters
    ----------
    observation_space : gymnasium.spaces.Dict
        A QueryKindsEnv observation space.
    action_space : gymnasium.spaces.Discrete
        ``Discrete(A)``.
    lr_schedule, hidden, **kwargs
        As for :class:`CandidatePolicy`.
    """

    one_pick = True

    def make_features_extractor(self) -> KindInvariants:
        return KindInvariants(self.observation_space)

    def make_scorer(self) -> KindScorer:
        return KindScorer(self.hidden)

    def candidate_logits(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """Unmasked logits for one observation (any d and C per kind), shape (1, A)."""
        tensors = {name: torch.as_tensor(np.ascontiguousarray(np.asarray(value)[None]),
                                         dtype=torch.float32)
                   for name, value in observation.items()}
        with torch.no_grad():
            features = kind_features(tensors, self.features_extractor.kinds)
            return self.mlp_extractor.forward_actor(features).numpy()
