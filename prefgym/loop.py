"""The loop core — ask, update, measure — and :func:`simulate`, the loop without an env.

:class:`LearningLoop` holds the pool, the person, the belief, the query type and the answer
streams; :meth:`LearningLoop.ask` puts slates to the person, updates the belief with every
answer and measures what was learned. The Gymnasium env, :func:`simulate`,
:func:`prefgym.evaluate` (through the env) and human sessions all ask through it.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefgym._validation import as_generator, as_unit_vector, boolean, is_integer, positive_int
from prefgym.acquisition import mutual_information
from prefgym.beliefs import Belief, UtilityBelief, sample_log_likelihoods
from prefgym.candidates import random_subsets, slate_keys
from prefgym.metrics import (
    TrueRankings,
    alignments,
    mean_cosines,
    pool_mean_utilities,
    predicted_hits,
)
from prefgym.optimizer import QueryOptimizer
from prefgym.queries import Query, QueryType
from prefgym.query_kinds import demonstration_information
from prefgym.streams import Streams
from prefgym.trajectories import TrajectorySet
from prefgym.users import SoftmaxUser, User

WEIGHT_MEASURES = ("alignment", "mean_cosine")
"""Measures against the person's true weights: for a known w* and a linear belief."""
RANKING_MEASURES = ("kendall_tau", "regret")
"""Measures against the person's true reward of the pool: for a known reward(features)."""
MEASURES = WEIGHT_MEASURES + RANKING_MEASURES
"""What the loop measures after every query (:attr:`LearningLoop.measures`: those that
apply; the others are NaN). The env's ``info`` has each that applies now, and a list of it
(``alignments``, …) with its value after every place of the step; one that does not apply
is left out (NaN would make two equal infos unequal)."""

HELDOUT_QUERIES = 100
"""Held-out questions per episode (:class:`HeldOut`)."""


@dataclass(frozen=True)
class HeldOut:
    """Questions kept apart from the episode, with the person's answers: what held-out
    answer accuracy is measured on.

    Attributes
    ----------
    query_type : QueryType
    features : ndarray, shape (H, K, d)
        The slates' features.
    responses : ndarray of int, shape (H,)
        The person's answers, as response indices.
    """

    query_type: QueryType
    features: np.ndarray
    responses: np.ndarray

    @classmethod
    def draw(cls, pool: TrajectorySet, user: User, query_type: QueryType,
             rng: np.random.Generator, count: int = HELDOUT_QUERIES) -> HeldOut:
        """``count`` uniform random slates of ``pool`` (distinct members), each answered once
        by ``user``, everything drawn from ``rng``; skipped ones (None) are left out. A
        softmax person answers all of them in one array computation, with the uniforms
        ``respond`` would draw one by one. Any other person answers as a copy of itself, so
        that these questions leave it as it was (a tiring teacher is not tired by them)."""
        count = positive_int(count, "count")  # -1 and True were taken
        slates = random_subsets(len(pool), query_type.size, count, rng)
        features = pool.features[slates]
        if type(user).respond is SoftmaxUser.respond:  # the plain softmax model: all at once
            return cls(query_type, features, user.draw_responses(query_type, features, rng))
        answerer = copy.copy(user)
        answers = [answerer.respond(Query.from_pool(query_type, slate, pool), rng)
                   for slate in slates]
        kept = [i for i, answer in enumerate(answers) if answer is not None]
        return cls(query_type, features[kept],
                   np.array([query_type.response_index(answers[i]) for i in kept], dtype=int))

    def accuracy(self, belief: Any) -> float:
        """The fraction of the answers the belief predicts (its most probable answer); NaN
        when every question was skipped."""
        if not len(self.responses):
            return float("nan")
        return float(np.mean(predicted_hits(belief, self.query_type, self.features,
                                            self.responses)))


@dataclass(frozen=True)
class Asked:
    """One query put to the person, and what it did.

    Attributes
    ----------
    slate : tuple of int
        Pool indices, in the order shown.
    answer : Any
        The person's answer (None: skipped, the belief was not updated).
    expected_bits : float
        Mutual information between the answer and the reward under the belief before it
        (0 for a skipped query: a skip teaches the belief nothing).
    alignment, mean_cosine : float
        After the update (NaN when the person's true weights are unknown or the belief is
        not over linear weights).
    kendall_tau, regret : float
        After the update: Kendall's τ between the belief's mean utility and the person's
        true reward over the pool, and the normalised regret of the trajectory the belief
        ranks best (NaN when the person's reward is unknown).
    """

    slate: tuple[int, ...]
    answer: Any
    expected_bits: float
    alignment: float
    mean_cosine: float
    kendall_tau: float
    regret: float


