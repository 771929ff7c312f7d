"""Kinds of question a person can be asked, and what each costs them in seconds.

A :class:`QueryKind` is a query type over a slate of trajectories (a pair, a pair with
"about equal", the best of three, a ranking of three) or a request for a demonstration,
with the seconds of the person's time it takes. :data:`QUERY_KINDS` names them; the env
that chooses among them under a time budget is
:class:`prefgym.envs.query_kinds_env.QueryKindsEnv`.

The default costs are **assumptions, not measurements**: no study we know of times these
kinds of questions side by side on the same clips. They follow one rule — about 3 s to
watch each clip once and 1–3 s to answer, more for answers with more parts — and a
demonstration (driving or steering the robot through a whole episode, with a practice go)
at 30 s. Users with timings from their own study set ``query_costs``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefgym._numerics import logsumexp
from prefgym._validation import is_real
from prefgym.acquisition import mutual_information
from prefgym.beliefs import DEMO_CHUNK_ELEMENTS, Belief, demonstration_log_normalisers
from prefgym.queries import FullRanking, Preference, QueryType, WeakComparison
from prefgym.trajectories import TrajectorySet


@dataclass(frozen=True)
class QueryKind:
    """One kind of question.

    Attributes
    ----------
    name : str
    query_type : QueryType or None
        The question over a slate; None for a demonstration request (the person shows
        their best trajectory of the pool).
    seconds : float
        Default cost in seconds of the person's time (an assumption; see the module).
    """

    name: str
    query_type: QueryType | None
    seconds: float

    @property
    def size(self) -> int:
        """Trajectories shown (K; 0 for a demonstration)."""
        return 0 if self.query_type is None else self.query_type.size


QUERY_KINDS: dict[str, QueryKind] = {kind.name: kind for kind in (
    QueryKind("preference", Preference(2), 6.0),  # two 3 s clips, one click
    QueryKind("weak", WeakComparison(2), 7.0),  # the same, and deciding "about equal"
    QueryKind("best_of_3", Preference(3), 10.0),  # three clips, one click
    QueryKind("ranking_3", FullRanking(3), 13.0),  # three clips, ordering all three
    QueryKind("demonstration", None, 30.0),  # one whole episode shown by the person
)}
"""Every kind by name, in the order the env lists their candidates."""


def demonstration_information(belief: Belief, pool: TrajectorySet) -> float:
    """Mutual information (bits) between a demonstration and w under a linear belief.

    The person demonstrates trajectory i of the pool with ``P(i | w) ∝ exp(β_D·w·φ_i)``
    (:meth:`~prefgym.beliefs.Belief.add_demonstrations`' likelihood): a best-of-N question
    over the whole pool, scored by :func:`~prefgym.acquisition.mutual_information` over
    the (1, M, N) log-likelihoods.
    """
    if not isinstance(belief, Belief):
        raise TypeError(f"belief: a demonstration's information needs a belief over linear "
                        f"weights, got {type(belief).__name__}")
    if not isinstance(pool, TrajectorySet):
        raise TypeError(f"pool: expected a TrajectorySet, got {type(pool).__name__}")
    if pool.dim != belief.dim:
        raise ValueError(f"pool: features have d = {pool.dim}, the belief d = {belief.dim}")
    # The information is a sum over the answers (each trajectory's term ≥ 0): the
    # log-probabilities are made for a few thousand trajectories at a time.
    step = max(1, DEMO_CHUNK_ELEMENTS // belief.num_samples)
    # in one chunk (M·N ≤ 2²⁰, every bundled pool) the normalisers are the logsumexp of the
    # very utilities scored: taken from them, not made a second time
    normalisers = None if step >= len(pool) else demonstration_log_normalisers(
        belief.samples, pool.features, belief.beta_demo)  # (M,)
    total = 0.0
    for start in range(0, len(pool), step):
        scaled = belief.beta_demo * (belief.samples @ pool.features[start:start + step].T)
        if normalisers is None:
            normalisers = logsumexp(scaled)
        log_probs = scaled - normalisers[:, None]  # (M, n)
        total += float(mutual_information(log_probs[None], belief.weights)[0])
    return total


def check_kinds(names: object) -> tuple[QueryKind, ...]:
    """The kinds named in ``names`` (a non-empty sequence of :data:`QUERY_KINDS` keys, no
    repeats), in :data:`QUERY_KINDS` order; else a ValueError/TypeError naming
    ``query_kinds``."""
    if isinstance(names, str) or not hasattr(names, "__iter__"):
        raise TypeError(f"query_kinds: expected a list of kind names, got {names!r}")
    names = list(names)
    unknown = [name for name in names if name not in QUERY_KINDS]
    if unknown or not names or len(set(names)) != len(names):
        raise ValueError(f"query_kinds: expected distinct names among "
                         f"{', '.join(QUERY_KINDS)}, got {names!r}")
    return tuple(kind for name, kind in QUERY_KINDS.items() if name in names)


def check_costs(costs: object, kinds: tuple[QueryKind, ...]) -> np.ndarray:
    """Each kind's cost in seconds, shape (len(kinds),): the defaults, with ``costs`` (a
    dict name → seconds > 0, or None) overriding them."""
    if costs is None:
        costs = {}
    if not isinstance(costs, dict):
        raise TypeError(f"query_costs: expected a dict of kind name → seconds, got {costs!r}")
    names = {kind.name for kind in kinds}
    extra = sorted(set(costs) - names)
    if extra:
        raise ValueError(f"query_costs: {extra} are not among the env's query_kinds "
                         f"{sorted(names)}")
    given = [costs.get(kind.name, kind.seconds) for kind in kinds]
    if not all(is_real(value) for value in given):
        raise TypeError(f"query_costs: expected numbers of seconds, got {costs!r}")
    seconds = np.array(given, dtype=float)
    if not np.all(np.isfinite(seconds)) or np.any(seconds <= 0):
        raise ValueError(f"query_costs: expected finite seconds > 0, got {costs!r}")
    return seconds
