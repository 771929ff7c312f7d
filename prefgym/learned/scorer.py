"""A permutation-equivariant scorer: one shared network per candidate, one logit each.

Each slate member's invariant features go through a shared member layer and are averaged
over the slate (so the slate's order does not matter — a Deep Sets encoder); the result,
with the belief globals, goes through a shared candidate network that gives one logit per
candidate and per batch slot. Permuting the candidates permutes the logits, and the number
of candidates C is free. The critic pools the candidate embeddings (masked mean and max)
with the belief globals.
"""

from __future__ import annotations

import torch
from torch import nn

from prefgym._validation import positive_int
from prefgym.learned.invariants import GLOBAL_FEATURES, MEMBER_FEATURES, Invariants


def masked_pool(embedding: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The critic's pooling of candidate embeddings (B, C, h) over the legal ones (mask
    (B, C), 1 = legal): their mean and their max side by side, (B, 2h); zeros for a batch
    row with none legal."""
    mask = mask[:, :, None]
    mean = (embedding * mask).sum(dim=1) / mask.sum(dim=1).clamp(min=1.0)
    top = embedding.masked_fill(mask == 0, float("-inf")).amax(dim=1)
    top = torch.where(torch.isfinite(top), top, torch.zeros_like(top))
    return torch.cat([mean, top], dim=1)


class EquivariantScorer(nn.Module):
    """Candidate logits and a value embedding from :class:`Invariants`.

    Plays the role of sb3's ``mlp_extractor``: ``forward`` returns ``(latent_pi, latent_vf)``
    where ``latent_pi`` already holds the action logits.

    Parameters
    ----------
    hidden : int
        Width of every hidden layer.
    heads : int
        Logits per candidate: 1 for ``Discrete(C)``, b for ``MultiDiscrete([C] * b)``.
    """

    def __init__(self, hidden: int = 16, heads: int = 1) -> None:
        super().__init__()
        hidden = positive_int(hidden, "hidden")  # True was a torch "tuple of ints" error
        self.heads = heads = positive_int(heads, "heads")
        self.latent_dim_vf = hidden
        # Small on purpose: scoring all 499,500 pairs of a 1000 pool must stay cheap.
        self.member_net = nn.Sequential(nn.Linear(MEMBER_FEATURES, hidden), nn.ReLU())
        self.candidate_net = nn.Sequential(nn.Linear(hidden + GLOBAL_FEATURES, hidden), nn.ReLU())
        self.logit_layer = nn.Linear(hidden, heads)
        self.value_net = nn.Sequential(
            nn.Linear(2 * hidden + GLOBAL_FEATURES, hidden), nn.ReLU(),
        )
        nn.init.orthogonal_(self.logit_layer.weight, gain=0.01)  # near-uniform start
        nn.init.zeros_(self.logit_layer.bias)

    def embed(self, features: Invariants) -> torch.Tensor:
        """Candidate embeddings, shape (B, C, hidden)."""
        encoded = self.member_net(features.members).unbind(dim=2)  # K tensors (B, C, hidden)
        members = sum(encoded[1:], encoded[0]) / len(encoded)  # faster than .mean over K
        context = features.globals[:, None, :].expand(-1, members.shape[1], -1)
        return self.candidate_net(torch.cat([members, context], dim=2))

    def logits(self, embedding: torch.Tensor) -> torch.Tensor:
        """Action logits, shape (B, heads · C): head h's C logits are block h."""
        return self.logit_layer(embedding).transpose(1, 2).flatten(1)

    def value_latent(self, embedding: torch.Tensor, features: Invariants) -> torch.Tensor:
        """Pooled critic embedding, shape (B, hidden)."""
        return self.value_net(torch.cat([masked_pool(embedding, features.mask),
                                         features.globals], dim=1))

    def forward(self, features: Invariants) -> tuple[torch.Tensor, torch.Tensor]:
        embedding = self.embed(features)
        return self.logits(embedding), self.value_latent(embedding, features)

    def forward_actor(self, features: Invariants) -> torch.Tensor:
        return self.logits(self.embed(features))

    def forward_critic(self, features: Invariants) -> torch.Tensor:
        return self.value_latent(self.embed(features), features)