def _true_rewards(reward: Any, pool: TrajectorySet) -> np.ndarray:
    """``reward(pool.features)`` as N finite floats, or an error naming ``user``."""
    values = reward(pool.features)
    try:
        rewards = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"user: its reward(features) gave no numbers ({error})") from None
    if rewards.shape != (len(pool),) or not np.all(np.isfinite(rewards)):
        raise ValueError(f"user: reward(features) of the pool's {len(pool)} trajectories must "
                         f"be {len(pool)} finite numbers, got shape {rewards.shape}"
                         + ("" if rewards.shape != (len(pool),) else " with NaN or inf"))
    return rewards


class LearningLoop:
    """The loop core: asks a person slates of a pool, updates a belief, measures.

    Parameters
    ----------
    pool : TrajectorySet
    user : User
        Anything with ``respond(query, rng)``; true ``weights``, when it has them, are used
        to measure alignment, and its true ``reward(features)``, when it has one, to
        measure τ and regret.
    belief : UtilityBelief
        Any belief (see :class:`prefgym.beliefs.UtilityBelief`).
    query_type : QueryType
    streams : Streams
        Answer noise: query t draws from its own child stream.
    ranking : bool
        Measure τ and regret against the user's true ``reward`` after every answer (False:
        not measured, as for a user without one — a little faster).
    """

    def __init__(self, pool: TrajectorySet, user: User, belief: UtilityBelief,
                 query_type: QueryType, streams: Streams, *, ranking: bool = True) -> None:
        if not callable(getattr(user, "respond", None)):
            raise TypeError("user: expected an object with respond(query, rng), e.g. a "
                            "SoftmaxUser or a HumanUser")
        for value, name, kind in ((pool, "pool", TrajectorySet), (belief, "belief", UtilityBelief),
                                  (query_type, "query_type", QueryType),
                                  (streams, "streams", Streams)):
            if not isinstance(value, kind):
                raise TypeError(f"{name}: expected a {kind.__name__}, got {type(value).__name__}")
        if belief.dim != pool.dim:
            raise ValueError(f"belief: it has d = {belief.dim}, the pool's features d = "
                             f"{pool.dim}")
        if query_type.size > len(pool):  # was the first slate's "indices must lie in 0..N-1"
            raise ValueError(f"query_type: K = {query_type.size} is larger than the pool "
                             f"(N = {len(pool)})")
        self.pool = pool
        self.user = user
        self.belief = belief
        self.query_type = query_type
        self._streams = streams
        self._asked_keys: list[int] = []
        self._asked_sizes: list[int] = []  # K of each asked slate, beside its key
        self.asked: list[Asked] = []
        # a str was read as true ("no": measured)
        reward = getattr(user, "reward", None) if boolean(ranking, "ranking") else None
        self.true_rewards = None if not callable(reward) else _true_rewards(reward, pool)
        """The person's true reward of each pool trajectory, (N,), or None."""
        self._ranking = (None if self.true_rewards is None
                         else TrueRankings(self.true_rewards[None]))
        truth = getattr(user, "weights", None)
        # where alignment applies (known weights, a belief over linear weights), as a unit
        # vector once: the measures after every answer need no checks of it
        self._truth = (as_unit_vector(truth, "true_weights", belief.dim)
                       if truth is not None and isinstance(belief, Belief) else None)
        self._measure()

    @property
    def asked_keys(self) -> np.ndarray:
        """:func:`~prefgym.candidates.slate_keys` of every slate asked so far, shape (A,)
        (keys of slates of different sizes can coincide: see :meth:`asked_keys_of_size`)."""
        return np.array(self._asked_keys, dtype=np.int64)

    def asked_keys_of_size(self, size: int) -> np.ndarray:
        """:func:`~prefgym.candidates.slate_keys` of the slates of ``size`` members asked so
        far, shape (A_K,): pair (a, b) and triple (0, a, b) share a key, so lists of
        several slate sizes leave out the asked ones size by size."""
        return self.asked_keys[np.array(self._asked_sizes, dtype=np.intp) == size]

    @property
    def asked_slates(self) -> list[tuple[int, ...]]:
        """Every slate asked so far, in order (skipped ones included)."""
        return [record.slate for record in self.asked]

    def expected_bits(self, query: Query) -> float:
        """Mutual information (bits) between the answer to ``query`` and the reward, under
        the current belief."""
        log_probs = sample_log_likelihoods(self.belief, query)
        return float(mutual_information(log_probs[None], self.belief.weights)[0])

    def ask(self, slates: Sequence[Sequence[int]],
            query_type: QueryType | None = None) -> list[Asked]:
        """Ask each slate in turn: answer, update the belief, measure; returns the records.
        ``query_type``: the kind of question, if not the loop's own (the slates' size)."""
        kind = self.query_type if query_type is None else query_type
        # a generator was read by the checks below and then "zip() argument 2 is longer than
        # argument 1"; an int was "'int' object is not iterable"; one slate (0, 1) "slate:
        # expected 2 trajectory indices, got 0"
        if isinstance(slates, str | bytes) or not isinstance(slates, Iterable):
            raise TypeError(f"slates: expected a sequence of slates (each a sequence of pool "
                            f"indices), got {type(slates).__name__}")
        slates = list(slates)
        if slates and all(is_integer(index) for index in slates):
            raise ValueError(f"slates: expected a sequence of slates, got one slate "
                             f"{tuple(int(index) for index in slates)}; ask [slate]")
        # every slate is checked before the first is asked: a bad one asks none
        queries = [Query.from_pool(kind, slate, self.pool) for slate in slates]
        records = []
        for slate, query in zip(slates, queries, strict=True):
            bits = self.expected_bits(query)
            answer = self.user.respond(query, self._streams.answer_generator())
            if answer is not None:
                self.belief.update(query, answer)
            self._asked_keys.append(int(slate_keys(np.asarray(slate)[None], len(self.pool))[0]))
            self._asked_sizes.append(len(slate))
            records.append(self._record(query.slate, answer, 0.0 if answer is None else bits))
        return records

    def demonstrate(self) -> Asked:
        """Ask the person for a demonstration (linear beliefs): they show a trajectory of
        the pool (drawn from the answer stream), the belief is conditioned on it, and the
        record has slate ``()``, the shown trajectory's pool index as its answer, and the
        demonstration's information under the belief before it
        (:func:`prefgym.query_kinds.demonstration_information`)."""
        if not isinstance(self.belief, Belief):
            raise ValueError("demonstration: only a belief over linear weights can be "
                             "conditioned on demonstrations")
        expected_bits = demonstration_information(self.belief, self.pool)
        demonstration = self.user.demonstrate(self.pool, self._streams.answer_generator(), 1)
        self.belief.add_demonstrations(demonstration, self.pool)
        return self._record((), demonstration[0].index, expected_bits)

    def _record(self, slate: tuple[int, ...], answer: Any, bits: float) -> Asked:
        """Measure after an answer and keep its record."""
        self._measure()
        record = Asked(slate, answer, bits, self.alignment, self.mean_cosine,
                       self.kendall_tau, self.regret)
        self.asked.append(record)
        return record

    @property
    def measures(self) -> tuple[str, ...]:
        """The measures that apply to this person and belief: ``alignment`` and
        ``mean_cosine`` (known true weights, a linear belief), ``kendall_tau`` and
        ``regret`` (a known true reward); the others are NaN."""
        return ((WEIGHT_MEASURES if self._truth is not None else ())
                + (RANKING_MEASURES if self.true_rewards is not None else ()))

    def _measure(self) -> None:
        """``alignment`` and ``mean_cosine`` with the user's true weights (NaN when the
        person has no known weights or the belief no weight samples), ``kendall_tau`` and
        ``regret`` against the true rewards (NaN when unknown)."""
        if self._truth is None:
            self.alignment = self.mean_cosine = float("nan")
        else:  # the arithmetic of metrics.alignment and mean_cosine, without their checks
            samples, weights = self.belief.samples[None], self.belief.weights[None]
            self.alignment = float(alignments(samples, weights, self._truth[None])[0])
            self.mean_cosine = float(mean_cosines(samples, weights, self._truth[None])[0])
        if self._ranking is None:
            self.kendall_tau = self.regret = float("nan")
            return
        estimate = pool_mean_utilities(self.belief, self.pool)[None]
        self.kendall_tau = float(self._ranking.kendall_taus(estimate)[0])
        self.regret = float(self._ranking.regrets(estimate)[0])


