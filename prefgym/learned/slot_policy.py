"""One shared-parameter policy for every slot of a batch: the scorer with a head per slot.

The agents of a :class:`~prefgym.envs.batch_agents.BatchSlotsEnv` (trained through
:class:`~prefgym.learned.agents_vec_env.AgentsVecEnv`) see the same candidates and differ
only in their slot one-hot ``s``. :class:`SlotPolicy` scores the candidates once with the
permutation-equivariant :class:`~prefgym.learned.scorer.EquivariantScorer`, b logits per
candidate (one head per slot, as for ``MultiDiscrete([C] * b)``), and acts on the head its
slot names: ``logits = Σ_h s_h · logits_h``, shape (B, C). So one network learns b
different picks (a diverse batch, not b copies of the best query); the critic is
:class:`~prefgym.learned.sb3_policy.CandidatePolicy`'s (the reward is joint, so the value
does not depend on the slot).
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import torch
from gymnasium import spaces
from torch import nn

from prefgym.learned.invariants import CandidateInvariants, Invariants
from prefgym.learned.sb3_policy import CandidatePolicy
from prefgym.learned.scorer import EquivariantScorer


def slot_count(observation_space: spaces.Space) -> int:
    """b, the size of an observation space's ``"slot"`` one-hot."""
    slot = (observation_space.spaces.get("slot")
            if isinstance(observation_space, spaces.Dict) else None)
    if not isinstance(slot, spaces.Box) or len(slot.shape) != 1 or slot.shape[0] < 1:
        raise TypeError(f"observation_space: expected a Dict with a 'slot' one-hot Box((b,)) "
                        f"(a BatchSlotsEnv agent's space), got {observation_space}")
    return int(slot.shape[0])


class SlotFeatures(NamedTuple):
    """Invariant features of a batch of agents' observations, and their slots.

    Attributes
    ----------
    invariants : Invariants
        The candidates under the belief (:func:`~prefgym.learned.invariants.candidate_invariants`).
    slot : Tensor, shape (B, b)
        Each observation's slot one-hot.
    """

    invariants: Invariants
    slot: torch.Tensor


class SlotInvariants(CandidateInvariants):
    """sb3 features extractor (no parameters): observation dict → :class:`SlotFeatures`."""

    def __init__(self, observation_space: gym.spaces.Dict) -> None:
        slot_count(observation_space)
        super().__init__(observation_space)

    def forward(self, observations: dict[str, torch.Tensor]) -> SlotFeatures:  # type: ignore[override]
        return SlotFeatures(super().forward(observations), observations["slot"])


class SlotHeads(nn.Module):
    """An :class:`EquivariantScorer` whose actor acts on the head the slot names.

    Has no parameters of its own: the wrapped scorer's are the policy's.

    Parameters
    ----------
    scorer : EquivariantScorer
        With one head per slot.
    """

    def __init__(self, scorer: EquivariantScorer) -> None:
        super().__init__()
        self.scorer = scorer
        self.heads = scorer.heads
        self.latent_dim_vf = scorer.latent_dim_vf

    def select(self, logits: torch.Tensor, slot: torch.Tensor) -> torch.Tensor:
        """The slots' logits ``Σ_h slot_h · logits_h``.

        Parameters
        ----------
        logits : Tensor, shape (B, heads · C)
            Every head's logits, head h's C logits as block h.
        slot : Tensor, shape (B, heads)

        Returns
        -------
        Tensor, shape (B, C)
        """
        blocks = logits.reshape(len(logits), self.heads, -1)
        return torch.einsum("bh,bhc->bc", slot.to(blocks.dtype), blocks)

    def forward(self, features: SlotFeatures) -> tuple[torch.Tensor, torch.Tensor]:
        """``(latent_pi, latent_vf)``: the slots' logits (B, C) and the value embedding."""
        embedding = self.scorer.embed(features.invariants)
        return (self.select(self.scorer.logits(embedding), features.slot),
                self.scorer.value_latent(embedding, features.invariants))

    def forward_actor(self, features: SlotFeatures | Invariants) -> torch.Tensor:
        """The slots' logits (B, C); features without slots (what
        :meth:`CandidatePolicy.candidate_logits` passes): every head's, (B, heads · C)."""
        if isinstance(features, Invariants):
            return self.scorer.forward_actor(features)
        return self.select(self.scorer.forward_actor(features.invariants), features.slot)

    def forward_critic(self, features: SlotFeatures) -> torch.Tensor:
        return self.scorer.forward_critic(features.invariants)


class SlotPolicy(CandidatePolicy):
    """:class:`CandidatePolicy` for the agents of a ``BatchSlotsEnv``: one head per slot.

    Parameters
    ----------
    observation_space : gymnasium.spaces.Dict
        An agent's space: the base env's candidate observation and ``"slot"``, Box((b,)).
    action_space : gymnasium.spaces.Discrete
        ``Discrete(C)``.
    lr_schedule, hidden, **kwargs
        As for :class:`CandidatePolicy`. ``candidate_logits(observation)`` gives every
        slot's logits, shape (b, C).
    """

    one_pick = True
    own_keys = frozenset({"slot"})  # candidate_logits gives every slot's logits

    def make_features_extractor(self) -> SlotInvariants:
        return SlotInvariants(self.observation_space)

    def make_scorer(self) -> SlotHeads:
        self.heads = slot_count(self.observation_space)  # CandidatePolicy's 1, for Discrete(C)
        return SlotHeads(EquivariantScorer(self.hidden, self.heads))
