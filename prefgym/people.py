"""Simulated people by name, for any pool: linear, GP-drawn and hand-written non-linear rewards.

:func:`make_person` builds the person called ``name`` for a pool, drawing whatever is random
about them from ``rng``; :data:`PEOPLE` lists every name, :func:`people_for` the names that
fit a given pool, :func:`check_person` refuses one that does not (before anything is drawn).
See ``docs/people.md`` for the formulas.

- ``"linear"`` — :class:`~prefgym.users.SoftmaxUser` with weights drawn uniformly on the unit
  sphere (exactly ``sample_unit_sphere(1, d, rng)[0]``, the env's draw), or ``true_weights``.
- ``"gp"`` — a smooth random function of the features, drawn from a Gaussian process with an
  RBF kernel (lengthscale half the pool's median distance) by random Fourier features.
- ``"gp_smooth"`` — the same draw at the full median distance: smoother, closer to linear.
- ``"driver_speed_band"`` (domain ``"driver"``) — a speed band, weaving penalised only near
  other cars, collisions and leaving the road.
- ``"mountaincar_height"`` (domain ``"mountaincar"``) — only the climb past a point near the
  goal flag counts, plus a small liking for speed.

**Scale.** Every non-linear person's reward is centred on the pool and rescaled so its
standard deviation over the pool equals that of a typical linear person on the same pool,
:func:`linear_spread` ``= sqrt(trace(cov Φ) / d)`` (for w uniform on the unit sphere
``E[w wᵀ] = I/d``, so ``E_w Var(Φ·w) = trace(cov Φ)/d``; 1 on a standardised pool). So β means
the same answer noise for every person. The scale is fixed when the person is made: the
reward is a function of the features, defined at any feature vector, not only the pool's.

Domain-specific people are written in the domain's raw physical units: the features are
turned back into them with the pool's metadata (``raw = features·scale + mean``, from
``metadata[i]["pool"]``, as :func:`prefgym.sources.load_pool` pools carry), so they need a
bundled or built pool of their domain.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefgym._validation import (
    as_feature_matrix,
    as_unit_vector,
    as_vector,
    choice,
    positive_float,
)
from prefgym.beliefs import sample_unit_sphere
from prefgym.kernels import FourierFeatures, median_lengthscale
from prefgym.trajectories import TrajectorySet
from prefgym.users import (
    FunctionUser,
    NoisyTeacher,
    RewardFunction,
    SoftmaxUser,
    check_teacher,
)

GP_FEATURES = 1024
"""Random Fourier features of the ``"gp"`` person."""

GP_LENGTHSCALE_FRACTION = 0.5
"""The ``"gp"`` person's RBF lengthscale, as a fraction of the pool's median distance. At the
full median a draw is often nearly linear over the pool (R² of the best linear fit: median
0.61, a quarter of draws above 0.74 on an N(0, I) 1000 × 4 pool; median 0.85 on the bundled
driver pool); at half of it, median 0.28 and at most 0.5 (30 draws)."""


def linear_spread(features: Any) -> float:
    """The standard deviation over the pool of a typical linear person's reward:
    ``sqrt(trace(cov Φ) / d)`` of ``features`` (N, d), population (ddof = 0) covariance."""
    matrix = as_feature_matrix(features, "features")
    return float(np.sqrt(np.mean(np.var(matrix, axis=0))))


# ----------------------------------------------------------------------------- rewards
class _Standardised:
    """``gain·(raw(φ) − offset)``: a reward rescaled once to the pool's linear spread."""

    def __init__(self, raw: RewardFunction, offset: float, gain: float) -> None:
        self.raw, self.offset, self.gain = raw, offset, gain

    def __call__(self, features: np.ndarray) -> np.ndarray:
        return self.gain * (self.raw(features) - self.offset)