@dataclass
class LearningCurve:
    """One run of the loop.

    Attributes
    ----------
    alignment : ndarray, shape (T + 1,)
        Alignment before any query and after each.
    mean_cosine : ndarray, shape (T + 1,)
        Cosine of the mean estimate with w*, likewise.
    kendall_tau, regret : ndarray, shape (T + 1,)
        Kendall's τ of the belief's mean utility with the true reward over the pool, and the
        normalised regret of its best trajectory, likewise (NaN without a true reward).
    seconds : ndarray, shape (T,)
        Wall time to choose each query (selection only, not the update).
    queries, answers : lists of length T
        What was asked and answered (``None`` for a skipped query).
    """

    alignment: np.ndarray
    mean_cosine: np.ndarray
    kendall_tau: np.ndarray
    regret: np.ndarray
    seconds: np.ndarray
    queries: list[Query] = field(default_factory=list)
    answers: list[Any] = field(default_factory=list)


def simulate(
    pool: TrajectorySet,
    user: User,
    optimizer: QueryOptimizer,
    belief: UtilityBelief,
    num_queries: int,
    rng: Any = None,
) -> LearningCurve:
    """Ask ``num_queries`` queries of ``user``, chosen by ``optimizer``, updating ``belief``.

    With ``batch_size`` b > 1 the optimizer is called every b queries and all b are asked.
    A ``None`` answer (a teacher who skipped) costs a query and changes nothing. ``rng`` (a
    seed or Generator) seeds two separate streams: the optimizer's and the answers'.
    """
    num_queries = positive_int(num_queries, "num_queries")
    checks = ((pool, TrajectorySet, "pool"), (optimizer, QueryOptimizer, "optimizer"),
              (belief, UtilityBelief, "belief"))
    for value, kind, name in checks:
        if not isinstance(value, kind):
            raise TypeError(f"{name}: expected a {kind.__name__}, got {type(value).__name__}")
    weights = getattr(user, "weights", None)
    if pool.dim != belief.dim or (weights is not None and len(weights) != pool.dim):
        raise ValueError(f"pool: feature dimension {pool.dim} must match the user's weights "
                         f"({None if weights is None else len(weights)}) and the belief "
                         f"({belief.dim})")
    size = optimizer.query_type.size
    if size <= len(pool) and num_queries > math.comb(len(pool), size):  # before any answer
        raise ValueError(f"num_queries: the pool has only {math.comb(len(pool), size)} "
                         f"distinct queries to ask, not {num_queries}")
    choosing, answering = np.random.SeedSequence(
        as_generator(rng).integers(2**63, size=2)).spawn(2)
    choosing = np.random.default_rng(choosing)
    loop = LearningLoop(pool, user, belief, optimizer.query_type, Streams.spawn(answering))
    first = Asked((), None, 0.0, loop.alignment, loop.mean_cosine, loop.kendall_tau, loop.regret)
    records, seconds = [first], []
    queries: list[Query] = []
    while len(queries) < num_queries:
        start = time.perf_counter()
        remaining = num_queries - len(queries)  # a last batch may be cut short: fewer will do
        selection = optimizer.select(belief, pool, choosing, exclude=loop.asked_slates,
                                     allow_fewer=True)
        batch = selection.queries[:remaining]
        if len(batch) < min(remaining, optimizer.batch_size):
            raise ValueError(f"num_queries: the pool has only {len(queries) + len(batch)} "
                             f"distinct queries to ask, not {num_queries}")
        seconds.extend([(time.perf_counter() - start) / len(selection.queries)] * len(batch))
        records.extend(loop.ask([query.slate for query in batch]))
        queries.extend(batch)
    curves = {name: np.array([getattr(record, name) for record in records])
              for name in MEASURES}
    return LearningCurve(**curves, seconds=np.array(seconds), queries=queries,
                         answers=[record.answer for record in loop.asked])
