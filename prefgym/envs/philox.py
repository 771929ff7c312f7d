"""The first uniform of many Philox answer streams at once, bit for bit numpy's.

:meth:`prefgym.streams.Streams.answer_generator` gives query t of an episode the stream
``Generator(Philox(key, counter=[0, t, 0, 0]))``, and a simulated person's answer draws one
``random()`` from it. Building one Philox generator costs ~7 µs; the vector env needs E of
them per step, so it computes the same doubles itself: Philox4x64-10 (Salmon et al. 2011,
numpy's ``philox.h``) over whole arrays of keys and counters, with the 64×64→128-bit
products split into 32-bit halves.
"""

from __future__ import annotations

import numpy as np

_MULTIPLIERS = (np.uint64(0xD2E7470EE14C6C93), np.uint64(0xCA5A826395121157))
_KEY_BUMPS = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBB67AE8584CAA73B))
_LOW = np.uint64(0xFFFFFFFF)
_SHIFT = np.uint64(32)


def _high_product(a: np.ndarray, b: np.uint64) -> np.ndarray:
    """The high 64 bits of the 128-bit products ``a · b`` (uint64 arrays)."""
    a_low, a_high = a & _LOW, a >> _SHIFT
    b_low, b_high = b & _LOW, b >> _SHIFT
    cross_1, cross_2 = a_low * b_high, a_high * b_low
    carry = ((a_low * b_low) >> _SHIFT) + (cross_1 & _LOW) + (cross_2 & _LOW)
    return a_high * b_high + (cross_1 >> _SHIFT) + (cross_2 >> _SHIFT) + (carry >> _SHIFT)


def first_uniforms(keys: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``Generator(Philox(key=keys[i], counter=[0, steps[i], 0, 0])).random()`` for every i.

    Parameters
    ----------
    keys : ndarray of uint64, shape (n, 2)
    steps : ndarray of uint64, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
        Doubles in [0, 1).
    """
    key_0, key_1 = keys[:, 0].copy(), keys[:, 1].copy()
    steps = steps.astype(np.uint64)
    # numpy's Philox advances its counter before the first block: [1, t, 0, 0].
    words = [np.ones_like(steps), steps, np.zeros_like(steps), np.zeros_like(steps)]
    with np.errstate(over="ignore"):
        for round_ in range(10):
            if round_:
                key_0 += _KEY_BUMPS[0]
                key_1 += _KEY_BUMPS[1]
            high_0 = _high_product(words[0], _MULTIPLIERS[0])
            high_1 = _high_product(words[2], _MULTIPLIERS[1])
            words = [high_1 ^ words[1] ^ key_0, words[2] * _MULTIPLIERS[1],
                     high_0 ^ words[3] ^ key_1, words[0] * _MULTIPLIERS[0]]
    return (words[0] >> np.uint64(11)) * (1.0 / 9007199254740992.0)
