"""The scorer wired into sb3-contrib's ``MaskableActorCriticPolicy``.

sb3 computes ``features_extractor → mlp_extractor → (action_net, value_net)``. Here the
features extractor is :class:`CandidateInvariants`, the ``mlp_extractor`` is
:class:`EquivariantScorer` whose actor output already is one logit per candidate, so the
``action_net`` is the identity: no dense layer ever mixes candidates. Masking, sampling,
log-probabilities and entropy stay sb3's own (``MaskableCategorical`` /
``MaskableMultiCategorical``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from prefgym.learned.invariants import CandidateInvariants, candidate_invariants
from prefgym.learned.scorer import EquivariantScorer


def heads_for(action_space: spaces.Space) -> int:
    """Logits per candidate for an env action space: 1 for Discrete(C), b for [C] * b."""
    if isinstance(action_space, spaces.Discrete):
        return 1
    if isinstance(action_space, spaces.MultiDiscrete) and len(set(action_space.nvec)) == 1:
        return len(action_space.nvec)
    raise TypeError(f"action_space: expected Discrete(C) or MultiDiscrete([C] * b), "
                    f"got {action_space}")


_CHUNK = 8192  # candidates scored at once outside training (bounds memory, stays in cache)
_FIXED = ("net_arch", "ortho_init", "features_extractor_class", "activation_fn")


class CandidatePolicy(MaskableActorCriticPolicy):
    """``MaskableActorCriticPolicy`` with a permutation-equivariant candidate scorer.

    Parameters
    ----------
    observation_space, action_space, lr_schedule
        As for sb3 policies; the spaces are a :class:`QuerySelectionEnv`'s.
    hidden : int
        Width of the scorer's layers.
    **kwargs
        Other ``MaskableActorCriticPolicy`` options (``optimizer_kwargs``, ...);
        ``net_arch``, ``ortho_init``, ``activation_fn`` and ``features_extractor_class``
        are fixed here.
    """

    one_pick = False
    """Whether the policy takes only ``Discrete`` action spaces (its subclasses for one
    agent's pick and for several kinds of question do)."""
    own_keys: frozenset[str] = frozenset()
    """Observation keys the policy fills in itself when it acts in a plain env (none here;
    the slot policy's ``"slot"``)."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        hidden: int = 16,
        **kwargs: Any,
    ) -> None:
        if self.one_pick and not isinstance(action_space, spaces.Discrete):
            raise TypeError(f"action_space: a {type(self).__name__} picks one action per "
                            f"step; expected Discrete, got {action_space}")
        self.hidden = hidden
        self.heads = heads_for(action_space)
        super().__init__(observation_space, action_space, lr_schedule, net_arch=[],
                         activation_fn=nn.ReLU, ortho_init=False,
                         features_extractor_class=CandidateInvariants, **kwargs)

    def make_scorer(self) -> nn.Module:
        """The network that plays sb3's ``mlp_extractor``: ``forward(features)`` gives
        ``(action logits, value embedding)`` (subclasses score other observations)."""
        return EquivariantScorer(self.hidden, self.heads)

    def _build(self, lr_schedule: Schedule) -> None:
        self.mlp_extractor = self.make_scorer()
        self.action_net = nn.Identity()  # the scorer's logits are the action logits
        self.value_net = nn.Linear(self.mlp_extractor.latent_dim_vf, 1)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1),
                                              **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in _FIXED:
            data.pop(key)
        data["hidden"] = self.hidden
        return data

    def candidate_logits(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """Unmasked logits for one observation of any C and d, shape (heads, C).

        Unlike ``predict`` this does not check the observation against the training
        spaces: the scorer is defined for every number of candidates and features. Large
        candidate lists are scored in chunks (the logits do not depend on the chunking).
        """
        def tensor(value: np.ndarray) -> torch.Tensor:  # a flipped view has negative strides
            return torch.as_tensor(np.ascontiguousarray(value), dtype=torch.float32)

        belief = tensor(observation["belief"][None])
        candidates = tensor(observation["candidates"])
        utilities = tensor(observation["utilities"])
        mask = tensor(observation["action_mask"])
        chunks = []
        with torch.no_grad():
            for start in range(0, len(candidates), _CHUNK):
                span = slice(start, start + _CHUNK)
                features = candidate_invariants(belief, candidates[None, span],
                                                utilities[None, span], mask[None, span])
                chunks.append(self.mlp_extractor.forward_actor(features).reshape(self.heads, -1))
        return torch.cat(chunks, dim=1).numpy()