def _scaled_to_linear_spread(raw: RewardFunction, pool: TrajectorySet,
                             name: str) -> RewardFunction:
    """``raw`` centred on the pool and scaled so its std over the pool is
    :func:`linear_spread` of the pool."""
    values = raw(pool.features)
    spread = float(np.std(values))
    if not np.isfinite(spread) or spread == 0.0:
        raise ValueError(f"pool: person {name!r} has the same reward for every trajectory "
                         "of this pool; it cannot be scaled to the pool's spread")
    return _Standardised(raw, float(np.mean(values)), linear_spread(pool.features) / spread)


_GP_CHUNK_ROWS = 4096
"""Rows of ψ (n, D) made at once by the ``"gp"`` person: 32 MiB with D = 1024."""


class _GPDraw:
    """``ψ(φ)·θ``: one function drawn from a GP by random Fourier features ψ."""

    def __init__(self, fourier: FourierFeatures, theta: np.ndarray) -> None:
        self.fourier, self.theta = fourier, theta

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """Rows (n, d) → rewards (n,), in chunks of rows (no (n, D) array)."""
        return np.concatenate([self.fourier(features[start:start + _GP_CHUNK_ROWS])
                               @ self.theta
                               for start in range(0, max(1, len(features)), _GP_CHUNK_ROWS)])


