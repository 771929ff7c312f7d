"""Simulated people: who answers the queries in benchmarks and environments.

Anyone who answers is a :class:`User`: an object with ``respond(query, rng)``, and, when
they have them, true reward ``weights`` (for alignment) and ``demonstrate(pool, rng, num)``.

- :class:`SoftmaxUser` answers exactly as the likelihood model says (β, δ, β_D), from its
  true reward :meth:`SoftmaxUser.reward` — linear, ``w*·φ``; a subclass that overrides
  ``reward`` answers and demonstrates by its own reward.
- :class:`FunctionUser` is a softmax person with any reward, a function of the features
  (a GP draw, a hand-written non-linear reward: see :mod:`prefgym.people`); it has no
  ``weights`` (None), so alignment does not apply to it.
- :class:`NoisyTeacher` adds the systematic irrationalities benchmarks need (after B-Pref):
  mistakes, skipping ("can't tell"), an "equal" threshold and myopic discounting.
- :class:`RecordedUser` gives answers someone already gave, in order (replaying a session).
- :class:`prefgym.human.HumanUser` asks a real person at the terminal.

Every draw takes a ``numpy.random.Generator``.
"""

from __future__ import annotations

import inspect
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.special import softmax

from prefgym._validation import (
    as_feature_rows,
    as_generator,
    as_unit_vector,
    is_integer,
    is_real,
    non_negative_float,
    positive_float,
    positive_int,
    probability,
)
from prefgym.queries import (
    EQUAL,
    Demonstration,
    Query,
    QueryType,
    WeakComparison,
    top_two_gaps,
)
from prefgym.trajectories import TrajectorySet


def answer_probabilities(query_type: QueryType, rewards: np.ndarray, beta: float,
                         delta: float) -> np.ndarray:
    """The softmax person's probability of every answer: rewards ``w*·φ`` (..., K) →
    (..., R) (β scales the rewards, δ is the weak-comparison margin)."""
    with np.errstate(over="ignore"):
        utilities = beta * rewards
    if not np.all(np.isfinite(utilities)):  # inf − inf: NaN answers, drawn as answer 0
        raise ValueError(f"beta: β·reward overflows (β = {beta:g}, rewards up to "
                         f"{np.max(np.abs(rewards)):g}); expected a finite product")
    return np.exp(query_type.log_likelihoods(utilities, delta))


