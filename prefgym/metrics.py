"""How well a belief has learned the person's reward.

- :func:`alignment` — Σ_m π_m cos(w_m, w*), the reference's metric (1 is perfect).
- :func:`mean_cosine` — cosine between the belief's mean estimate and w*.
- :func:`answer_log_likelihood`, :func:`answer_accuracy` — how well the belief predicts
  held-out answers.
- :func:`normalized_regret` — reward lost by the trajectory the estimate would pick.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from prefgym._validation import as_unit_vector
from prefgym.beliefs import (
    Belief,
    UtilityBelief,
    mean_directions,
    predictive_probabilities,
    row_dots,
)
from prefgym.queries import Query
from prefgym.trajectories import TrajectorySet


def _check_belief(belief: Any) -> Belief:
    if not isinstance(belief, Belief):
        raise TypeError("belief: expected a belief over reward weights (ParticleBelief, "
                        "MCMCBelief): alignment compares weight samples with w*")
    return belief


def _check_utility_belief(belief: Any) -> UtilityBelief:
    if not isinstance(belief, UtilityBelief):
        raise TypeError("belief: expected a prefgym belief (utilities, weights, update, ...)")
    return belief


def alignments(samples: np.ndarray, weights: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """:func:`alignment` of each of E beliefs with its unit ``truths`` (E, d):
    Σ π_m cos(w_m, w*), shape (E,)."""
    cosines = np.matmul(samples, truths[..., None])  # (E, M, 1)
    return np.matmul(weights[:, None, :], cosines)[:, 0, 0]


def mean_cosines(samples: np.ndarray, weights: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """:func:`mean_cosine` of each of E beliefs (samples (E, M, d), weights (E, M)), shape (E,)."""
    return row_dots(mean_directions(samples, weights), truths)


def alignment(belief: Belief, true_weights: Any) -> float:
    """Weighted mean cosine similarity of the samples with ``true_weights`` (d,)."""
    belief = _check_belief(belief)
    truth = as_unit_vector(true_weights, "true_weights", belief.dim)
    return float(alignments(belief.samples[None], belief.weights[None], truth[None])[0])


def mean_cosine(belief: Belief, true_weights: Any) -> float:
    """Cosine similarity of the belief's mean direction with ``true_weights`` (d,)."""
    belief = _check_belief(belief)
    truth = as_unit_vector(true_weights, "true_weights", belief.dim)
    return float(mean_cosines(belief.samples[None], belief.weights[None], truth[None])[0])


def _check_answers(queries: Sequence[Query], answers: Sequence[Any]) -> None:
    if len(queries) != len(answers):
        raise ValueError(f"answers: expected one answer per query ({len(queries)}), "
                         f"got {len(answers)}")
    if len(queries) == 0:
        raise ValueError("queries: expected at least one held-out query")


def answer_log_likelihood(
    belief: Belief, queries: Sequence[Query], answers: Sequence[Any]
) -> float:
    """Mean log predictive probability (nats) of held-out ``answers`` to ``queries``."""
    belief = _check_utility_belief(belief)
    _check_answers(queries, answers)
    total = 0.0
    for query, answer in zip(queries, answers, strict=True):
        response = query.query_type.response_index(answer)
        total += float(np.log(predictive_probabilities(belief, query)[response]))
    return total / len(queries)


def answer_accuracy(belief: Belief, queries: Sequence[Query], answers: Sequence[Any]) -> float:
    """Fraction of held-out ``answers`` that equal the belief's most probable answer."""
    belief = _check_utility_belief(belief)
    _check_answers(queries, answers)
    hits = [
        int(np.argmax(predictive_probabilities(belief, q))) == q.query_type.response_index(a)
        for q, a in zip(queries, answers, strict=True)
    ]
    return float(np.mean(hits))


def normalized_regret(estimate: Any, true_weights: Any, pool: TrajectorySet) -> float:
    """Reward lost by the pool trajectory that ``estimate`` ranks best, in [0, 1].

    ``(max_j R*(ξ_j) − R*(ξ_est)) / (max_j R*(ξ_j) − min_j R*(ξ_j))`` with ``R* = w*·φ``;
    0 when every trajectory has the same true reward.
    """
    if not isinstance(pool, TrajectorySet):
        raise TypeError("pool: expected a TrajectorySet")
    estimate = as_unit_vector(estimate, "estimate", pool.dim)
    truth = as_unit_vector(true_weights, "true_weights", pool.dim)
    rewards = pool.features @ truth
    spread = rewards.max() - rewards.min()
    if spread == 0:
        return 0.0
    return float((rewards.max() - rewards[np.argmax(pool.features @ estimate)]) / spread)