class _RawUnitsReward:
    """A reward written in a domain's raw units: the feature rows (n, d) are turned back
    into raw columns ``features·scale + mean`` and handed to :meth:`_raw_reward`."""

    def __init__(self, mean: np.ndarray, scale: np.ndarray) -> None:
        self.mean, self.scale = mean, scale

    def __call__(self, features: np.ndarray) -> np.ndarray:
        raw = features * self.scale + self.mean
        return self._raw_reward(*raw.T)

    def _raw_reward(self, *columns: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class _DriverSpeedBand(_RawUnitsReward):
    """Driver person (see :func:`_driver_speed_band`)."""

    SPEED_UNIT = 2.0  # m/s
    HEADING_UNIT = 0.05  # rad
    COLLISION_COST = 3.0
    OFF_ROAD_COST = 2.0

    def __init__(self, mean: np.ndarray, scale: np.ndarray, band: float) -> None:
        super().__init__(mean, scale)
        self.band = band

    def _raw_reward(self, lane_offset: np.ndarray, speed_error: np.ndarray,
                    heading: np.ndarray, proximity: np.ndarray, collision: np.ndarray,
                    off_road: np.ndarray) -> np.ndarray:
        too_fast_or_slow = np.maximum(speed_error - self.band, 0.0) / self.SPEED_UNIT
        weaving_near_cars = heading / self.HEADING_UNIT * proximity
        return -(np.square(too_fast_or_slow) + weaving_near_cars
                 + self.COLLISION_COST * collision + self.OFF_ROAD_COST * off_road)


class _MountainCarHeight(_RawUnitsReward):
    """MountainCar person (see :func:`_mountaincar_height`)."""

    POSITION_UNIT = 0.05  # track units
    SPEED_WEIGHT = 0.1
    SPEED_UNIT = 0.01  # track units per step

    def __init__(self, mean: np.ndarray, scale: np.ndarray, threshold: float) -> None:
        super().__init__(mean, scale)
        self.threshold = threshold

    def _raw_reward(self, min_position: np.ndarray, max_position: np.ndarray,
                    mean_speed: np.ndarray) -> np.ndarray:
        climb = np.maximum(max_position - self.threshold, 0.0) / self.POSITION_UNIT
        return climb + self.SPEED_WEIGHT * mean_speed / self.SPEED_UNIT


# ----------------------------------------------------------------------------- people
def _linear(pool: TrajectorySet, rng: np.random.Generator, beta: float, delta: float,
            true_weights: np.ndarray | None, teacher: dict[str, Any] | None = None
            ) -> SoftmaxUser:
    """w = ``true_weights``, else uniform on the unit sphere; ``R = w·φ``; a NoisyTeacher
    with those options when ``teacher`` is given (made from the same w, normalised once)."""
    weights = true_weights if true_weights is not None else (
        sample_unit_sphere(1, pool.dim, rng)[0])
    if teacher:
        return NoisyTeacher(weights, beta, delta, **teacher)
    return SoftmaxUser(weights, beta, delta)


def _gp_person(name: str, fraction: float) -> Builder:
    """The builder of a GP-drawn person: ``R(φ) = ψ(φ)·θ``, ψ random Fourier features of an
    RBF kernel with lengthscale ``fraction`` × the pool's median distance, θ ~ N(0, I);
    drawn from ``rng`` (Ω, b, then θ), then scaled to the pool's linear spread."""

    def build(pool: TrajectorySet, rng: np.random.Generator, beta: float, delta: float,
              true_weights: np.ndarray | None) -> SoftmaxUser:
        lengthscale = fraction * median_lengthscale(pool.features)
        fourier = FourierFeatures("rbf", pool.dim, GP_FEATURES, rng, lengthscale=lengthscale)
        draw = _GPDraw(fourier, rng.standard_normal(GP_FEATURES))
        return _function_person(name, draw, pool, beta, delta)

    return build


def _driver_speed_band(pool: TrajectorySet, rng: np.random.Generator, beta: float,
                       delta: float, true_weights: np.ndarray | None) -> SoftmaxUser:
    """Driver, raw units (the features of ``prefgym.sources.domains.driver.features``)::

        R = −[ ((speed_error − b)₊ / 2 m/s)² + (heading / 0.05 rad)·proximity
               + 3·collision + 2·off_road ]

    ``speed_error`` is the mean |speed − 25 m/s|: within the band ``b`` it is free, beyond
    it costs quadratically; ``b`` is drawn per person uniformly in [2.5, 3.5] m/s. Heading
    changes (weaving) cost only near other cars (``proximity`` ~ 1 touching, ~ 0 alone).
    ``collision`` (fraction of the horizon lost to a crash) and ``off_road`` (fraction of
    steps off the road) cost linearly; the lane offset itself does not matter.
    """
    band = float(rng.uniform(2.5, 3.5))
    mean, scale = _raw_units(pool)
    return _function_person("driver_speed_band", _DriverSpeedBand(mean, scale, band), pool,
                            beta, delta)


def _mountaincar_height(pool: TrajectorySet, rng: np.random.Generator, beta: float,
                        delta: float, true_weights: np.ndarray | None) -> SoftmaxUser:
    """MountainCar, raw units (``prefgym.sources.domains.classic.mountaincar_features``)::

        R = (max_position − t)₊ / 0.05 + 0.1 · mean_speed / 0.01

    Only how far up the right hill the car got past ``t`` counts (nothing below it: a car
    that stalls in the valley is as bad as one that nearly made it); ``t`` is drawn per
    person uniformly in [0.44, 0.47] track units, around the goal flag at 0.45 (the right
    wall is at 0.6). A small liking for a lively drive: +0.1 per 0.01 track units/step of
    mean |velocity|. ``min_position`` does not matter.
    """
    threshold = float(rng.uniform(0.44, 0.47))
    mean, scale = _raw_units(pool)
    return _function_person("mountaincar_height", _MountainCarHeight(mean, scale, threshold),
                            pool, beta, delta)


def _function_person(name: str, raw: RewardFunction, pool: TrajectorySet, beta: float,
                     delta: float) -> FunctionUser:
    return FunctionUser(_scaled_to_linear_spread(raw, pool, name), beta, delta,
                        dim=pool.dim, name=name)


Builder = Callable[[TrajectorySet, np.random.Generator, float, float, np.ndarray | None],
                   SoftmaxUser]
"""``build(pool, rng, beta, delta, true_weights)`` → the person."""


@dataclass(frozen=True)
class Person:
    """One entry of :data:`PEOPLE`.

    Attributes
    ----------
    summary : str
        What the person wants, in a line.
    domain : str or None
        The pool domain (``metadata["domain"]``) the person is written for; None for any pool.
    feature_names : tuple of str
        The raw features a domain person reads, in pool column order (empty for any pool).
    build : callable
        ``build(pool, rng, beta, delta, true_weights)`` → the person (use :func:`make_person`).
    """

    summary: str
    domain: str | None
    feature_names: tuple[str, ...]
    build: Builder


PEOPLE: dict[str, Person] = {
    "linear": Person("R = w·φ, w uniform on the unit sphere (or true_weights)", None, (),
                     _linear),
    "gp": Person("a smooth random function of φ drawn from an RBF Gaussian process", None, (),
                 _gp_person("gp", GP_LENGTHSCALE_FRACTION)),
    "gp_smooth": Person("the same at the full median lengthscale: smoother, closer to linear",
                        None, (), _gp_person("gp_smooth", 1.0)),
    "driver_speed_band": Person(
        "speed within a band is free, quadratic beyond; weaving costs near cars; crashes "
        "and leaving the road cost", "driver",
        ("lane_offset", "speed_error", "heading", "proximity", "collision", "off_road"),
        _driver_speed_band),
    "mountaincar_height": Person(
        "only the climb past a point near the goal flag counts, plus a little for speed",
        "mountaincar", ("min_position", "max_position", "mean_speed"), _mountaincar_height),
}
"""Every simulated person by name (see the module docstring and ``docs/people.md``)."""


# ----------------------------------------------------------------------------- pools
def _pool_domain(pool: TrajectorySet) -> str | None:
    """The one ``metadata["domain"]`` all the pool's trajectories share, else None."""
    domains = {record.get("domain") for record in pool.metadata}
    return domains.pop() if len(domains) == 1 else None


def _raw_units(pool: TrajectorySet) -> tuple[np.ndarray, np.ndarray]:
    """The pool's standardisation ``(mean, scale)`` (d,) each, from its metadata."""
    records = [record.get("pool") for record in pool.metadata]
    first = records[0]
    if not isinstance(first, dict) or "mean" not in first or "scale" not in first:
        raise ValueError("pool: its metadata has no 'pool' record with the standardisation "
                         "'mean' and 'scale'; a domain person needs them to read raw units "
                         "(use prefgym.sources.load_pool or build_pool)")
    # the first record's values are checked before the others are compared with them: a NaN
    # shared by every record is not equal to itself, and was reported as a disagreement
    mean = as_vector(first["mean"], "pool (metadata 'pool' mean)", pool.dim)
    scale = as_vector(first["scale"], "pool (metadata 'pool' scale)", pool.dim)
    if any(record is not first and (not isinstance(record, dict)
                                    or not np.array_equal(record.get("mean"), first["mean"])
                                    or not np.array_equal(record.get("scale"), first["scale"]))
           for record in records):
        raise ValueError("pool: its trajectories carry different standardisations "
                         "(metadata 'pool' mean/scale); a domain person needs one")
    if np.any(scale <= 0):
        raise ValueError("pool: its metadata 'pool' scale has a value ≤ 0")
    return mean, scale


def _misfit(name: str, pool: TrajectorySet) -> str | None:
    """Why person ``name`` cannot be made for ``pool`` (a ValueError message), or None."""
    person = PEOPLE[name]
    if person.domain is None:
        return None
    domain = _pool_domain(pool)
    if domain != person.domain:
        found = (f"domain {domain!r}" if domain is not None
                 else "no single domain in its metadata")
        return (f"person: {name!r} is written for domain {person.domain!r}, but the pool "
                f"has {found}")
    if tuple(pool.feature_names) != person.feature_names:
        return (f"pool: person {name!r} reads the features {list(person.feature_names)}, "
                f"the pool has {pool.feature_names}")
    try:
        _raw_units(pool)
    except ValueError as error:
        return str(error)
    return None


def check_person(name: Any, pool: TrajectorySet) -> str:
    """``name`` if :func:`make_person` can make that person for ``pool``.

    Raises
    ------
    ValueError
        An unknown ``name`` (the valid ones are listed), or a domain person on a pool of
        another domain, without its features or without standardisation metadata.
    TypeError
        ``pool`` is not a TrajectorySet.
    """
    choice(name, "person", PEOPLE, what="person")
    if not isinstance(pool, TrajectorySet):
        raise TypeError("pool: expected a TrajectorySet")
    problem = _misfit(name, pool)
    if problem is not None:
        raise ValueError(problem)
    return name


def people_for(pool: TrajectorySet) -> list[str]:
    """The names in :data:`PEOPLE` that :func:`make_person` can make for ``pool``."""
    if not isinstance(pool, TrajectorySet):
        raise TypeError("pool: expected a TrajectorySet")
    return [name for name in PEOPLE if _misfit(name, pool) is None]


def check_person_teacher(name: str, teacher: Any) -> None:
    """A TypeError/ValueError naming ``teacher`` unless it is None, or NoisyTeacher options
    (:func:`~prefgym.users.check_teacher`) for the ``linear`` person: a teacher's reward is
    linear."""
    if teacher is not None and not isinstance(teacher, dict):
        raise TypeError(f"teacher: expected a dict of NoisyTeacher options or None, got "
                        f"{type(teacher).__name__}")
    if teacher:
        if name != "linear":
            raise ValueError(f"teacher: a NoisyTeacher has a linear reward; it cannot be "
                             f"combined with person={name!r}")
        check_teacher(teacher)


def make_person(name: str, pool: TrajectorySet, rng: np.random.Generator, beta: float = 1.0,
                delta: float = 1.0, true_weights: Sequence[float] | np.ndarray | None = None,
                teacher: dict[str, Any] | None = None) -> SoftmaxUser:
    """The simulated person called ``name`` for ``pool``, drawn from ``rng``.

    Parameters
    ----------
    name : str
        A key of :data:`PEOPLE`.
    pool : TrajectorySet
        The pool they will be asked about (its features fix the GP lengthscale and every
        non-linear person's scale; domain people read its raw units from its metadata).
    rng : numpy.random.Generator
        Draws what is random about the person (the linear weights, the GP function, a
        hand-written person's band or threshold).
    beta, delta : float
        Rationality β > 0 and weak-comparison margin δ > 0 of their softmax answers.
    true_weights : array_like, shape (d,), optional
        Only for ``"linear"``: the weights to use instead of a draw (nothing is drawn).
    teacher : dict, optional
        Only for ``"linear"``: :class:`~prefgym.users.NoisyTeacher` options (mistakes,
        skips, ...); the person is then that teacher.

    Returns
    -------
    SoftmaxUser
        A :class:`~prefgym.users.SoftmaxUser` for ``"linear"``, a
        :class:`~prefgym.users.FunctionUser` (``weights`` None) otherwise.

    Raises
    ------
    ValueError
        An unknown ``name`` (the valid ones are listed), a domain person on another
        domain's pool or on a pool without standardisation metadata, ``true_weights`` for a
        person other than ``"linear"`` or of the wrong length.
    """
    check_person(name, pool)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    beta = positive_float(beta, "beta")
    delta = positive_float(delta, "delta")
    weights = None
    if true_weights is not None:
        if name != "linear":
            raise ValueError(f"true_weights: only the 'linear' person has weights, not {name!r}")
        weights = as_vector(true_weights, "true_weights", pool.dim)
        as_unit_vector(weights, "true_weights")  # refuses the zero vector
    check_person_teacher(name, teacher)
    if teacher:
        return _linear(pool, rng, beta, delta, weights, teacher)
    return PEOPLE[name].build(pool, rng, beta, delta, weights)


__all__ = ["GP_FEATURES", "GP_LENGTHSCALE_FRACTION", "PEOPLE", "Person", "check_person",
           "linear_spread", "make_person", "people_for"]