def draw_answers(probabilities: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """Answer indices drawn from ``probabilities`` (..., R) with one uniform each (...,):
    the first answer whose normalised cdf exceeds the uniform — exactly what
    ``Generator.choice(R, p=probabilities / sum)`` draws from its ``random()``."""
    cdf = np.cumsum(probabilities / probabilities.sum(axis=-1, keepdims=True), axis=-1)
    cdf /= cdf[..., -1:]
    return np.sum(cdf <= uniforms[..., None], axis=-1)


@runtime_checkable
class User(Protocol):
    """Whoever answers queries: ``respond(query, rng)`` returns an answer of
    ``query.query_type`` (or None for "can't tell"). Optional: ``weights`` (d,), the true
    reward weights, and ``demonstrate(pool, rng, num)``."""

    def respond(self, query: Query, rng: np.random.Generator) -> Any:
        """The answer to ``query``, in the form of ``query.query_type.responses``, or None
        for "can't tell"."""


class SoftmaxUser:
    """A simulated person with linear reward ``w · φ`` who answers by the softmax model.

    Parameters
    ----------
    weights : array_like, shape (d,)
        True reward weights w* (rescaled to unit length).
    beta : float
        Rationality β > 0 for comparisons and rankings (larger = less noisy).
    delta : float
        Indifference margin δ > 0 for weak comparisons.
    beta_demo : float
        Rationality β_D > 0 for demonstrations.
    """

    def __init__(
        self, weights: Any, beta: float = 1.0, delta: float = 1.0, beta_demo: float = 1.0
    ) -> None:
        self.weights = as_unit_vector(weights, "weights")
        self.beta = positive_float(beta, "beta")
        self.delta = positive_float(delta, "delta")
        self.beta_demo = positive_float(beta_demo, "beta_demo")

    @property
    def dim(self) -> int:
        """Feature dimension d."""
        return self.weights.shape[0]

    def _check_dim(self, dim: int, name: str, what: str) -> None:
        if self.dim is not None and dim != self.dim:
            raise ValueError(f"{name}: {what} have d = {dim}, the user's reward takes "
                             f"d = {self.dim}")

    def _check(self, query: Query) -> None:
        if not isinstance(query, Query):
            raise TypeError("query: expected a prefgym.Query")
        self._check_dim(query.features.shape[1], "query", "its features")

    def reward(self, features: Any) -> np.ndarray:
        """The person's true reward of each feature row: (..., d) → (...); here ``w*·φ``.

        Subclasses override this one method to change who the person is:
        :meth:`rewards`, :meth:`respond` and :meth:`demonstrate` all read it.
        """
        features = as_feature_rows(features)
        self._check_dim(features.shape[-1], "features", "the rows")
        return features @ self.weights

    def rewards(self, query: Query) -> np.ndarray:
        """The person's reward :meth:`reward` of each slate member, shape (K,)."""
        return self.reward(query.features)

    def response_probabilities(self, query: Query) -> np.ndarray:
        """Probability of every answer in ``query.query_type.responses``, shape (R,)."""
        self._check(query)
        return answer_probabilities(query.query_type, self.rewards(query), self.beta, self.delta)

    def _sample(self, probabilities: np.ndarray, rng: np.random.Generator) -> int:
        return int(draw_answers(probabilities, np.array(rng.random())))

    def respond(self, query: Query, rng: Any = None) -> Any:
        """Draw an answer to ``query`` (see ``query.query_type.responses`` for the forms)."""
        rng = as_generator(rng)
        probabilities = self.response_probabilities(query)
        return query.query_type.answer(self._sample(probabilities, rng))

    def draw_responses(self, query_type: QueryType, features: np.ndarray,
                       rng: np.random.Generator) -> np.ndarray:
        """Answers to n slates of one type at once, as response indices (n,): features
        (n, K, d). The softmax draws :meth:`respond` makes one by one, from the same
        uniforms (one ``rng.random()`` per slate, in order)."""
        if not isinstance(query_type, QueryType):
            raise TypeError(f"query_type: expected a QueryType, got {type(query_type).__name__}")
        features = as_feature_rows(features, self.dim)
        if features.ndim != 3 or features.shape[1] != query_type.size:
            raise ValueError(f"features: expected slates of shape (n, {query_type.size}, d), "
                             f"got {features.shape}")
        rng = as_generator(rng)
        probabilities = answer_probabilities(query_type, self.reward(features), self.beta,
                                             self.delta)
        return draw_answers(probabilities, rng.random(len(features)))

    def demonstrate(
        self, pool: TrajectorySet, rng: Any = None, num: int = 1
    ) -> list[Demonstration]:
        """Draw ``num`` demonstrations from the pool, ``P(ξ) ∝ exp(β_D·R(φ(ξ)))`` with
        ``R`` = :meth:`reward`."""
        if not isinstance(pool, TrajectorySet):
            raise TypeError("pool: expected a TrajectorySet")
        self._check_dim(pool.dim, "pool", "its features")
        num = positive_int(num, "num", minimum=0)
        rng = as_generator(rng)
        probabilities = softmax(self.beta_demo * self.reward(pool.features))
        chosen = rng.choice(len(pool), size=num, p=probabilities)
        return [Demonstration(pool.features[i], int(i)) for i in chosen]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(d={self.dim}, beta={self.beta}, delta={self.delta})"


RewardFunction = Callable[[np.ndarray], np.ndarray]
"""A person's reward as a function: feature rows (n, d) → rewards (n,)."""


class FunctionUser(SoftmaxUser):
    """A simulated person with any reward ``R(φ)`` who answers by the softmax model.

    Answers are drawn exactly as :class:`SoftmaxUser` draws them, with ``β·R(φ)`` in place
    of ``β·w*·φ`` (:func:`answer_probabilities`, :func:`draw_answers`); demonstrations
    follow ``P(ξ) ∝ exp(β_D·R(φ(ξ)))``.

    Parameters
    ----------
    reward_fn : callable
        The true reward: feature rows, an ndarray of shape (n, d), → a finite float array
        of shape (n,). It is called once per :meth:`reward` call, with every row at once.
    beta, delta, beta_demo : float
        As for :class:`SoftmaxUser`.
    dim : int, optional
        The feature dimension d ``reward_fn`` takes; when given, queries, pools and feature
        rows with another d are refused (ValueError), as :class:`SoftmaxUser` refuses them.
    name : str, optional
        What to call the person in its repr (e.g. ``"gp"``).

    Attributes
    ----------
    weights : None
        The person has no weight vector: alignment metrics do not apply (use the ranking
        metrics of :mod:`prefgym.metrics` with :meth:`reward` of the pool instead).
    """

    def __init__(
        self,
        reward_fn: RewardFunction,
        beta: float = 1.0,
        delta: float = 1.0,
        beta_demo: float = 1.0,
        *,
        dim: int | None = None,
        name: str | None = None,
    ) -> None:
        if not callable(reward_fn):
            raise TypeError("reward_fn: expected a callable from features (n, d) to "
                            f"rewards (n,), got {type(reward_fn).__name__}")
        if name is not None and not isinstance(name, str):
            raise TypeError(f"name: expected a str or None, got {type(name).__name__}")
        self._dim = None if dim is None else positive_int(dim, "dim")
        self.beta = positive_float(beta, "beta")
        self.delta = positive_float(delta, "delta")
        self.beta_demo = positive_float(beta_demo, "beta_demo")
        self.reward_fn = reward_fn
        self.name = name
        self.weights = None

    @property
    def dim(self) -> int | None:
        """Feature dimension d the reward takes, or None when it was not given."""
        return self._dim

    def reward(self, features: Any) -> np.ndarray:
        """``reward_fn`` of each feature row: (..., d) → (...), one call with (n, d)."""
        features = as_feature_rows(features)
        self._check_dim(features.shape[-1], "features", "the rows")
        rows = features.reshape(-1, features.shape[-1])
        values = self.reward_fn(rows)
        if np.iscomplexobj(values):
            raise ValueError("reward_fn: expected it to return real numbers, got complex ones")
        try:
            values = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError("reward_fn: expected it to return a float array of shape "
                             f"({len(rows)},), got {type(values).__name__}") from error
        if values.shape != (len(rows),):
            raise ValueError(f"reward_fn: expected it to return shape ({len(rows)},) for "
                             f"{len(rows)} feature rows, got {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError("reward_fn: returned NaN or infinite rewards")
        return values.reshape(features.shape[:-1])

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name is not None else ""
        return (f"{type(self).__name__}({label}d={self.dim}, beta={self.beta}, "
                f"delta={self.delta})")


class NoisyTeacher(SoftmaxUser):
    """A :class:`SoftmaxUser` with the scripted irrationalities of B-Pref-style benchmarks.

    Applied in this order to each query:

    1. **skip** — if every slate member's reward ``w*·φ`` is below ``skip_below``, or the
       two best rewards of the slate differ by less than ``skip_ties`` (a near-tie), the
       teacher can't tell and answers ``None`` (no update should be made).
    2. **equal** — for a pair whose rewards differ by less than ``equal_threshold``, a weak
       comparison is answered :data:`~prefgym.queries.EQUAL` and a strict one by a coin flip.
    3. otherwise the softmax answer, which with probability ``mistake_rate + fatigue · t``
       (fatigue never takes it above 0.5; t: the questions put to this teacher before,
       skipped ones included — watching the clips is what tires) is replaced by a
       uniformly drawn *other* answer.

    :meth:`response_probabilities` gives the distribution of these answers now (at the
    current mistake rate).

    With ``fatigue`` > 0 the teacher is stateful: make a fresh one for every episode (the
    env and :func:`prefgym.people.make_person` do).

    With ``myopic_discount`` γ < 1 and per-step features on the query, rewards weigh step t
    of a T-step trajectory by ``γ^(T−1−t)`` (recent steps count most).

    Parameters
    ----------
    weights, beta, delta, beta_demo
        As for :class:`SoftmaxUser`.
    mistake_rate : float in [0, 1)
    skip_below : float or None
        Reward level under which a whole slate is skipped; None never skips.
    skip_ties : float ≥ 0
        Reward gap between a slate's two best members under which it is skipped (0: never).
    fatigue : float ≥ 0
        Growth of the mistake rate per question put to the teacher.
    equal_threshold : float ≥ 0
    myopic_discount : float in (0, 1]
    """

    #: The mistake rate a tiring teacher never exceeds (half its answers wrong).
    MAX_MISTAKE_RATE = 0.5

    def __init__(
        self,
        weights: Any,
        beta: float = 1.0,
        delta: float = 1.0,
        beta_demo: float = 1.0,
        *,
        mistake_rate: float = 0.0,
        skip_below: float | None = None,
        skip_ties: float = 0.0,
        fatigue: float = 0.0,
        equal_threshold: float = 0.0,
        myopic_discount: float = 1.0,
    ) -> None:
        super().__init__(weights, beta, delta, beta_demo)
        self.mistake_rate = probability(mistake_rate, "mistake_rate")
        if skip_below is not None:
            if not is_real(skip_below):  # "a" was a ValueError, as inf
                raise TypeError(f"skip_below: expected a finite number or None, got "
                                f"{type(skip_below).__name__}")
            if not np.isfinite(skip_below):
                raise ValueError(f"skip_below: expected a finite number or None, got "
                                 f"{skip_below!r}")
            skip_below = float(skip_below)
        self.skip_below = skip_below
        self.skip_ties = non_negative_float(skip_ties, "skip_ties")
        self.fatigue = non_negative_float(fatigue, "fatigue")
        self.questions = 0
        """Questions put to this teacher so far (skipped ones too): what ``fatigue`` grows
        with."""
        self.equal_threshold = non_negative_float(equal_threshold, "equal_threshold")
        self.myopic_discount = positive_float(myopic_discount, "myopic_discount")
        if self.myopic_discount > 1:  # said [0, 1] though 0 is refused
            raise ValueError(f"myopic_discount: expected a number in (0, 1], got "
                             f"{self.myopic_discount}")

    def rewards(self, query: Query) -> np.ndarray:
        steps = query.step_features
        if self.myopic_discount == 1.0 or steps is None:
            return super().rewards(query)
        horizon = steps.shape[1]
        discount = self.myopic_discount ** np.arange(horizon - 1, -1, -1)
        return np.einsum("ktd,d,t->k", steps, self.weights, discount)

    @property
    def current_mistake_rate(self) -> float:
        """The mistake rate of the next answer: ``mistake_rate + fatigue · questions``,
        at most :attr:`MAX_MISTAKE_RATE` (never lowered below ``mistake_rate``)."""
        tired = self.mistake_rate + self.fatigue * self.questions
        return max(self.mistake_rate, min(tired, self.MAX_MISTAKE_RATE))

    def _skips(self, rewards: np.ndarray) -> bool:
        """Rule 1: a slate (rewards (K,)) all below ``skip_below``, or a near-tie."""
        return bool((self.skip_below is not None and np.all(rewards < self.skip_below))
                    or top_two_gaps(rewards) < self.skip_ties)

    def _about_equal(self, kind: QueryType, rewards: np.ndarray) -> bool:
        """Rule 2: a pair whose rewards differ by less than ``equal_threshold``."""
        return kind.size == 2 and abs(rewards[0] - rewards[1]) < self.equal_threshold

    def response_probabilities(self, query: Query) -> np.ndarray:
        """Probability of every answer in ``query.query_type.responses`` that :meth:`respond`
        gives now, shape (R,): the softmax ``p`` with mistakes at the current rate m,
        ``(1 − m)·p + m·(1 − p)/(R − 1)``; the equal rule's answer; all zeros for a query it
        skips (it answers None)."""
        self._check(query)
        rewards = self.rewards(query)
        kind = query.query_type
        if self._skips(rewards):
            return np.zeros(kind.num_responses)
        if self._about_equal(kind, rewards):
            if isinstance(kind, WeakComparison):
                return np.eye(kind.num_responses)[kind.response_index(EQUAL)]
            return np.array([0.5, 0.5])
        softmax = answer_probabilities(kind, rewards, self.beta, self.delta)
        mistakes = self.current_mistake_rate
        return (1 - mistakes) * softmax + mistakes * (1 - softmax) / (kind.num_responses - 1)

    def draw_responses(self, query_type: QueryType, features: np.ndarray,
                       rng: np.random.Generator) -> np.ndarray:
        """Not for a teacher: its answers skip (no index), tire and err one by one, and the
        inherited softmax draw had none of that; ask with :meth:`respond`."""
        raise NotImplementedError("draw_responses: a NoisyTeacher answers one query at a "
                                  "time (it skips, tires and errs); use respond")

    def respond(self, query: Query, rng: Any = None) -> Any:
        rng = as_generator(rng)
        self._check(query)
        rewards = self.rewards(query)
        kind = query.query_type
        mistake_rate = self.current_mistake_rate
        self.questions += 1
        if self._skips(rewards):
            return None
        if self._about_equal(kind, rewards):
            if isinstance(kind, WeakComparison):
                return EQUAL
            return kind.answer(int(rng.integers(2)))
        index = self._sample(answer_probabilities(kind, rewards, self.beta, self.delta), rng)
        if mistake_rate > 0 and rng.random() < mistake_rate:
            others = [r for r in range(kind.num_responses) if r != index]
            index = others[int(rng.integers(len(others)))]
        return kind.answer(index)


def check_teacher(options: dict[str, Any]) -> None:
    """A ValueError/TypeError naming ``teacher`` unless ``options`` are valid keyword
    arguments of :class:`NoisyTeacher` (its options after ``beta_demo``)."""
    names = [name for name, parameter in inspect.signature(NoisyTeacher).parameters.items()
             if parameter.kind is inspect.Parameter.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise ValueError(f"teacher: unknown NoisyTeacher option(s) {unknown}; expected some "
                         f"of {', '.join(names)}")
    try:
        NoisyTeacher(np.ones(1), **options)
    except (TypeError, ValueError) as error:
        raise type(error)(f"teacher: {error}") from None


TIRING_TEACHER: dict[str, float] = {"skip_ties": 0.5, "fatigue": 0.01}
"""The :class:`NoisyTeacher` of ``prefgym/TiringTeacher-v0`` (an assumption, not a
measurement): a linear person who skips pairs whose rewards differ by less than 0.5 (about
one pair in four of an N(0, I) pool with unit w*) and whose mistake rate grows by 0.01 per
question, from 0 to 0.29 at the 30th."""


class RecordedUser:
    """Answers that were given before, handed out in order (to replay a session exactly).

    Parameters
    ----------
    answers : iterable of (slate, answer)
        The slate each answer was given to (pool indices, in the order asked) and the answer.

    ``respond`` refuses, with a ValueError naming both slates, a query other than the one
    the next answer was given to; :meth:`add` queues more answers.
    """

    def __init__(self, answers: Iterable[tuple[Any, Any]] = ()) -> None:
        self._answers: deque[tuple[tuple[int, ...], Any]] = deque()
        if isinstance(answers, str | bytes | Mapping) or not hasattr(answers, "__iter__"):
            raise TypeError(f"answers: expected (slate, answer) pairs, got "
                            f"{type(answers).__name__}")
        for number, pair in enumerate(answers):
            if isinstance(pair, str | bytes) or not hasattr(pair, "__len__") or len(pair) != 2:
                raise TypeError(f"answers: expected (slate, answer) pairs, got {pair!r} at "
                                f"{number}")
            self.add(*pair)

    def add(self, slate: Any, answer: Any) -> None:
        """Queue ``answer``, given to ``slate`` (pool indices)."""
        if isinstance(slate, str | bytes) or not hasattr(slate, "__iter__"):
            raise TypeError(f"slate: expected the pool indices of the slate, got {slate!r}")
        members = list(slate)
        if not all(is_integer(i) for i in members):
            raise TypeError(f"slate: expected integer pool indices, got {members!r}")
        self._answers.append((tuple(int(i) for i in members), answer))

    @property
    def pending(self) -> int:
        """Answers not handed out yet."""
        return len(self._answers)

    def clear(self) -> None:
        """Forget the answers not handed out."""
        self._answers.clear()

    def respond(self, query: Query, rng: Any = None) -> Any:
        """The next recorded answer (``rng`` is not used); a ValueError when none is left
        or it was given to another slate than ``query.slate``."""
        if not isinstance(query, Query):
            raise TypeError(f"query: expected a Query, got {type(query).__name__}")
        if not self._answers:
            raise ValueError(f"query: no recorded answer is left for slate {query.slate}")
        slate, answer = self._answers[0]
        if query.slate != slate:
            raise ValueError(f"query: asked slate {query.slate}, but the next recorded answer "
                             f"was given to slate {slate}")
        self._answers.popleft()
        return answer

    def __repr__(self) -> str:
        return f"RecordedUser(pending={self.pending})"
