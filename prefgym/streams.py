"""Separate random streams, so that every policy compared meets the same person and noise.

One episode seed is split (``numpy.random.SeedSequence.spawn``) into independent streams:
the person (w*, demonstrations), their answers, the belief's moves, the env's candidate
draws, a synthetic pool and the held-out questions with their answers. Answers come from a
fresh child stream per query (:meth:`Streams.answer_generator`), so query t's answer noise
is the same whichever queries came before: two policies whose t-th queries coincide get the
same t-th answer (common random numbers). A policy draws from :func:`policy_generator`,
seeded from the episode's seed but independent of all of these.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefgym._validation import reset_seed

_POLICY_ENTROPY = 0x706F6C696379  # "policy": keeps policy streams apart from the env's


@dataclass
class Streams:
    """The random streams of one episode.

    Attributes
    ----------
    person, belief, candidates, pool, heldout : numpy.random.Generator
    answer_key : ndarray of 2 uint64
        Key of the answer streams: query t's stream is Philox(key, counter block t), so the
        streams of different queries never overlap (each has 2^64 blocks of its own).
    """

    person: np.random.Generator
    belief: np.random.Generator
    candidates: np.random.Generator
    pool: np.random.Generator
    heldout: np.random.Generator
    answer_key: np.ndarray
    _asked: int = field(default=0, repr=False)

    @classmethod
    def spawn(cls, seed: Any) -> Streams:
        """Streams from a ``SeedSequence`` (its next children), an int seed ≥ 0 or None, else
        an error naming ``seed`` (True was seed 1 and [] seed None, silently; -1 and 1.5 were
        numpy's "expected non-negative integer" and "SeedSequence expects int")."""
        sequence = seed if isinstance(seed, np.random.SeedSequence) else (
            np.random.SeedSequence(reset_seed(seed)))
        # A child's stream depends only on its place: a stream added at the end leaves
        # every earlier one (and so every episode) as it was.
        person, belief, candidates, pool, answers, heldout = sequence.spawn(6)
        return cls(*(np.random.default_rng(s)
                     for s in (person, belief, candidates, pool, heldout)),
                   answers.generate_state(2, np.uint64))

    def answer_generator(self) -> np.random.Generator:
        """The stream for the next query's answer (query t gets stream t)."""
        counter = np.array([0, self._asked, 0, 0], dtype=np.uint64)
        self._asked += 1
        return np.random.Generator(np.random.Philox(key=self.answer_key, counter=counter))


def policy_generator(seed: int | None) -> np.random.Generator:
    """A policy's generator for the episode reset with ``seed`` (None: fresh entropy), or
    an error naming ``seed`` (``int()`` made True seed 1 and 1.5 seed 1, and 'x' was
    "invalid literal for int()")."""
    seed = reset_seed(seed)
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng([seed, _POLICY_ENTROPY])
