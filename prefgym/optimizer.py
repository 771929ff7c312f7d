"""The query optimizer: candidate slates → acquisition scores → a batch of queries.

Candidates are every K-subset of the pool (``num_candidates=None``) or a random sample of
distinct K-subsets; slates already asked are masked out. Score-based acquisitions are
evaluated in chunks of candidates (bounded memory) over a (chunk × samples × responses)
block of likelihoods; planner-based ones propose slates from the belief's samples.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefgym import acquisition as acq
from prefgym._validation import as_generator, choice, positive_int
from prefgym.batch import BATCH_METHODS, greedy
from prefgym.beliefs import Belief
from prefgym.queries import Query, QueryType, make_query_type
from prefgym.trajectories import TrajectorySet

_MAX_ALL_SUBSETS = 5_000_000
_SCORE_FUNCTIONS = {
    "mutual_information": acq.mutual_information,
    "volume_removal": acq.volume_removal,
}


@dataclass(frozen=True)
class QuerySelection:
    """What :meth:`QueryOptimizer.select` chose.

    Attributes
    ----------
    queries : list of Query
        The b chosen queries, ready to ask.
    slates : ndarray, shape (b, K)
        Their trajectory indices in the pool.
    scores : ndarray, shape (b,)
        Their acquisition scores.
    num_candidates : int
        How many unasked candidates were considered.
    """

    queries: list[Query]
    slates: np.ndarray
    scores: np.ndarray
    num_candidates: int


def all_subsets(pool_size: int, size: int) -> np.ndarray:
    """Every K-subset of ``range(pool_size)`` as sorted rows, shape (C(N, K), K)."""
    if size == 2:
        return np.stack(np.triu_indices(pool_size, k=1), axis=1)
    count = math.comb(pool_size, size)
    flat = np.fromiter(
        itertools.chain.from_iterable(itertools.combinations(range(pool_size), size)),
        dtype=np.intp, count=count * size,
    )
    return flat.reshape(count, size)


def random_subsets(pool_size: int, size: int, num: int, rng: np.random.Generator) -> np.ndarray:
    """``num`` distinct K-subsets drawn uniformly, as sorted rows, shape (num, K)."""
    total = math.comb(pool_size, size)
    if num >= total:
        return all_subsets(pool_size, size)
    found = np.empty((0, size), dtype=np.intp)
    while len(found) < num:
        draws = np.sort(rng.integers(pool_size, size=(2 * (num - len(found)) + 8, size)), axis=1)
        draws = draws[np.all(np.diff(draws, axis=1) > 0, axis=1)]
        merged = np.concatenate([found, draws])
        _, first = np.unique(slate_keys(merged, pool_size), return_index=True)
        found = merged[np.sort(first)]
    return found[:num]


def in_keys(keys: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Which ``keys`` (C,) occur in ``table`` (A,): a broadcast for small tables, else a sort."""
    if table.size <= 64:
        return (keys[:, None] == table[None, :]).any(axis=1)
    return np.isin(keys, table)


def slate_keys(slates: np.ndarray, pool_size: int) -> np.ndarray:
    """An integer key per slate that ignores order: (C, K) → (C,) int64."""
    ordered = np.sort(np.asarray(slates, dtype=np.int64), axis=1)
    return ordered @ (pool_size ** np.arange(ordered.shape[1] - 1, -1, -1, dtype=np.int64))


