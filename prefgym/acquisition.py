"""Acquisition functions: how informative a candidate query is under the current belief.

Everything starts from the belief's utilities U (N × M: each trajectory under each sample,
see :mod:`prefgym.beliefs`) and sample weights π. Two kinds, each in a registry with one
signature; adding one is one function and one registry line:

- :data:`SCORES` — score acquisitions over a :class:`CandidateBlock` (a chunk of candidate
  slates, their (c, M, K) utilities and (c, M, R) answer log-likelihoods), returning one
  score per candidate to maximise: mutual information, volume removal, random, and ranking
  error reduction (aimed at the order of the pool rather than at w). The math lives in
  small pure functions over log-likelihoods (:func:`mutual_information`,
  :func:`volume_removal`, :func:`ranking_error_reduction`).
- :data:`PLANNERS` — planners over belief samples, each sample's best trajectory being its
  plan, given a :class:`PlanInput`; they propose slates with scores: disagreement and
  regret (both pairs only) and Thompson sampling. No slate ever shows a trajectory twice.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.special import xlogy

from prefgym._numerics import rescaled
from prefgym._validation import choice, non_negative_float
from prefgym.candidates import random_subsets, slate_keys
from prefgym.queries import QueryType, top_two_gaps

_LOG_FLOOR = np.finfo(np.float64).min  # stands in for log 0 so that 0·log 0 = 0
_DISAGREEMENT_LAMBDA = 0.01
_PLAN_ROWS_ELEMENTS = 1 << 18  # utilities a planner's argmax copies at once: 2 MiB
RANKING_PAIRS = 1024
"""Distinct random pairs of trajectories whose order ``ranking_error_reduction`` is aimed at."""
POOL_SCORES = frozenset({"ranking_error_reduction"})
"""Scores that read every row of the utilities they are given, not only the candidates'
(their targets are pairs of the pool): they need the whole pool's."""
_RANKING_BLOCK = 1 << 17  # elements of q (candidates × answers × pairs) computed at once


