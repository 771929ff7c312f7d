"""The active-learning loop without an environment: select, ask a simulated person, update."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefgym._validation import as_generator, positive_int
from prefgym.beliefs import Belief
from prefgym.metrics import alignment, mean_cosine
from prefgym.optimizer import QueryOptimizer
from prefgym.queries import Query
from prefgym.trajectories import TrajectorySet
from prefgym.users import SoftmaxUser


@dataclass
class LearningCurve:
    """One run of the loop.

    Attributes
    ----------
    alignment : ndarray, shape (T + 1,)
        Alignment before any query and after each.
    mean_cosine : ndarray, shape (T + 1,)
        Cosine of the mean estimate with w*, likewise.
    seconds : ndarray, shape (T,)
        Wall time to choose each query (selection only, not the update).
    queries, answers : lists of length T
        What was asked and answered (``None`` for a skipped query).
    """

    alignment: np.ndarray
    mean_cosine: np.ndarray
    seconds: np.ndarray
    queries: list[Query] = field(default_factory=list)
    answers: list[Any] = field(default_factory=list)


def simulate(
    pool: TrajectorySet,
    user: SoftmaxUser,
    optimizer: QueryOptimizer,
    belief: Belief,
    num_queries: int,
    rng: Any = None,
) -> LearningCurve:
    """Ask ``num_queries`` queries of ``user``, chosen by ``optimizer``, updating ``belief``.

    With ``batch_size`` b > 1 the optimizer is called every b queries and all b are asked.
    A ``None`` answer (a teacher who skipped) costs a query and changes nothing.
    """
    num_queries = positive_int(num_queries, "num_queries")
    rng = as_generator(rng)
    checks = ((pool, TrajectorySet, "pool"), (user, SoftmaxUser, "user"),
              (optimizer, QueryOptimizer, "optimizer"), (belief, Belief, "belief"))
    for value, kind, name in checks:
        if not isinstance(value, kind):
            raise TypeError(f"{name}: expected a {kind.__name__}, got {type(value).__name__}")
    if not pool.dim == user.dim == belief.dim:
        raise ValueError(f"pool: feature dimension {pool.dim} must match the user's weights "
                         f"({user.dim}) and the belief ({belief.dim})")
    truth = user.weights
    align, cosine = [alignment(belief, truth)], [mean_cosine(belief, truth)]
    seconds: list[float] = []
    queries: list[Query] = []
    answers: list[Any] = []
    while len(queries) < num_queries:
        start = time.perf_counter()
        selection = optimizer.select(belief, pool, rng)
        batch = selection.queries[: num_queries - len(queries)]
        seconds.extend([(time.perf_counter() - start) / len(selection.queries)] * len(batch))
        for query in batch:
            answer = user.respond(query, rng)
            if answer is not None:
                belief.update(query, answer)
            queries.append(query)
            answers.append(answer)
            align.append(alignment(belief, truth))
            cosine.append(mean_cosine(belief, truth))
    return LearningCurve(np.array(align), np.array(cosine), np.array(seconds), queries, answers)
