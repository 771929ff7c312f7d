"""Query types: what a person is asked, which answers they may give, and how likely each is.

Every query type turns slate utilities ``u`` (shape ``(..., K)``, with ``u_k = β·w·φ_k``)
into log-probabilities of each response (shape ``(..., R)``), stably for |u| up to 1e4:

- :class:`Preference` — best-of-K (K ≥ 2): ``log P(r) = u_r − logsumexp(u)``; R = K.
- :class:`WeakComparison` — K = 2 with "about equal" allowed (δ > 0, not scaled by β):
  ``log P(first) = −softplus(δ + u_1 − u_0)``, ``log P(second) = −softplus(δ + u_0 − u_1)``,
  ``log P(equal) = log(e^{2δ} − 1) + log P(first) + log P(second)``; R = 3.
- :class:`FullRanking` — Plackett–Luce over all K! orderings (most → least preferred):
  ``log P(σ) = Σ_i [u_{σ_i} − logsumexp(u_{σ_i}, …, u_{σ_{K−1}})]``.

A :class:`Query` is one slate of K trajectories (their indices in a pool and their
features) together with its type. A :class:`Demonstration` is a trajectory a person showed,
modelled as a Boltzmann choice over the whole pool with rationality β_D (see
:meth:`prefgym.beliefs.Belief.add_demonstrations`).
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefgym._numerics import logsumexp, softmax, softplus
from prefgym._validation import (
    as_feature_matrix,
    as_step_features,
    choice,
    is_integer,
    is_real,
    positive_float,
    positive_int,
    renamed,
)
from prefgym.trajectories import TrajectorySet

EQUAL = "equal"
"""The "about equal" answer of a :class:`WeakComparison`."""

_MAX_RANKING_SIZE = 6


def top_two_gaps(values: np.ndarray) -> np.ndarray:
    """How far each slate's best member is above its second best: (..., K) → (...), ≥ 0 —
    what a teacher who skips near-ties compares with its threshold."""
    ordered = np.sort(values, axis=-1)
    return ordered[..., -1] - ordered[..., -2]


def _pair_gap_and_tail(utilities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closed form of a pair's softmax (the hottest loop of the library), in place:
    ``log P(first) = log σ(g) = min(g, 0) − tail``, ``log P(second) = min(−g, 0) − tail``
    with the gap ``g = u_0 − u_1`` and ``tail = log1p(e^{−|g|})``: (..., 2) → two (...)."""
    gap = np.subtract(utilities[..., 0], utilities[..., 1],
                      out=np.empty(utilities.shape[:-1]))
    tail = np.abs(gap, out=np.empty_like(gap))
    np.negative(tail, out=tail)
    np.exp(tail, out=tail)
    np.log1p(tail, out=tail)
    return gap, tail


def _sigmoid(values: np.ndarray) -> np.ndarray:
    """``1 / (1 + e^{−x})`` without overflow, elementwise."""
    return np.exp(-np.logaddexp(0.0, -values))