def _weighted(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``Σ_m values[c, ..., m] π_m``: (C, ..., M) → (C, ...), with π (M,) for every row or
    (C, M), one per row (a stack of matrix-vector products, rounded as ``values[c] @ π_c``)."""
    if weights.ndim == 1:
        return values @ weights
    stacked = values.reshape(len(values), -1, values.shape[-1])
    return np.matmul(stacked, weights[:, :, None]).reshape(values.shape[:-1])


def predictive(log_probs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Belief-averaged answer probabilities ``p̄_{c,r} = Σ_m π_m P_{c,m,r}``: (C, M, R) → (C, R).

    ``weights`` is one weight vector π (M,) for every candidate, or one per candidate
    (C, M) (the vector env: one query under each env's belief).
    """
    return _weighted(np.exp(log_probs).transpose(0, 2, 1), weights)


def mutual_information(log_probs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Mutual information between the answer and w, in bits, shape (C,).

    ``I = Σ_m π_m Σ_r P_{m,r} log2(P_{m,r} / p̄_r)``, with 0·log 0 = 0. ``log_probs`` is
    (C, M, R); ``weights`` π is (M,) for every candidate or (C, M), one row per candidate.
    """
    finite = np.maximum(log_probs, _LOG_FLOOR)
    probs = np.exp(finite)
    marginal = _weighted(probs.transpose(0, 2, 1), weights)
    # Σ_m π_m Σ_r P log P as one matrix-vector product over the flattened (M·R) axis.
    finite *= probs
    conditional = _weighted(finite.reshape(len(finite), -1),
                            np.repeat(weights, finite.shape[2], axis=-1))
    information = (conditional - xlogy(marginal, marginal).sum(axis=1)) / np.log(2.0)
    return np.maximum(information, 0.0)


def answered_information(log_probs: np.ndarray, utilities: np.ndarray, weights: np.ndarray,
                         skip_within: float) -> np.ndarray:
    """Expected information, in bits, from a person who skips near-ties, shape (C,).

    The person skips a slate whose two best members' utilities differ by less than
    ``skip_within`` (in the utilities' units: β·reward for a linear belief), and a skip
    updates nothing; an answer updates the belief by the usual
    likelihood. So the belief expects ``P_c · I_c`` bits: the chance that candidate c is
    answered, ``P_c = Σ_m π_m [gap_{c,m} ≥ skip_within]``, times its
    :func:`mutual_information` ``I_c``. (Conditioning ``I_c`` on being answered instead
    would favour near-ties — their answered samples all answer decisively — while the
    belief, which does not model skips, learns less from them.) ``skip_within`` = 0 gives
    :func:`mutual_information`.

    Parameters
    ----------
    log_probs : ndarray, shape (C, M, R)
    utilities : ndarray, shape (C, M, K)
        The members' utilities under each sample.
    weights : ndarray, shape (M,)
    skip_within : float ≥ 0
    """
    answered = top_two_gaps(utilities) >= skip_within  # (C, M)
    return (answered @ weights) * mutual_information(log_probs, weights)


def volume_removal(log_probs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Expected removed volume ``1 − Σ_r p̄_r²``, shape (C,).

    Maximising it prefers queries whose answers are hard to predict. (The reference
    maximises ``Σ_r p̄_r²`` instead — the most predictable query — a sign error.) At least
    0: a certain answer under weights summing to 1 + 2⁻⁵² is 0, not −4e-16.
    """
    marginal = predictive(log_probs, weights)
    return np.maximum(1.0 - np.square(marginal).sum(axis=1), 0.0)


def ranking_error_reduction(log_probs: np.ndarray, weights: np.ndarray,
                            orders: np.ndarray) -> np.ndarray:
    """Expected gain in the fraction of target pairs the belief orders right, shape (C,).

    Expected error reduction (Roy & McCallum, 2001) for the order of the pool: the belief
    predicts that pair t's first trajectory is the better one when most of its weight says
    so, ``s̄_t = Σ_m π_m S_{m,t} ≥ ½``, and is right with probability ``max(s̄_t, 1 − s̄_t)``.
    After answer r to candidate c it predicts from the joint ``q_{c,r,t} = Σ_m π_m P_{c,m,r}
    S_{m,t}``, so the score is ``(1/T) Σ_t [Σ_r max(q_{c,r,t}, p̄_{c,r} − q_{c,r,t}) −
    max(s̄_t, 1 − s̄_t)]`` ≥ 0, with ``p̄_{c,r} = Σ_m π_m P_{c,m,r}``. It needs no weight
    vector, so it means the same for linear and non-linear beliefs.

    Parameters
    ----------
    log_probs : ndarray, shape (C, M, R)
    weights : ndarray, shape (M,)
    orders : ndarray, shape (M, T)
        ``S``: 1 where sample m ranks target pair t's first trajectory above its second
        (:func:`pair_orders`), else 0.
    """
    probs = np.exp(log_probs) * weights[:, None]  # π_m P_{c,m,r}
    marginal = probs.sum(axis=1)  # (C, R)
    above = weights @ orders  # s̄ (T,)
    count, num_samples, responses = probs.shape
    after = np.empty(count)
    step = max(1, _RANKING_BLOCK // (responses * len(above)))  # q in cache: 3× faster
    for start in range(0, count, step):
        chunk, rows = probs[start:start + step], slice(start, start + step)
        # q of all answers but the last as one matrix product; the last is s̄ − the others
        # (Σ_r P_{c,m,r} = 1), which halves the work for pairs.
        joint = np.empty((len(chunk), responses, len(above)))
        joint[:, :-1] = (chunk[:, :, :-1].transpose(0, 2, 1).reshape(-1, num_samples)
                         @ orders).reshape(len(chunk), responses - 1, -1)
        joint[:, -1] = above - joint[:, :-1].sum(axis=1)
        after[rows] = np.maximum(joint, marginal[rows, :, None] - joint).sum(axis=(1, 2))
    return np.maximum(after / len(above) - np.maximum(above, 1.0 - above).mean(), 0.0)


def pair_orders(utilities: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Whether each sample ranks each pair's first trajectory above its second:
    utilities (N, M) and pairs (T, 2) of rows → (M, T) of 0.0 / 1.0."""
    return (utilities[pairs[:, 0]] > utilities[pairs[:, 1]]).T.astype(float)


# --------------------------------------------------------------------------- score acquisitions


@dataclass(frozen=True)
class CandidateBlock:
    """A chunk of candidate slates, as a score acquisition sees it.

    Attributes
    ----------
    slates : ndarray, shape (c, K)
        Pool indices of each candidate's trajectories.
    pool_utilities : ndarray, shape (N, M)
        The belief's utilities of every pool trajectory.
    weights : ndarray, shape (M,)
        Sample weights π.
    query_type : QueryType
    delta : float
        The belief's weak-comparison margin.
    rng : numpy.random.Generator
        The only randomness an acquisition may use.
    skip_within : float
        The person skips slates whose two best members differ by less (0: never skips);
        mutual information then counts only the answers given
        (:func:`answered_information`).
    shared : dict
        What every chunk of one scoring call shares (:func:`block_scores` hands each the
        same dict): the ranking targets of ``ranking_error_reduction``.
    """

    slates: np.ndarray
    pool_utilities: np.ndarray
    weights: np.ndarray
    query_type: QueryType
    delta: float
    rng: np.random.Generator
    skip_within: float = 0.0
    shared: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.slates)

    @cached_property
    def utilities(self) -> np.ndarray:
        """Utilities of each candidate's members under each sample, shape (c, M, K)."""
        return self.pool_utilities[self.slates].transpose(0, 2, 1)

    @cached_property
    def log_probs(self) -> np.ndarray:
        """log P(answer r | candidate c, sample m), shape (c, M, R)."""
        return self.query_type.log_likelihoods(self.utilities, self.delta)

    @property
    def ranking_orders(self) -> np.ndarray:
        """:func:`pair_orders` of :data:`RANKING_PAIRS` distinct random pairs (every pair of
        fewer) of the rows of ``pool_utilities`` — the pool, or the trajectories of the
        candidates when a large pool's optimizer scores only those — drawn once per scoring
        call, (M, T)."""
        if "ranking_orders" not in self.shared:
            pairs = random_subsets(len(self.pool_utilities), 2, RANKING_PAIRS, self.rng)
            self.shared["ranking_orders"] = pair_orders(self.pool_utilities, pairs)
        return self.shared["ranking_orders"]


Score = Callable[[CandidateBlock], np.ndarray]

SCORES: dict[str, Score] = {
    "mutual_information": lambda block: (
        answered_information(block.log_probs, block.utilities, block.weights, block.skip_within)
        if block.skip_within else mutual_information(block.log_probs, block.weights)),
    "volume_removal": lambda block: volume_removal(block.log_probs, block.weights),
    # Independent uniform scores: taking the top ones samples candidates uniformly.
    "random": lambda block: block.rng.random(len(block)),
    "ranking_error_reduction": lambda block: ranking_error_reduction(
        block.log_probs, block.weights, block.ranking_orders),
}
"""Score acquisitions by name: ``score(block) -> (c,)``, larger is better."""


def block_scores(name: str, slates: np.ndarray, pool_utilities: np.ndarray, weights: np.ndarray,
                 query_type: QueryType, delta: float, rng: np.random.Generator,
                 chunk_elements: int = 1 << 17, skip_within: float = 0.0) -> np.ndarray:
    """``SCORES[name]`` of every slate (C, K), over chunks of at most ``chunk_elements``
    (chunk × M × R) likelihoods, shape (C,); ``skip_within`` as in :class:`CandidateBlock`."""
    score = SCORES[choice(name, "name", SCORES)]  # a planner or a typo: a KeyError before
    non_negative_float(skip_within, "skip_within")
    per_candidate = pool_utilities.shape[1] * max(query_type.size, query_type.num_responses)
    chunk = max(1, chunk_elements // per_candidate)
    out = np.empty(len(slates))
    held, shared = None, {}
    for start in range(0, len(slates), chunk):
        block = CandidateBlock(slates[start:start + chunk], pool_utilities, weights, query_type,
                               delta, rng, skip_within, shared)
        out[start:start + chunk] = score(block)
        # Keep each chunk's arrays until the next chunk's exist: freed first, the allocator
        # hands the memory back to the OS and faults it in again — 2× slower here.
        held = block  # noqa: F841
    return out


# --------------------------------------------------------------------------- planners


@dataclass(frozen=True)
class PlanInput:
    """What a planner sees.

    Attributes
    ----------
    pool_utilities : ndarray, shape (N, M)
        The belief's utilities of every pool trajectory.
    weights : ndarray, shape (M,)
        Sample weights π.
    log_density : ndarray, shape (M,)
        Unnormalised log posterior density at each sample.
    size : int
        Trajectories per slate K.
    batch_size : int
        Slates wanted b.
    asked : ndarray, shape (A,)
        :func:`~prefgym.candidates.slate_keys` of slates not to propose.
    rng : numpy.random.Generator
    """

    pool_utilities: np.ndarray
    weights: np.ndarray
    log_density: np.ndarray
    size: int
    batch_size: int
    asked: np.ndarray
    rng: np.random.Generator

    @cached_property
    def best(self) -> np.ndarray:
        """Each sample's highest-utility trajectory (the first of equals), shape (M,): a
        few thousand rows at a time (an argmax over axis 0 copies all N × M utilities)."""
        utilities = self.pool_utilities
        samples = np.arange(utilities.shape[1])
        step = max(1, _PLAN_ROWS_ELEMENTS // max(1, utilities.shape[1]))
        best = np.argmax(utilities[:step], axis=0)
        top = utilities[best, samples]
        for start in range(step, len(utilities), step):
            chunk = utilities[start:start + step]
            index = np.argmax(chunk, axis=0)
            values = chunk[index, samples]
            better = (values > top) | (np.isnan(values) & ~np.isnan(top))  # argmax: NaN first
            best[better] = index[better] + start
            top[better] = values[better]
        return best

    @property
    def pool_size(self) -> int:
        """N."""
        return self.pool_utilities.shape[0]


def _unique_slates(
    first: np.ndarray, second: np.ndarray, scores: np.ndarray, pool_size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Distinct unordered pairs, each with its best score: (P,) ×3 → (S, 2), (S,)."""
    low, high = np.minimum(first, second), np.maximum(first, second)
    order = np.argsort(-scores, kind="stable")
    _, keep = np.unique(low[order] * pool_size + high[order], return_index=True)
    keep = order[keep]
    return np.stack([low[keep], high[keep]], axis=1), scores[keep]


def _relative_density(log_density: np.ndarray) -> np.ndarray:
    """Posterior density at each sample, rescaled so that the largest is 1 (no underflow)."""
    return np.exp(log_density - log_density.max())


def _planning_pairs(plan: PlanInput) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of samples (a < b) whose best trajectories differ: two (P,) index arrays."""
    a, b = np.triu_indices(plan.weights.shape[0], k=1)
    differ = plan.best[a] != plan.best[b]
    return a[differ], b[differ]


def disagreement(plan: PlanInput, lam: float = _DISAGREEMENT_LAMBDA
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Katz et al.'s disagreement over pairs of belief samples (pairwise queries).

    For samples a, b the score is ``ρ_a·ρ_b + λ·D_ab`` (ρ: posterior density, max 1) and the
    query pairs the best trajectory under a with the best under b. ``D_ab`` is the
    root-mean-square difference of the two samples' utilities over the pool: for a linear
    belief with β = 1 on standardised, uncorrelated features it is ``‖w_a − w_b‖``, Katz et
    al.'s term, and it needs nothing but utilities.

    Returns
    -------
    slates : ndarray, shape (S, 2)
        Distinct pairs of pool indices (S may be 0 if every sample plans the same trajectory).
    scores : ndarray, shape (S,)
    """
    a, b = _planning_pairs(plan)
    utilities, exponent = rescaled(plan.pool_utilities)  # utilities ~1e160: the Gram overflowed
    gram = utilities.T @ utilities  # (M, M)
    squared = np.diag(gram)[a] + np.diag(gram)[b] - 2 * gram[a, b]
    distance = np.ldexp(np.sqrt(np.maximum(squared, 0.0) / plan.pool_size), exponent)
    density = _relative_density(plan.log_density)
    scores = density[a] * density[b] + lam * distance
    return _unique_slates(plan.best[a], plan.best[b], scores, plan.pool_size)


def regret(plan: PlanInput) -> tuple[np.ndarray, np.ndarray]:
    """Wilde et al.'s regret over pairs of belief samples (pairwise queries).

    For samples a, b with planned trajectories ξ_a, ξ_b the score is
    ``ρ_a·ρ_b·[(U_a(ξ_a) − U_a(ξ_b)) + (U_b(ξ_b) − U_b(ξ_a))]``: how much each sample's
    utility loses by following the other's plan. A difference of utilities, not the
    reference's ratio (which assumes rewards are positive). Returns as :func:`disagreement`.
    """
    a, b = _planning_pairs(plan)
    utilities, best = plan.pool_utilities, plan.best
    loss = (utilities[best[a], a] - utilities[best[b], a]) + (
        utilities[best[b], b] - utilities[best[a], b])
    scores = _relative_density(plan.log_density)[a] * _relative_density(plan.log_density)[b] * loss
    return _unique_slates(best[a], best[b], scores, plan.pool_size)


def thompson_slate(plan: PlanInput) -> tuple[np.ndarray, float]:
    """One Thompson-sampling slate of K distinct trajectories, and its belief mass.

    Samples are drawn by their weights π (not re-weighted by density); each proposes its
    best trajectory; duplicates are drawn again (up to 10·K draws in all), and places still
    empty are filled with distinct random trajectories. The mass is the weight of the
    samples whose best trajectory is in the slate.
    """
    drawn = plan.rng.choice(plan.weights.shape[0], size=10 * plan.size, p=plan.weights)
    proposals = plan.best[drawn]
    _, first_seen = np.unique(proposals, return_index=True)
    slate = proposals[np.sort(first_seen)][: plan.size]
    if slate.size < plan.size:
        unused = np.setdiff1d(np.arange(plan.pool_size), slate)
        slate = np.concatenate([slate, plan.rng.choice(unused, size=plan.size - slate.size,
                                                       replace=False)])
    return slate, float(plan.weights[np.isin(plan.best, slate)].sum())


def thompson(plan: PlanInput) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``batch_size`` distinct unasked Thompson slates (20·b draws at most), in the
    order drawn: (S, K) and their belief masses (S,)."""
    slates, scores, seen = [], [], set(plan.asked.tolist())
    for _ in range(20 * plan.batch_size):
        slate, mass = thompson_slate(plan)
        key = int(slate_keys(slate[None], plan.pool_size)[0])
        if key in seen:
            continue
        seen.add(key)
        slates.append(slate)
        scores.append(mass)
        if len(slates) == plan.batch_size:
            break
    return np.array(slates, dtype=np.intp).reshape(-1, plan.size), np.array(scores)


@dataclass(frozen=True)
class Planner:
    """A registered planner: ``plan(PlanInput) -> (slates (S, K), scores (S,))``."""

    plan: Callable[[PlanInput], tuple[np.ndarray, np.ndarray]]
    pairs_only: bool = False


PLANNERS: dict[str, Planner] = {
    "disagreement": Planner(disagreement, pairs_only=True),
    "regret": Planner(regret, pairs_only=True),
    "thompson": Planner(thompson),
}
"""Planners by name."""

ACQUISITIONS: tuple[str, ...] = (*SCORES, *PLANNERS)
"""Every acquisition name: the score acquisitions, then the planners."""

