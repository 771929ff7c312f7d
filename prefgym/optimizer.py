"""The query optimizer: candidate slates → acquisition scores → a batch of queries.

Score acquisitions (:data:`prefgym.acquisition.SCORES`) rate candidates from
:func:`prefgym.candidates.draw_candidates` — every unasked K-subset (``num_candidates=None``)
or a random sample — in chunks (bounded memory) over (chunk × samples × responses) blocks
of likelihoods. Planners (:data:`prefgym.acquisition.PLANNERS`) propose slates from the
belief's samples instead. Either way the unasked proposals go to the batch method
(:data:`prefgym.batch.BATCH_METHODS`), which picks b of the best B. Everything starts from
``belief.utilities(pool.features)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefgym import acquisition as acq
from prefgym import fast_scores
from prefgym._threads import one_blas_thread
from prefgym._validation import as_generator, boolean, choice, non_negative_float, positive_int
from prefgym.batch import BATCH_METHODS, BatchCandidates, top_indices
from prefgym.beliefs import UtilityBelief
from prefgym.candidates import (
    MAX_ALL_SUBSETS,
    check_keyable,
    checked_slates,
    draw_candidates,
    drop_asked,
    random_subsets,
    slate_keys,
)
from prefgym.queries import Query, QueryType, make_query_type
from prefgym.search import search_slates
from prefgym.trajectories import TrajectorySet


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


class QueryOptimizer:
    """Chooses the next query (or batch of queries) to ask.

    Parameters
    ----------
    acquisition : str
        A score acquisition (``mutual_information``, ``volume_removal``,
        ``ranking_error_reduction``, ``random``) or a planner (``disagreement``, ``regret``,
        ``thompson``).
    batch_method : str
        One of ``greedy``, ``medoids``, ``boundary_medoids``, ``successive_elimination``,
        ``dpp``, ``joint_information``.
    batch_size : int
        Queries chosen per call (b).
    query_type : str or QueryType
        ``preference``, ``weak`` or ``ranking`` (or an instance).
    query_size : int
        K, when ``query_type`` is a name.
    num_candidates : int or None
        None scores every unasked K-subset of the pool — or, for mutual information and
        volume removal over more than :data:`~prefgym.candidates.MAX_ALL_SUBSETS` of them,
        searches the pool (:mod:`prefgym.search`); an int scores that many random ones.
    search : bool
        Always search the pool instead of listing subsets (mutual information and volume
        removal with ``num_candidates=None``).
    top_candidates : int
        B: the best-scoring candidates handed to the batch method.
    exclude_asked : bool
        Leave out slates already in the belief's history.
    precision : str
        Arithmetic of mutual information and volume removal over many candidates
        (:mod:`prefgym.fast_scores`): ``"float32"`` (fastest; the top B candidates are then
        re-scored exactly, so every reported score is exact) or ``"float64"``.
    chunk_elements : int
        Upper bound on the elements of one (chunk × M × R) likelihood block of the
        log-space path (other score acquisitions, and utilities beyond float64's range).
    skip_within : float
        Mutual information that knows the person skips near-ties: slates whose two best
        members' utilities differ by less are skipped, and only the answers given count
        (:func:`~prefgym.acquisition.answered_information`; log space, listed candidates
        only). 0: the person never skips.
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
        search: bool = False,
        exclude_asked: bool = True,
        precision: str = "float32",
        chunk_elements: int = 1 << 17,
        skip_within: float = 0.0,
    ) -> None:
        self.acquisition = choice(acquisition, "acquisition", acq.ACQUISITIONS)
        self.batch_method = choice(batch_method, "batch_method", BATCH_METHODS)
        self.batch_size = positive_int(batch_size, "batch_size")
        self.query_type = make_query_type(query_type, query_size)
        planner = acq.PLANNERS.get(self.acquisition)
        if planner is not None and planner.pairs_only and self.query_type.size != 2:
            raise ValueError(
                f"acquisition: {self.acquisition!r} plans pairs of trajectories; use it with "
                f"query_size 2, not {self.query_type!r}"
            )
        self.num_candidates = (
            None if num_candidates is None else positive_int(num_candidates, "num_candidates")
        )
        self.top_candidates = positive_int(top_candidates, "top_candidates")
        self.search = boolean(search, "search")
        if self.search and (num_candidates is not None
                            or self.acquisition not in fast_scores.SCORE_NAMES):
            raise ValueError("search: the pool search chooses mutual_information or "
                             "volume_removal queries with num_candidates=None")
        if self.search and not fast_scores.supports(self.query_type):
            raise ValueError(f"search: the pool search scores prefgym's own query types, not "
                             f"{type(self.query_type).__name__}; score listed candidates "
                             f"(search=False, num_candidates=C)")
        self.exclude_asked = boolean(exclude_asked, "exclude_asked")
        self.precision = choice(precision, "precision", ("float32", "float64"))
        self.chunk_elements = positive_int(chunk_elements, "chunk_elements")
        self.skip_within = non_negative_float(skip_within, "skip_within")
        if self.skip_within and self.acquisition != "mutual_information":
            raise ValueError(f"skip_within: only mutual information knows the skip model, "
                             f"not {self.acquisition!r}")
        if self.skip_within and self.search:
            raise ValueError("skip_within: the pool search does not know the skip model; "
                             "score listed candidates (search=False)")

    def __repr__(self) -> str:
        return (f"QueryOptimizer({self.acquisition!r}, {self.batch_method!r}, "
                f"batch_size={self.batch_size}, query_type={self.query_type!r})")

    @property
    def plans(self) -> bool:
        """Whether the acquisition is a planner (it proposes slates rather than scoring any)."""
        return self.acquisition in acq.PLANNERS

    # ---------------------------------------------------------------- scoring
    @one_blas_thread
    def scores(
        self, belief: UtilityBelief, pool: TrajectorySet, slates: np.ndarray, rng: Any = None
    ) -> np.ndarray:
        """Scores of candidate ``slates`` (C, K) under ``belief``, shape (C,).

        Only for score acquisitions (not planners); ``rng`` feeds ``random``. Mutual
        information and volume removal use :mod:`prefgym.fast_scores` in :attr:`precision`;
        in float32 the best B = ``top_candidates`` are re-scored in log space (exact), the
        others are within :func:`~prefgym.fast_scores.float32_error_bound` and below the B
        (one that came out above is held just below the lowest of them).
        """
        if self.plans:
            raise ValueError(f"acquisition: {self.acquisition!r} is a planner; it proposes "
                             "slates from the pool and scores no given candidates")
        self._check(belief, pool)
        return self._scores(belief, pool,
                            checked_slates(slates, self.query_type.size, len(pool), "slates"),
                            as_generator(rng))

    def _scores(self, belief: UtilityBelief, pool: TrajectorySet, slates: np.ndarray,
                rng: np.random.Generator) -> np.ndarray:
        """:meth:`scores` of checked slates."""
        if not len(slates):  # none left (a small pool late in an episode): no utilities
            return np.empty(0)
        touched = np.zeros(len(pool), dtype=bool)  # a mask, not np.unique: no sort of C·K
        touched[slates.ravel()] = True
        rows = np.flatnonzero(touched)
        # a few candidates of a large pool: their rows only (not for a score aimed at pairs
        # of the pool)
        if 2 * len(rows) < len(pool) and self.acquisition not in acq.POOL_SCORES:
            utilities = belief.utilities(pool.features[rows])  # (R, M)
            local = np.cumsum(touched) - 1  # pool index → row of ``utilities``
            slates = local[slates]
        else:
            utilities = belief.utilities(pool.features)  # (N, M), once
        top = max(self.top_candidates, self.batch_size)
        fast = (self.acquisition in fast_scores.SCORE_NAMES and not self.skip_within
                and fast_scores.supports(self.query_type))
        exp = None
        if fast and (len(slates) > top or self.precision == "float64"):  # else: all exact
            exp = fast_scores.exp_utilities(utilities, belief.weights, np.dtype(self.precision),
                                            fallback=True,
                                            reach=fast_scores.reach(self.query_type, belief.delta))
        if exp is None:
            return self._log_space_scores(belief, utilities, slates, rng)
        out = fast_scores.scores(self.acquisition, self.query_type, exp, slates, belief.delta)
        if exp.exp.dtype == np.float32:  # the candidates the batch method sees: exact
            best = top_indices(out, top)
            out[best] = self._log_space_scores(belief, utilities, slates[best], rng)
            # one whose float32 score passes the lowest exact one is within the error bound
            # of it (a collapsed belief: every score float32 noise): held just below, so the
            # B best — what is chosen and reported — stay the exact ones
            rest = np.ones(len(out), dtype=bool)
            rest[best] = False
            np.minimum(out, np.nextafter(out[best].min(), -np.inf), out=out, where=rest)
        return out

    def _log_space_scores(self, belief: UtilityBelief, utilities: np.ndarray,
                          slates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return acq.block_scores(self.acquisition, slates, utilities, belief.weights,
                                self.query_type, belief.delta, rng, self.chunk_elements,
                                self.skip_within)

    # ---------------------------------------------------------------- selection
    def _check(self, belief: UtilityBelief, pool: TrajectorySet) -> None:
        if not isinstance(belief, UtilityBelief):
            raise TypeError("belief: expected a prefgym belief (utilities, weights, update, ...; "
                            "see prefgym.beliefs.UtilityBelief)")
        if not isinstance(pool, TrajectorySet):
            raise TypeError("pool: expected a TrajectorySet")
        if pool.dim != belief.dim:
            raise ValueError(f"pool: features have d = {pool.dim}, the belief d = {belief.dim}")
        if self.query_type.size > len(pool):
            raise ValueError(
                f"query_size: K = {self.query_type.size} is larger than the pool (N = {len(pool)})"
            )
        check_keyable(len(pool), self.query_type.size)

    @one_blas_thread
    def select(
        self,
        belief: UtilityBelief,
        pool: TrajectorySet,
        rng: Any = None,
        exclude: Iterable[Sequence[int]] | None = None,
        *,
        allow_fewer: bool = False,
    ) -> QuerySelection:
        """Choose ``batch_size`` queries.

        Parameters
        ----------
        belief : UtilityBelief
        pool : TrajectorySet
        rng : numpy.random.Generator or int, optional
            The only randomness used (candidate draws, random scores, Thompson draws).
        exclude : iterable of slates, optional
            Slates not to ask (any order within a slate). By default, with
            ``exclude_asked``, the slates already in ``belief.history`` (pool indices: a
            belief asked on another pool needs ``exclude=[]`` here).
        allow_fewer : bool
            When fewer than ``batch_size`` unasked slates remain (a small pool late in an
            episode), return those (possibly none) instead of raising ValueError.
        """
        self._check(belief, pool)
        allow_fewer = boolean(allow_fewer, "allow_fewer")
        rng = as_generator(rng)
        asked = self._excluded_keys(belief, pool, exclude)
        if self.plans:
            slates, scores = self._planned(belief, pool, rng, asked)
        elif self._searches(len(pool)):
            slates, scores = search_slates(
                self.acquisition, self.query_type, belief.utilities, pool.features,
                belief.weights, belief.delta, asked,
                max(self.top_candidates, self.batch_size), rng)
        else:
            slates = draw_candidates(len(pool), self.query_type.size, self.num_candidates, rng,
                                     asked)
            scores = self._scores(belief, pool, slates, rng)
        if len(slates) < self.batch_size and not allow_fewer:
            raise ValueError(
                f"batch_size: {self.batch_size} queries were asked for but only {len(slates)} "
                f"unasked candidates remain"
            )
        considered = len(slates)
        if considered:
            chosen = self._choose(scores, slates, pool, belief)
            slates, scores = slates[chosen], scores[chosen]
        queries = [Query.from_pool(self.query_type, slate, pool) for slate in slates]
        return QuerySelection(queries, slates, scores, considered)

    def _searches(self, pool_size: int) -> bool:
        """Whether :meth:`select` searches the pool rather than listing candidates."""
        if (self.num_candidates is not None or self.acquisition not in fast_scores.SCORE_NAMES
                or self.skip_within or not fast_scores.supports(self.query_type)):
            return False
        return self.search or math.comb(pool_size, self.query_type.size) > MAX_ALL_SUBSETS

    def _excluded_keys(
        self, belief: UtilityBelief, pool: TrajectorySet, exclude: Iterable[Sequence[int]] | None
    ) -> np.ndarray:
        name = "exclude"
        if exclude is None:
            if not self.exclude_asked:
                return np.empty(0, dtype=np.int64)
            name = "belief: the slates it was asked (of another pool? pass exclude=[])"
            exclude = [q.slate for q, _ in belief.history
                       if q.slate is not None and len(q.slate) == self.query_type.size]
        try:
            slates = list(exclude)
        except TypeError:
            raise TypeError(f"{name}: expected slates of pool indices (a list of "
                            f"{self.query_type.size}-member slates), got "
                            f"{type(exclude).__name__}") from None
        if not slates:
            return np.empty(0, dtype=np.int64)
        return slate_keys(checked_slates(slates, self.query_type.size, len(pool), name),
                          len(pool))

    def _planned(
        self, belief: UtilityBelief, pool: TrajectorySet, rng: np.random.Generator,
        asked: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The planner's unasked proposals, padded with random unasked slates (score −inf)
        when it has fewer than b."""
        plan = acq.PlanInput(belief.utilities(pool.features), belief.weights,
                             belief.log_density(), self.query_type.size, self.batch_size,
                             asked, rng)
        slates, scores = drop_asked(*acq.PLANNERS[self.acquisition].plan(plan), asked, len(pool))
        if len(slates) < self.batch_size:
            taken = np.concatenate([asked, slate_keys(slates, len(pool))])
            draw = random_subsets(len(pool), self.query_type.size,
                                  10 * self.batch_size + len(taken), rng)
            extra = drop_asked(draw, np.zeros(len(draw)), taken, len(pool))[0]
            extra = extra[: self.batch_size - len(slates)]
            slates = np.concatenate([slates, extra]).astype(np.intp)
            scores = np.concatenate([scores, np.full(len(extra), -np.inf)])
        return slates, scores

    def choose(self, scores: np.ndarray, slates: np.ndarray, pool: TrajectorySet,
               belief: UtilityBelief) -> np.ndarray:
        """Indices of the ``batch_size`` slates (C, K) to ask, given their scores (C,) under
        ``belief``: the batch method's pick among the top B = ``top_candidates`` (at least b);
        all C of them when C < b."""
        self._check(belief, pool)
        slates = checked_slates(slates, self.query_type.size, len(pool), "slates")
        try:
            scores = np.asarray(scores, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise TypeError("scores: expected a numeric vector") from error
        if scores.shape != (len(slates),):
            raise ValueError(f"scores: expected one per slate, shape ({len(slates)},), got "
                             f"shape {scores.shape}")
        if np.isnan(scores).any():
            raise ValueError("scores: contains NaN")
        return self._choose(scores, slates, pool, belief)

    def _choose(self, scores: np.ndarray, slates: np.ndarray, pool: TrajectorySet,
                belief: UtilityBelief) -> np.ndarray:
        """:meth:`choose` of checked arguments."""
        top = top_indices(scores, max(self.top_candidates, self.batch_size))
        candidates = BatchCandidates(scores[top], pool.features[slates[top]], belief,
                                     self.query_type)
        return top[BATCH_METHODS[self.batch_method](candidates, self.batch_size)]