class QueryOptimizer:
    """Chooses the next query (or batch of queries) to ask.

    Parameters
    ----------
    acquisition : str
        One of ``mutual_information``, ``volume_removal``, ``random``, ``disagreement``,
        ``regret``, ``thompson``.
    batch_method : str
        One of ``greedy``, ``medoids``, ``boundary_medoids``, ``successive_elimination``, ``dpp``.
    batch_size : int
        Queries chosen per call (b).
    query_type : str or QueryType
        ``preference``, ``weak`` or ``ranking`` (or an instance).
    query_size : int
        K, when ``query_type`` is a name.
    num_candidates : int or None
        None scores every K-subset of the pool; an int scores that many random ones.
    top_candidates : int
        B: the best-scoring candidates handed to a non-greedy batch method.
    exclude_asked : bool
        Mask out slates already in the belief's history.
    chunk_elements : int
        Upper bound on the elements of one (chunk × M × R) likelihood block.
    """

    def __init__(
        self,
        acquisition: str = "mutual_information",
        batch_method: str = "greedy",
        batch_size: int = 1,
        *,
        query_type: str | QueryType = "preference",
        query_size: int = 2,
        num_candidates: int | None = None,
        top_candidates: int = 100,
        exclude_asked: bool = True,
        chunk_elements: int = 1 << 17,
    ) -> None:
        self.acquisition = choice(acquisition, "acquisition", acq.ACQUISITIONS)
        self.batch_method = choice(batch_method, "batch_method", BATCH_METHODS)
        self.batch_size = positive_int(batch_size, "batch_size")
        self.query_type = make_query_type(query_type, query_size)
        if self.acquisition in ("disagreement", "regret") and self.query_type.size != 2:
            raise ValueError(
                f"acquisition: {self.acquisition!r} plans pairs of trajectories; use it with "
                f"query_size 2, not {self.query_type!r}"
            )
        self.num_candidates = (
            None if num_candidates is None else positive_int(num_candidates, "num_candidates")
        )
        self.top_candidates = positive_int(top_candidates, "top_candidates")
        self.exclude_asked = bool(exclude_asked)
        self.chunk_elements = positive_int(chunk_elements, "chunk_elements")

    def __repr__(self) -> str:
        return (f"QueryOptimizer({self.acquisition!r}, {self.batch_method!r}, "
                f"batch_size={self.batch_size}, query_type={self.query_type!r})")

    # ---------------------------------------------------------------- candidates
    def candidates(self, pool_size: int, rng: np.random.Generator) -> np.ndarray:
        """Candidate slates for a pool of ``pool_size``, shape (C, K)."""
        size = self.query_type.size
        if self.num_candidates is None:
            if math.comb(pool_size, size) > _MAX_ALL_SUBSETS:
                raise ValueError(
                    f"num_candidates: all {math.comb(pool_size, size):,} {size}-subsets of a pool "
                    f"of {pool_size} are too many to score; pass num_candidates (e.g. 10000)"
                )
            return all_subsets(pool_size, size)
        return random_subsets(pool_size, size, self.num_candidates, rng)

    def scores(self, belief: Belief, pool: TrajectorySet, slates: np.ndarray) -> np.ndarray:
        """Acquisition scores of candidate ``slates`` (C, K) under ``belief``, shape (C,).

        Only for score-based acquisitions (mutual information, volume removal).
        """
        score = _SCORE_FUNCTIONS[self.acquisition]
        # Utilities of every pool trajectory under every sample, computed once: (N, M).
        utilities = pool.features @ (belief.samples * belief.betas[:, None]).T
        weights = belief.weights
        per_candidate = belief.num_samples * max(self.query_type.size,
                                                 self.query_type.num_responses)
        chunk = max(1, self.chunk_elements // per_candidate)
        out = np.empty(len(slates))
        for start in range(0, len(slates), chunk):
            block = utilities[slates[start:start + chunk]].transpose(0, 2, 1)  # (c, M, K)
            log_probs = self.query_type.log_likelihoods(block, belief.delta)
            out[start:start + chunk] = score(log_probs, weights)
        return out

    # ---------------------------------------------------------------- selection
    def _check(self, belief: Belief, pool: TrajectorySet) -> None:
        if not isinstance(belief, Belief):
            raise TypeError("belief: expected a ParticleBelief or MCMCBelief")
        if not isinstance(pool, TrajectorySet):
            raise TypeError("pool: expected a TrajectorySet")
        if pool.dim != belief.dim:
            raise ValueError(f"pool: features have d = {pool.dim}, the belief d = {belief.dim}")
        if self.query_type.size > len(pool):
            raise ValueError(
                f"query_size: K = {self.query_type.size} is larger than the pool (N = {len(pool)})"
            )

    def select(
        self,
        belief: Belief,
        pool: TrajectorySet,
        rng: Any = None,
        exclude: Iterable[Sequence[int]] | None = None,
        *,
        allow_fewer: bool = False,
    ) -> QuerySelection:
        """Choose ``batch_size`` queries.

        Parameters
        ----------
        belief : Belief
        pool : TrajectorySet
        rng : numpy.random.Generator or int, optional
        exclude : iterable of slates, optional
            Slates not to ask (any order within a slate). By default, with
            ``exclude_asked``, the slates already in ``belief.history``.
        allow_fewer : bool
            When fewer than ``batch_size`` unasked slates remain (a small pool late in an
            episode), return those (possibly none) instead of raising ValueError.
        """
        self._check(belief, pool)
        rng = as_generator(rng)
        excluded = self._excluded_keys(belief, pool, exclude)
        if self.acquisition == "thompson":
            slates, scores = self._thompson(belief, pool, rng, excluded)
        else:
            slates, scores = self._scored_candidates(belief, pool, rng, excluded)
        if len(slates) < self.batch_size and not allow_fewer:
            raise ValueError(
                f"batch_size: {self.batch_size} queries were asked for but only {len(slates)} "
                f"unasked candidates remain"
            )
        considered = len(slates)
        if self.acquisition != "thompson" and considered:
            chosen = self.choose(scores, slates, pool)
            slates, scores = slates[chosen], scores[chosen]
        queries = [Query.from_pool(self.query_type, slate, pool) for slate in slates]
        return QuerySelection(queries, slates, scores, considered)

    def _excluded_keys(
        self, belief: Belief, pool: TrajectorySet, exclude: Iterable[Sequence[int]] | None
    ) -> np.ndarray:
        if exclude is None:
            if not self.exclude_asked:
                return np.empty(0, dtype=np.int64)
            exclude = [q.slate for q, _ in belief.history
                       if q.slate is not None and len(q.slate) == self.query_type.size]
        slates = [tuple(s) for s in exclude]
        if not slates:
            return np.empty(0, dtype=np.int64)
        array = np.asarray(slates)
        if array.ndim != 2 or array.shape[1] != self.query_type.size:
            raise ValueError(f"exclude: expected slates of {self.query_type.size} indices")
        return slate_keys(array, len(pool))

    def _scored_candidates(
        self, belief: Belief, pool: TrajectorySet, rng: np.random.Generator, excluded: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.acquisition in ("disagreement", "regret"):
            planner = acq.disagreement if self.acquisition == "disagreement" else acq.regret
            slates, scores = planner(belief.samples, belief.log_density(), pool.features)
            keep = ~in_keys(slate_keys(slates, len(pool)), excluded)
            if keep.sum() < self.batch_size:  # every planned pair asked: widen to random pairs
                extra = random_subsets(len(pool), 2, 10 * self.batch_size, rng)
                slates = np.concatenate([slates[keep], extra])
                scores = np.concatenate([scores[keep], np.full(len(extra), -np.inf)])
                _, first = np.unique(slate_keys(slates, len(pool)), return_index=True)
                slates, scores = slates[np.sort(first)], scores[np.sort(first)]
                keep = ~in_keys(slate_keys(slates, len(pool)), excluded)
            return slates[keep], scores[keep]
        slates = self.candidates(len(pool), rng)
        if excluded.size:
            slates = slates[~in_keys(slate_keys(slates, len(pool)), excluded)]
        if self.acquisition == "random":
            return slates, acq.random_scores(len(slates), rng)
        return slates, self.scores(belief, pool, slates)

    def _thompson(
        self, belief: Belief, pool: TrajectorySet, rng: np.random.Generator, excluded: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        slates, scores, seen = [], [], set(excluded.tolist())
        best = acq.best_trajectories(belief.samples, pool.features)
        for _ in range(20 * self.batch_size):
            slate, score = acq.thompson(
                belief.samples, belief.weights, pool.features, self.query_type.size, rng, best
            )
            key = int(slate_keys(slate[None], len(pool))[0])
            if key in seen:
                continue
            seen.add(key)
            slates.append(slate)
            scores.append(score)
            if len(slates) == self.batch_size:
                break
        if len(slates) < self.batch_size:  # the belief keeps proposing asked slates: fill at random
            extra = random_subsets(len(pool), self.query_type.size, 10 * self.batch_size, rng)
            for slate in extra[~np.isin(slate_keys(extra, len(pool)), list(seen))]:
                if len(slates) == self.batch_size:
                    break
                slates.append(slate)
                scores.append(0.0)
        return np.array(slates, dtype=np.intp).reshape(-1, self.query_type.size), np.array(scores)

    def choose(self, scores: np.ndarray, slates: np.ndarray, pool: TrajectorySet) -> np.ndarray:
        """Indices of the ``batch_size`` slates (C, K) to ask, given their scores (C,).

        Greedy takes the top b; the other batch methods choose among the top-B.
        """
        method = BATCH_METHODS[self.batch_method]
        if self.batch_method == "greedy":
            return method(scores, None, self.batch_size)
        top = greedy(scores, None, min(max(self.top_candidates, self.batch_size), len(scores)))
        return top[method(scores[top], pool.features[slates[top]], self.batch_size)]