class QueryType(ABC):
    """A kind of question over a slate of ``size`` trajectories.

    Subclasses define the response set and the softmax-family likelihood.
    """

    name: str = ""

    def __init__(self, size: int) -> None:
        self.size = positive_int(size, "size", minimum=2)

    @property
    @abstractmethod
    def responses(self) -> list[Any]:
        """The answers a person may give, in response-index order (length R)."""

    @property
    def num_responses(self) -> int:
        """Number of possible answers R."""
        return len(self.responses)

    @property
    def max_bits(self) -> float:
        """``log2 R``: the most information one answer can carry, in bits."""
        return math.log2(self.num_responses)

    @abstractmethod
    def log_likelihoods(self, utilities: np.ndarray, delta: float = 1.0) -> np.ndarray:
        """Log-probability of every response.

        Parameters
        ----------
        utilities : ndarray, shape (..., K)
            ``β·w·φ_k`` for each slate member.
        delta : float
            Indifference margin δ > 0 (used by :class:`WeakComparison` only).

        Returns
        -------
        ndarray, shape (..., R)
            Log-probabilities; ``exp`` sums to 1 over the last axis.
        """

    def chosen_log_likelihoods(self, utilities: np.ndarray, responses: np.ndarray,
                               delta: float = 1.0) -> np.ndarray:
        """Log-probability of the given response of each slate: utilities (..., K) and
        response indices broadcastable to (...) → (...) (:meth:`log_likelihoods`, picked)."""
        responses = self._checked_responses(responses)
        log_p = self.log_likelihoods(utilities, delta)
        chosen = np.broadcast_to(responses, log_p.shape[:-1])
        # picked from the flat array: take_along_axis is 3x slower on these small blocks
        picks = np.arange(chosen.size).reshape(chosen.shape) * log_p.shape[-1] + chosen
        return log_p.reshape(-1)[picks]

    @abstractmethod
    def log_likelihood_derivatives(self, utilities: np.ndarray, responses: np.ndarray,
                                   delta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Gradient and Hessian of ``log P(response | u)`` with respect to the utilities.

        What beliefs that fit a function to the answers (the Gaussian-process belief's
        Laplace approximation, the ensemble's training) need; every query type's
        log-likelihood is concave in ``u``, so the Hessian is negative semi-definite.

        Parameters
        ----------
        utilities : ndarray, shape (..., K)
        responses : ndarray of int, shape (...)
            Response indices.
        delta : float

        Returns
        -------
        gradient : ndarray, shape (..., K)
        hessian : ndarray, shape (..., K, K)
        """

    def _checked_responses(self, responses: Any) -> np.ndarray:
        """``responses`` as response indices in 0..R−1, or a ValueError naming them (an
        index past R read another slate's entry, −1 the last answer's)."""
        indices = np.asarray(responses)
        if indices.size and (not np.issubdtype(indices.dtype, np.integer)
                             or indices.min() < 0 or indices.max() >= self.num_responses):
            raise ValueError(f"responses: expected response indices in "
                             f"0..{self.num_responses - 1}, got {indices.ravel()[:8].tolist()}")
        return indices

    @abstractmethod
    def response_index(self, answer: Any) -> int:
        """Validate ``answer`` and return its index in :attr:`responses`."""

    def answer(self, index: int) -> Any:
        """The answer with response index ``index`` (0 … R − 1)."""
        if not is_integer(index) or not 0 <= index < self.num_responses:  # −1: the last one
            raise ValueError(f"index: expected a response index in 0..{self.num_responses - 1}, "
                             f"got {index!r}")
        return self.responses[index]

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.size == other.size  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.size))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(size={self.size})"


def _softmax_stage_derivatives(utilities: np.ndarray, chosen: np.ndarray,
                               members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of ``Σ_i [u_{chosen_i} − logsumexp(u over members_i)]`` (a sum of
    softmax choices, each among a subset of the slate).

    utilities (..., K), chosen (..., S) slate positions, members (..., S, K) 0/1 →
    gradient (..., K), hessian (..., K, K).
    """
    masked = np.where(members > 0, utilities[..., None, :], -np.inf)  # (..., S, K)
    shares = softmax(masked)  # each stage's softmax, 0 outside it
    size = utilities.shape[-1]
    picked = (chosen[..., None] == np.arange(size)).astype(np.float64)  # (..., S, K)
    gradient = (picked - shares).sum(axis=-2)
    hessian = np.einsum("...sk,...sl->...kl", shares, shares)
    hessian -= np.einsum("...sk,kl->...kl", shares, np.eye(size))
    return gradient, hessian


class Preference(QueryType):
    """Best-of-K: "which of these K trajectories is best?"; the answer is a slate position.

    Parameters
    ----------
    size : int
        K ≥ 2 (2 is the classic "A or B?").
    """

    name = "preference"

    def __init__(self, size: int = 2) -> None:
        super().__init__(size)

    @property
    def responses(self) -> list[int]:
        return list(range(self.size))

    def log_likelihoods(self, utilities: np.ndarray, delta: float = 1.0) -> np.ndarray:
        u = np.asarray(utilities, dtype=np.float64)
        if u.shape[-1] != 2:
            return u - logsumexp(u)[..., None]
        gap, tail = _pair_gap_and_tail(u)
        out = np.empty(gap.shape + (2,))
        np.subtract(np.minimum(gap, 0.0), tail, out=out[..., 0])
        np.negative(gap, out=gap)  # exact −inf for an infinitely worse member, never NaN
        np.subtract(np.minimum(gap, 0.0, out=gap), tail, out=out[..., 1])
        return out

    def chosen_log_likelihoods(self, utilities: np.ndarray, responses: np.ndarray,
                               delta: float = 1.0) -> np.ndarray:
        u = np.asarray(utilities, dtype=np.float64)
        if u.shape[-1] != 2:
            return super().chosen_log_likelihoods(u, responses, delta)
        responses = self._checked_responses(responses)
        gap, tail = _pair_gap_and_tail(u)  # only the chosen column, the same operations
        signed = np.where(np.broadcast_to(responses, gap.shape) == 0, gap, -gap)
        return np.subtract(np.minimum(signed, 0.0, out=signed), tail, out=signed)

    def log_likelihood_derivatives(self, utilities: np.ndarray, responses: np.ndarray,
                                   delta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        u = np.asarray(utilities, dtype=np.float64)
        chosen = self._checked_responses(responses)[..., None]
        return _softmax_stage_derivatives(u, chosen, np.ones(u.shape[:-1] + (1, self.size)))

    def response_index(self, answer: Any) -> int:
        if not is_integer(answer) or not 0 <= answer < self.size:
            raise ValueError(
                f"answer: expected the slate position of the preferred trajectory, an integer "
                f"in 0..{self.size - 1}, got {answer!r}"
            )
        return int(answer)


class WeakComparison(QueryType):
    """"A, B, or about equal?" over a pair; answers are 0, 1 or :data:`EQUAL`."""

    name = "weak"

    def __init__(self, size: int = 2) -> None:
        if not is_real(size):  # an array: "truth value ... is ambiguous"; "2" a ValueError
            raise TypeError(f"size: a weak comparison compares exactly 2 trajectories, got "
                            f"{type(size).__name__}")
        if size != 2:
            raise ValueError(f"size: a weak comparison compares exactly 2 trajectories, got {size}")
        super().__init__(2)

    @property
    def responses(self) -> list[Any]:
        return [0, 1, EQUAL]

    def log_likelihoods(self, utilities: np.ndarray, delta: float = 1.0) -> np.ndarray:
        delta = positive_float(delta, "delta")
        u = np.asarray(utilities, dtype=np.float64)
        gap = u[..., 1] - u[..., 0]
        first = -softplus(delta + gap)
        second = -softplus(delta - gap)
        # log(e^{2δ} − 1), without overflow for large δ.
        log_width = 2 * delta + np.log(-np.expm1(-2 * delta))
        return np.stack([first, second, log_width + first + second], axis=-1)

    def log_likelihood_derivatives(self, utilities: np.ndarray, responses: np.ndarray,
                                   delta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        # With g = u_1 − u_0: d/dg log P(first) = −σ(δ + g), d/dg log P(second) = σ(δ − g),
        # "equal" is their sum; the second derivatives are −σ(x)σ(−x) at those points.
        delta = positive_float(delta, "delta")
        u = np.asarray(utilities, dtype=np.float64)
        responses = self._checked_responses(responses)
        gap = u[..., 1] - u[..., 0]
        up, down = delta + gap, delta - gap
        slope = np.where(responses == 1, 0.0, -_sigmoid(up)) + np.where(
            responses == 0, 0.0, _sigmoid(down))
        curve = (np.where(responses == 1, 0.0, -_sigmoid(up) * _sigmoid(-up))
                 + np.where(responses == 0, 0.0, -_sigmoid(down) * _sigmoid(-down)))
        gradient = np.stack([-slope, slope], axis=-1)
        sign = np.array([[1.0, -1.0], [-1.0, 1.0]])
        return gradient, curve[..., None, None] * sign

    def response_index(self, answer: Any) -> int:
        if isinstance(answer, str) and answer == EQUAL:
            return 2
        if is_integer(answer) and 0 <= answer < 2:
            return int(answer)
        raise ValueError(f"answer: expected 0, 1 or {EQUAL!r}, got {answer!r}")


class FullRanking(QueryType):
    """"Rank these K trajectories": the answer is a permutation of slate positions (best first).

    Parameters
    ----------
    size : int
        K in 2..6 (K! possible answers).
    """

    name = "ranking"

    def __init__(self, size: int = 3) -> None:
        super().__init__(size)
        if self.size > _MAX_RANKING_SIZE:
            raise ValueError(
                f"size: full rankings support K ≤ {_MAX_RANKING_SIZE} (K! answers), got {size}"
            )
        self._orders = np.array(list(itertools.permutations(range(self.size))), dtype=np.intp)
        self._index = {tuple(order): i for i, order in enumerate(self._orders.tolist())}
        # Every non-empty subset of slate positions as a bitmask row, and for each ranking
        # the subsets it normalises over: its suffixes {σ_i, …, σ_{K−1}}, i = 0..K−1.
        masks = np.arange(1, 2**self.size)
        self._members = ((masks[:, None] >> np.arange(self.size)) & 1).astype(np.float64)
        bits = 1 << self._orders  # (R, K)
        suffix_masks = np.cumsum(bits[:, ::-1], axis=1)[:, ::-1]
        self._suffixes = suffix_masks - 1  # row index into the subsets

    @property
    def responses(self) -> list[tuple[int, ...]]:
        return [tuple(order) for order in self._orders.tolist()]

    @property
    def subset_members(self) -> np.ndarray:
        """Every non-empty subset of slate positions as a 0/1 row, shape (2^K − 1, K); row
        ``m − 1`` is the subset with bitmask ``m``."""
        return self._members

    @property
    def suffix_subsets(self) -> np.ndarray:
        """For each ranking σ (response order), the rows of :attr:`subset_members` of its
        suffixes {σ_i, …, σ_{K−1}}, i = 0..K−1, shape (R, K)."""
        return self._suffixes

    def log_likelihoods(self, utilities: np.ndarray, delta: float = 1.0) -> np.ndarray:
        # log P(σ) = Σ_k u_k − Σ_i logsumexp(suffix_i(σ)): one logsumexp per subset of the
        # slate (2^K − 1 of them, shared by all K! rankings), as a product with the
        # membership matrix after shifting by the slate maximum.
        u = np.asarray(utilities, dtype=np.float64)
        top = u.max(axis=-1, keepdims=True)
        sums = np.exp(u - top) @ self._members.T  # (..., 2^K − 1)
        # some subset lies > 708 below the maximum: its sum is subnormal (a few bits) or 0
        if np.any(sums < np.finfo(np.float64).tiny):
            return self._exact_log_likelihoods(u)
        subset_lse = np.log(sums) + top
        return u.sum(axis=-1, keepdims=True) - subset_lse[..., self._suffixes].sum(axis=-1)

    def _exact_log_likelihoods(self, u: np.ndarray) -> np.ndarray:
        """The same, with each subset shifted by its own maximum (any |u|)."""
        ordered = u[..., self._orders]  # (..., R, K)
        suffix = np.logaddexp.accumulate(ordered[..., ::-1], axis=-1)[..., ::-1]
        return (ordered - suffix).sum(axis=-1)

    def log_likelihood_derivatives(self, utilities: np.ndarray, responses: np.ndarray,
                                   delta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        # K softmax stages: stage i chooses σ_i among the suffix {σ_i, …, σ_{K−1}}.
        u = np.asarray(utilities, dtype=np.float64)
        responses = self._checked_responses(responses)
        suffixes = self._suffixes[responses]  # (..., K) subset rows
        return _softmax_stage_derivatives(u, self._orders[responses],
                                          self._members[suffixes])

    def response_index(self, answer: Any) -> int:
        if isinstance(answer, str | bytes) or not isinstance(answer, Sequence | np.ndarray):
            raise ValueError(
                f"answer: expected a ranking, a sequence of the {self.size} slate positions "
                f"best first (a permutation of 0..{self.size - 1}), got {answer!r}"
            )
        order = list(answer)
        if not all(is_integer(v) for v in order) or tuple(order) not in self._index:
            raise ValueError(
                f"answer: {order!r} is not a ranking of {self.size} trajectories; expected each "
                f"of 0..{self.size - 1} exactly once, best first"
            )
        return self._index[tuple(int(v) for v in order)]


QUERY_TYPES: dict[str, type[QueryType]] = {
    "preference": Preference,
    "weak": WeakComparison,
    "ranking": FullRanking,
}


def make_query_type(name: str | QueryType, size: int = 2) -> QueryType:
    """A query type from its name (``"preference"``, ``"weak"``, ``"ranking"``) and size K."""
    if isinstance(name, QueryType):
        return name
    kind = QUERY_TYPES[choice(name, "query_type", QUERY_TYPES)]
    try:
        return kind(size)
    except (TypeError, ValueError) as error:  # the query type's own "size" is query_size here
        raise renamed(error, "size", "query_size") from None


@dataclass(frozen=True, eq=False)
class Query:
    """One question: a slate of K trajectories of a given type.

    Attributes
    ----------
    query_type : QueryType
    features : ndarray, shape (K, d)
        Features of the slate members, in slate order.
    slate : tuple of int, optional
        Their indices in the pool the query was drawn from.
    step_features : ndarray, shape (K, T, d), optional
        Per-time-step features of the slate members, when the pool has them.
    """

    query_type: QueryType
    features: np.ndarray
    slate: tuple[int, ...] | None = None
    step_features: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.query_type, QueryType):
            raise TypeError("query_type: expected a QueryType (Preference, WeakComparison, ...)")
        features = as_feature_matrix(self.features, "features")
        if features.shape[0] != self.query_type.size:
            raise ValueError(
                f"features: a {self.query_type!r} needs {self.query_type.size} rows, "
                f"got {features.shape[0]}"
            )
        if features is self.features:  # the caller's array: theirs to change, not ours
            features = features.copy()
        features.flags.writeable = False
        object.__setattr__(self, "features", features)
        if self.slate is not None:  # what the optimizer leaves out as asked: one per member
            wanted = f"{features.shape[0]} distinct pool indices ≥ 0, one per row of features"
            try:  # a str or bytes iterates, as letters or small ints
                slate = None if isinstance(self.slate, str | bytes) else tuple(self.slate)
            except TypeError:  # not iterable: "'int' object is not iterable"
                slate = None
            if slate is None or not all(is_integer(i) for i in slate):
                raise TypeError(f"slate: expected {wanted} (integers), got {self.slate!r}")
            if (len(slate) != features.shape[0] or not all(i >= 0 for i in slate)
                    or len(set(slate)) != len(slate)):
                raise ValueError(f"slate: expected {wanted}, got {self.slate!r}")
            object.__setattr__(self, "slate", tuple(int(i) for i in slate))
        if self.step_features is not None:
            object.__setattr__(self, "step_features",
                               as_step_features(self.step_features, *features.shape))

    @classmethod
    def from_pool(
        cls, query_type: QueryType, slate: Sequence[int], pool: TrajectorySet
    ) -> Query:
        """The query asking about trajectories ``slate`` (K distinct indices) of ``pool``."""
        if not isinstance(query_type, QueryType):
            raise TypeError("query_type: expected a QueryType (Preference, WeakComparison, ...)")
        if not isinstance(pool, TrajectorySet):
            raise TypeError("pool: expected a TrajectorySet")
        indices = np.asarray(slate)
        if (indices.ndim != 1 or not np.issubdtype(indices.dtype, np.integer)
                or indices.size != query_type.size):
            raise ValueError(f"slate: expected {query_type.size} trajectory indices, got {slate!r}")
        if np.any(indices < 0) or np.any(indices >= len(pool)):
            raise ValueError(f"slate: indices must lie in 0..{len(pool) - 1}, got {slate!r}")
        if len(set(indices.tolist())) != indices.size:
            raise ValueError(f"slate: a query must not show one trajectory twice, got {slate!r}")
        steps = None if pool.step_features is None else pool.step_features[indices]
        # the pool's rows were checked when it was made: read-only copies of them, without
        # a second pass of __post_init__'s checks (what every env step asks through)
        query = cls.__new__(cls)
        for name, value in (("query_type", query_type), ("features", pool.features[indices]),
                            ("slate", tuple(indices.tolist())), ("step_features", steps)):
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
            object.__setattr__(query, name, value)
        return query

    def __repr__(self) -> str:
        return f"Query({self.query_type!r}, slate={self.slate})"


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A trajectory shown by the person, used to initialise the belief.

    Attributes
    ----------
    features : ndarray, shape (d,)
        Features of the demonstrated trajectory.
    index : int, optional
        Its index in the pool, when it came from one.
    """

    features: np.ndarray
    index: int | None = None

    def __post_init__(self) -> None:
        features = as_feature_matrix(np.atleast_2d(self.features), "features")
        if features.shape[0] != 1:
            raise ValueError(f"features: expected one feature vector (d,), got {features.shape}")
        features = features[0].copy()  # as a Query's: the caller's array stays theirs
        features.flags.writeable = False
        object.__setattr__(self, "features", features)
        if self.index is not None and not is_integer(self.index):  # "a" was a ValueError
            raise TypeError(f"index: expected the trajectory's index in its pool (an integer "
                            f"≥ 0) or None, got {type(self.index).__name__}")
        if self.index is not None and self.index < 0:
            raise ValueError(f"index: expected the trajectory's index in its pool (an integer "
                             f"≥ 0) or None, got {self.index!r}")
