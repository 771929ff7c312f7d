"""Beliefs over the person's reward: weighted samples, updated by Bayes' rule.

**The contract every belief keeps** — :class:`UtilityBelief` — is what the optimizer, the
acquisitions, the batch methods, the loop core, the env's rewards and candidate observations
and the learned policies use, and all they use:

- ``utilities(features)``: the utility of each trajectory under each sample, (N, d) → (N, M)
  — for a linear belief ``β_m·φ·w_m``; a Gaussian-process or ensemble belief returns M
  function samples at those points. It is the one place utilities are made.
- ``weights``: normalised sample weights π, (M,); ``num_samples`` M;
  ``effective_sample_size``; ``log_density()``, (M,), the unnormalised posterior density at
  each sample (planners weigh sample pairs by it); ``delta``, the weak-comparison margin.
- ``update(query, answer)``, ``history``, ``num_answers``, ``dim`` (feature dimension);
  :func:`predictive_probabilities` follows from ``utilities``.

Linear beliefs (everything here) add the weight samples themselves — ``samples`` (M, d) on
the unit sphere, ``betas``, ``mean``, ``covariance`` — which alignment metrics and the env's
belief summary read. They represent ``p(w | answers, demonstrations) ∝ prior(w) · Π
P(answer | w)``:

- :class:`ParticleBelief` (default) — sequential Monte Carlo: an answer multiplies each
  particle's weight by its likelihood; when the effective sample size falls below a threshold
  the particles are resampled and moved by a few Metropolis–Hastings steps that target the
  full posterior (all particles at once).
- :class:`MCMCBelief` — random-walk Metropolis–Hastings on the sphere, re-run on the whole
  data set after every answer, many chains in parallel started from the previous samples.
  By default its step size follows the posterior's spread; :meth:`MCMCBelief.aprel` gives
  APReL's own settings (proposal ``w + 0.05·N(0, I)``, renormalised; burn-in 200, thin 20,
  100 samples), which mix too slowly for broad posteriors.

The prior is uniform on the sphere unless a ``log_prior`` over (M, d) arrays is given.
With ``learn_beta=True`` the rationality β is sampled jointly with ``w`` (log-uniform prior on
``beta_range``); otherwise every sample uses the fixed ``beta``.

The arithmetic of weighted samples — utilities, answer likelihoods, normalised weights,
mean, covariance, ESS and the resampling test, proposal scale, systematic resampling, one
Metropolis–Hastings step — is written once, as functions over a leading stack axis E: the
beliefs here call them with E = 1, the vector env's
:class:`~prefgym.belief_stack.ParticleStack` with one row per env.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol, runtime_checkable

import numpy as np

from prefgym._numerics import logsumexp, softmax
from prefgym._threads import one_blas_thread
from prefgym._validation import (
    as_feature_matrix,
    as_feature_rows,
    as_generator,
    boolean,
    positive_float,
    positive_int,
    probability,
)
from prefgym.acquisition import predictive
from prefgym.queries import Demonstration, Query, QueryType
from prefgym.trajectories import TrajectorySet

LogPrior = Callable[[np.ndarray], np.ndarray]

BETA_RANGE = (0.1, 10.0)
"""Default bounds of the log-uniform prior on β when it is learned."""

ESS_THRESHOLD = 0.5
"""Default of :class:`ParticleBelief`: resample when the effective sample size drops
below this fraction of M."""

MOVE_STEPS = 5
"""Default of :class:`ParticleBelief`: Metropolis–Hastings moves per particle after each
resampling."""


DEMO_CHUNK_ELEMENTS = 1 << 20
"""Utilities of a demonstration's pool made at once, (m, N) or (M, n): 8 MiB."""


def demonstration_log_normalisers(weights: np.ndarray, pool: np.ndarray,
                                  beta_demo: float) -> np.ndarray:
    """``logsumexp_j β_D·w_m·φ_j`` of each sample over the pool: weights (M, d), pool
    features (N, d) → (M,), a few samples at a time (no (M, N) array for a large pool)."""
    step = max(1, DEMO_CHUNK_ELEMENTS // max(1, len(pool)))
    return np.concatenate([logsumexp(beta_demo * (weights[start:start + step] @ pool.T))
                           for start in range(0, max(1, len(weights)), step)])


def sample_unit_sphere(num: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """``num`` points drawn uniformly on the unit sphere in R^dim, shape (num, dim)."""
    num = positive_int(num, "num", minimum=0)
    dim = positive_int(dim, "dim")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    return _onto_sphere(rng.standard_normal((num, dim)))


def _onto_sphere(points: np.ndarray) -> np.ndarray:
    """``points`` (..., d), each row divided by its length in place (the arithmetic of
    ``np.linalg.norm``, without its overhead), and returned."""
    points /= np.sqrt(np.add.reduce(points * points, axis=-1, keepdims=True))
    return points


def linear_utilities(weights: np.ndarray, betas: np.ndarray, features: np.ndarray) -> np.ndarray:
    """``β_m · φ · w_m`` for every feature row and sample: (M, d), (M,), (..., d) → (..., M)."""
    rows = features.reshape(1, -1, features.shape[-1])
    return stacked_linear_utilities(weights[None], betas[None], rows).reshape(
        *features.shape[:-1], len(weights))


def stacked_linear_utilities(weights: np.ndarray, betas: np.ndarray,
                             features: np.ndarray) -> np.ndarray:
    """:func:`linear_utilities` of E beliefs, each at its own feature rows: weights
    (E, M, d), betas (E, M), features (E, n, d) → (E, n, M) (one product per belief,
    a 2-D one for E = 1)."""
    return np.matmul(features, (weights * betas[..., None]).transpose(0, 2, 1))


def answer_log_likelihoods(query_type: QueryType, weights: np.ndarray, betas: np.ndarray,
                           delta: float, features: np.ndarray,
                           responses: np.ndarray) -> np.ndarray:
    """``log P(responses[e, i] | slate i, sample m)`` of n answers for E beliefs.

    Parameters
    ----------
    query_type : QueryType
    weights : ndarray, shape (E, M, d)
    betas : ndarray, shape (E, M)
    delta : float
    features : ndarray, shape (E, n, K, d)
        The answered slates' features.
    responses : ndarray of int, shape (E, n)

    Returns
    -------
    ndarray, shape (E, M, n)
    """
    count, num, size, dim = features.shape
    utilities = stacked_linear_utilities(weights, betas,
                                         features.reshape(count, num * size, dim))
    utilities = utilities.reshape(count, num, size, -1).transpose(0, 3, 1, 2)  # (E, M, n, K)
    return query_type.chosen_log_likelihoods(utilities, responses[:, None, :], delta)


# ------------------------------------------------------------- weighted samples, stacked
# The arithmetic of weighted samples over a leading stack axis E: a belief calls each
# function with E = 1 and the vector env's ParticleStack (prefgym.belief_stack) with one
# row per env, so the two are one computation and round alike to the last bit.


def row_dots(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Row-by-row dot products (E, d), (E, d) → (E,), rounded as ``left[e] @ right[e]``."""
    return np.matmul(left[:, None, :], right[:, :, None])[:, 0, 0]


def mean_directions(samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Each weighted mean direction Σ π_m w_m, renormalised to unit length (left as it is
    when zero): samples (E, M, d), weights (E, M) → (E, d)."""
    mean = np.matmul(weights[:, None, :], samples)[:, 0]
    norm = np.sqrt(row_dots(mean, mean))[:, None]
    return np.divide(mean, norm, out=mean.copy(), where=norm > 0)


def weighted_covariances(samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Each weighted covariance of the samples: (E, M, d), (E, M) → (E, d, d)."""
    centred = samples - np.matmul(weights[:, None, :], samples)
    return np.matmul((centred * weights[..., None]).transpose(0, 2, 1), centred)


def effective_sample_sizes(weights: np.ndarray) -> np.ndarray:
    """``1 / Σ π_m²`` of each row: (..., M) → (...)."""
    return 1.0 / np.sum(weights**2, axis=-1)


def needs_resampling(weights: np.ndarray, threshold: float) -> np.ndarray:
    """Whether each row's effective sample size is below ``threshold`` × M: (..., M) → (...)."""
    return effective_sample_sizes(weights) < threshold * weights.shape[-1]


def proposal_scales(samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Random-walk steps from each row's spread, ~2.38/√(d−1) × the angular s.d. per axis,
    in [1e-4, 1]: (E, M, d), (E, M) → (E,)."""
    covariances = weighted_covariances(samples, weights)
    spread = np.sqrt(np.maximum(np.trace(covariances, axis1=1, axis2=2), 0.0))
    return np.clip(2.38 * spread / (samples.shape[2] - 1), 1e-4, 1.0)


def systematic_resample(weights: np.ndarray, offsets: np.ndarray,
                        count: int | None = None) -> np.ndarray:
    """Systematic resampling of each row: the indices (E, n) of the particles at positions
    ``(offset + i) / n``, i < n, of the cumulative weights (E, M) (rows summing to 1), one
    offset in [0, 1) per row; n = ``count``, default M."""
    size = weights.shape[1]
    count = size if count is None else count
    cumulative = np.cumsum(weights, axis=1)
    positions = (offsets[:, None] + np.arange(count)) / count
    chosen = np.stack([np.searchsorted(row, places)
                       for row, places in zip(cumulative, positions, strict=True)])
    return chosen.clip(max=size - 1)


def _draw(rngs: np.random.Generator | Sequence[np.random.Generator], method: str,
          shape: tuple[int, ...]) -> np.ndarray:
    """``rng.<method>`` draws of ``shape``: one Generator draws the whole array, a sequence
    of E generators one row each (row e from ``rngs[e]``)."""
    if isinstance(rngs, np.random.Generator):
        return getattr(rngs, method)(shape)
    out = np.empty(shape)
    for rng, row in zip(rngs, out, strict=True):
        getattr(rng, method)(out=row)
    return out


def metropolis_step(
    samples: np.ndarray,
    log_betas: np.ndarray,
    log_target: np.ndarray,
    scales: float | np.ndarray,
    rngs: np.random.Generator | Sequence[np.random.Generator],
    log_posterior: Callable[[np.ndarray, np.ndarray], np.ndarray],
    beta_bounds: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One random-walk Metropolis–Hastings move of every chain, of one set or of E rows.

    The proposal is ``w + scale·N(0, I)``, renormalised (symmetric on the sphere); with
    ``beta_bounds`` log β moves too, by ``0.1·N(0, 1)`` reflected into the bounds. Each
    generator draws its noise, its β noise, then its uniforms.

    Parameters
    ----------
    samples : ndarray, shape (M, d) or (E, M, d)
    log_betas, log_target : ndarray, shape (M,) or (E, M)
        log β of each chain and its log posterior density.
    scales : float, or ndarray of shape (E,)
    rngs : numpy.random.Generator, or a sequence of E (one per row)
    log_posterior : callable
        Samples and log β as above → log posterior densities, shaped as ``log_target``.
    beta_bounds : (low, high) of log β, optional

    Returns
    -------
    samples, log_betas, log_target
        New arrays, the accepted moves applied.
    """
    proposal = _onto_sphere(samples + np.asarray(scales)[..., None, None] * _draw(
        rngs, "standard_normal", samples.shape))
    proposed_betas = log_betas
    if beta_bounds is not None:
        proposed_betas = log_betas + 0.1 * _draw(rngs, "standard_normal", log_betas.shape)
        low, high = beta_bounds
        reflect_low = proposed_betas < low
        proposed_betas[reflect_low] = 2 * low - proposed_betas[reflect_low]
        reflect_high = proposed_betas > high
        proposed_betas[reflect_high] = 2 * high - proposed_betas[reflect_high]
        beyond = (proposed_betas < low) | (proposed_betas > high)  # a step wider than the
        if beyond.any():  # range: fold it in (reflected again and again; still symmetric)
            span = high - low
            folded = np.mod(proposed_betas[beyond] - low, 2 * span)
            proposed_betas[beyond] = low + np.where(folded > span, 2 * span - folded, folded)
    proposed = log_posterior(proposal, proposed_betas)
    with np.errstate(invalid="ignore"):  # −inf − −inf (both outside the prior) rejects
        accept = np.log(_draw(rngs, "random", log_target.shape)) < proposed - log_target
    return (np.where(accept[..., None], proposal, samples),
            np.where(accept, proposed_betas, log_betas), np.where(accept, proposed, log_target))


@runtime_checkable
class UtilityBelief(Protocol):
    """What any belief over the person's reward provides (see the module docstring).

    A Gaussian-process or ensemble belief implements exactly this, and every acquisition,
    batch method, the loop core and the env's candidate observations work with it unchanged.
    """

    dim: int
    num_samples: int
    delta: float

    @property
    def weights(self) -> np.ndarray:
        """Normalised sample weights π, shape (M,)."""

    @property
    def effective_sample_size(self) -> float:
        """``1 / Σ π_m²``."""

    @property
    def history(self) -> list[tuple[Query, Any]]:
        """Every (query, answer) incorporated so far."""

    @property
    def num_answers(self) -> int:
        """Answers incorporated so far."""

    def utilities(self, features: np.ndarray) -> np.ndarray:
        """Utility of each feature row under each sample: (..., d) → (..., M)."""

    def log_density(self) -> np.ndarray:
        """Unnormalised log posterior density at each sample, shape (M,)."""

    def update(self, query: Query, answer: Any) -> None:
        """Condition on ``answer`` to ``query``."""


def check_query(query: Any, dim: int) -> Query:
    """``query``, if it is a :class:`~prefgym.queries.Query` over ``dim`` features; else a
    TypeError / ValueError naming it (what every belief's ``update`` checks first)."""
    if not isinstance(query, Query):
        raise TypeError("query: expected a prefgym.Query")
    if query.features.shape[1] != dim:
        raise ValueError(f"query: features have d = {query.features.shape[1]}, "
                         f"the belief d = {dim}")
    return query


class EquallyWeighted:
    """What beliefs made of M independent, equally weighted samples share — the
    Gaussian-process belief's functions, the ensemble's networks: π = 1/M, an effective
    sample size of M, and the predictive answer probabilities. Needs ``num_samples`` and
    ``dim`` (and ``utilities``, ``delta``)."""

    num_samples: int
    dim: int

    @property
    def weights(self) -> np.ndarray:
        """Equal sample weights 1/M, shape (M,)."""
        return np.full(self.num_samples, 1.0 / self.num_samples)

    @property
    def effective_sample_size(self) -> float:
        """M (the samples are independent and equally weighted)."""
        return float(self.num_samples)

    def response_probabilities(self, query: Query) -> np.ndarray:
        """Predictive probability of each answer under the belief, shape (R,)."""
        return predictive_probabilities(self, check_query(query, self.dim))


def sample_log_likelihoods(belief: Any, query: Query) -> np.ndarray:
    """``log P(answer r | query, sample m)`` under each of the belief's samples, (M, R):
    the query's utilities under every sample through its query type's likelihood (the
    belief is anything with ``utilities`` and ``delta``)."""
    utilities = belief.utilities(query.features).T  # (M, K)
    return query.query_type.log_likelihoods(utilities, belief.delta)


def predictive_probabilities(belief: UtilityBelief, query: Query) -> np.ndarray:
    """``Σ_m π_m P(answer | sample m)`` for every answer of ``query``, shape (R,)."""
    return predictive(sample_log_likelihoods(belief, query)[None], belief.weights)[0]


@contextmanager
def unchanged_on_error(belief: Any, copies: dict[str, Any],
                       restore: Callable[[], None] | None = None) -> Iterator[None]:
    """Put ``belief`` back as it was if the block raises (a fit that fails, a prior that
    gives NaN where the moves went, an interrupt): an answer it failed to take is not half
    taken. Its attributes are put back as they were on entry, with ``copies`` (fresh copies
    of what the block changes in place: the answer store, the history) in their place; its
    generator's state too; then ``restore()`` puts back what lives elsewhere."""
    state, generator = {**belief.__dict__, **copies}, belief.rng.bit_generator.state
    try:
        yield
    except BaseException:
        belief.__dict__.clear()
        belief.__dict__.update(state)
        belief.rng.bit_generator.state = generator
        if restore is not None:
            restore()
        raise


class AnswerGroups:
    """The answers so far, grouped by query type (in order of each type's first answer), with
    each group's arrays stacked for vectorised likelihoods — one store for every belief.

    ``add(kind, response, *arrays)`` records one answer: its response index and the arrays
    the belief keeps per answer, each of one shape within a type (a slate's features (K, d),
    its latent points (K,), bootstrap counts (M,)). ``groups()`` lists ``(kind, responses
    (n,), *arrays stacked (n, ...))`` per type, restacking a type only after it gained one.
    """

    def __init__(self) -> None:
        self._answers: dict[QueryType, list[tuple[int, ...]]] = {}
        self._stacked: dict[QueryType, tuple[np.ndarray, ...]] = {}
        self.num_answers = 0

    def add(self, kind: QueryType, response: int, *arrays: np.ndarray) -> None:
        self._answers.setdefault(kind, []).append((response, *arrays))
        self._stacked.pop(kind, None)
        self.num_answers += 1

    def groups(self) -> list[tuple[Any, ...]]:
        """``(kind, responses (n,), *arrays (n, ...))`` for every type answered so far."""
        for kind, answers in self._answers.items():
            if kind not in self._stacked:
                responses, *arrays = zip(*answers, strict=True)
                self._stacked[kind] = (np.array(responses, dtype=np.intp),
                                       *(np.stack(array) for array in arrays))
        return [(kind, *self._stacked[kind]) for kind in self._answers]

    def copy(self) -> AnswerGroups:
        """An independent store with the same answers (the arrays themselves are shared)."""
        twin = AnswerGroups()
        twin._answers = {kind: list(answers) for kind, answers in self._answers.items()}
        twin._stacked = dict(self._stacked)
        twin.num_answers = self.num_answers
        return twin


class _AnswerLog:
    """Every answer (an :class:`AnswerGroups` of slate features) and demonstration so far."""

    def __init__(self) -> None:
        self.answers = AnswerGroups()
        self._demos: list[tuple[np.ndarray, int, np.ndarray]] = []

    def add_demonstrations(self, demo_features: np.ndarray, pool_features: np.ndarray) -> None:
        self._demos.append((demo_features.sum(axis=0), demo_features.shape[0], pool_features))

    def copy(self) -> _AnswerLog:
        """An independent log with the same data (the arrays themselves are shared)."""
        twin = _AnswerLog()
        twin.answers, twin._demos = self.answers.copy(), list(self._demos)
        return twin

    def log_likelihood(
        self, weights: np.ndarray, betas: np.ndarray, delta: float, beta_demo: float
    ) -> np.ndarray:
        """Sum of the log-likelihoods of all data at each sample: (M, d), (M,) → (M,)."""
        total = np.zeros(weights.shape[0])
        for kind, responses, features in self.answers.groups():
            total += answer_log_likelihoods(kind, weights[None], betas[None], delta,
                                            features[None], responses[None])[0].sum(1)
        for feature_sum, count, pool in self._demos:
            normaliser = demonstration_log_normalisers(weights, pool, beta_demo)
            total += beta_demo * (weights @ feature_sum) - count * normaliser
        return total


class Belief(ABC):
    """Weighted samples of reward weights (and optionally β); the common interface.

    Parameters
    ----------
    dim : int
        Feature dimension d ≥ 2.
    num_samples : int
        Number of samples M.
    beta, delta, beta_demo : float
        The assumed user model: rationality β, weak-comparison margin δ, demonstration
        rationality β_D (all > 0). ``beta`` is ignored when ``learn_beta``.
    learn_beta : bool
        Sample β jointly with w, log-uniform prior on ``beta_range``.
    beta_range : (float, float)
        The (low, high) range of that prior, 0 < low < high (default ``BETA_RANGE``,
        (0.1, 10)).
    log_prior : callable, optional
        Log-density of the prior over w up to a constant: (M, d) → (M,).
    rng : numpy.random.Generator or int, optional

    Attributes
    ----------
    history : list of (Query, answer)
        Every answer incorporated so far, in order.
    """

    def __init__(
        self,
        dim: int,
        num_samples: int,
        *,
        beta: float = 1.0,
        delta: float = 1.0,
        beta_demo: float = 1.0,
        learn_beta: bool = False,
        beta_range: tuple[float, float] = BETA_RANGE,
        log_prior: LogPrior | None = None,
        rng: Any = None,
    ) -> None:
        self.dim = positive_int(dim, "dim", minimum=2)
        self.num_samples = positive_int(num_samples, "num_samples")
        self.beta = positive_float(beta, "beta")
        self.delta = positive_float(delta, "delta")
        self.beta_demo = positive_float(beta_demo, "beta_demo")
        self.learn_beta = boolean(learn_beta, "learn_beta")
        if isinstance(beta_range, str | bytes) or not hasattr(beta_range, "__len__"):
            raise TypeError(f"beta_range: expected (low, high), got {beta_range!r}")
        if len(beta_range) != 2:
            raise ValueError(f"beta_range: expected (low, high), got {beta_range!r}")
        low, high = (positive_float(b, "beta_range") for b in beta_range)
        if low >= high:
            raise ValueError(f"beta_range: expected (low, high) with low < high, got {beta_range}")
        self._log_beta_bounds = (np.log(low), np.log(high))
        if log_prior is not None and not callable(log_prior):
            raise TypeError("log_prior: expected a function of an (M, d) array returning (M,)")
        self._log_prior_fn = log_prior
        self.rng = as_generator(rng)
        self._log = _AnswerLog()
        self.history: list[tuple[Query, Any]] = []
        self._samples = np.empty((0, self.dim))
        self._log_betas = np.empty(0)
        self._log_target = np.empty(0)  # log prior + log-likelihood of all data, per sample

    # ----------------------------------------------------------------- read-only views
    @property
    def samples(self) -> np.ndarray:
        """Reward-weight samples on the unit sphere, shape (M, d)."""
        return self._samples

    @property
    @abstractmethod
    def weights(self) -> np.ndarray:
        """Normalised sample weights π, shape (M,)."""

    @property
    def betas(self) -> np.ndarray:
        """Rationality β of each sample, shape (M,) (all equal unless ``learn_beta``)."""
        return np.exp(self._log_betas)

    @property
    def mean(self) -> np.ndarray:
        """Weighted mean direction Σ π_m w_m, renormalised to unit length, shape (d,)."""
        return mean_directions(self._samples[None], self.weights[None])[0]

    @property
    def covariance(self) -> np.ndarray:
        """Weighted covariance of the samples, shape (d, d)."""
        return weighted_covariances(self._samples[None], self.weights[None])[0]

    @property
    def effective_sample_size(self) -> float:
        """``1 / Σ π_m²`` (M for equally weighted samples)."""
        return float(effective_sample_sizes(self.weights))

    @property
    def num_answers(self) -> int:
        """Number of answers incorporated so far."""
        return self._log.answers.num_answers

    def utilities(self, features: np.ndarray) -> np.ndarray:
        """Utility ``β_m·φ·w_m`` of each feature row under each sample: (..., d) → (..., M)."""
        features = as_feature_rows(features, self.dim)  # named, as the GP and ensemble do
        return linear_utilities(self._samples, self.betas, features)

    def log_density(self) -> np.ndarray:
        """Unnormalised log posterior density at each sample, shape (M,)."""
        return self._log_target.copy()

    # ------------------------------------------------------------------ model pieces
    def _initial_log_prior(self, samples: np.ndarray) -> np.ndarray:
        """:meth:`_log_prior` of the first samples, which must not all lie outside it."""
        values = self._log_prior(samples)
        if np.isneginf(values).all():
            raise ValueError("log_prior: it is −inf at every one of the first samples (drawn "
                             "uniformly on the sphere); expected a prior with support there")
        return values

    def _log_prior(self, samples: np.ndarray) -> np.ndarray:
        if self._log_prior_fn is None:
            return np.zeros(samples.shape[0])
        values = np.asarray(self._log_prior_fn(samples), dtype=np.float64)
        if values.shape != (samples.shape[0],):
            raise ValueError(f"log_prior: expected shape ({samples.shape[0]},), got {values.shape}")
        if np.isnan(values).any() or np.isposinf(values).any():
            raise ValueError("log_prior: expected log-densities that are finite, or −inf "
                             "where the prior is 0; got NaN or +inf")
        return values

    def _log_posterior(self, samples: np.ndarray, log_betas: np.ndarray) -> np.ndarray:
        log_lik = self._log.log_likelihood(samples, np.exp(log_betas), self.delta, self.beta_demo)
        return self._log_prior(samples) + log_lik

    def _initial_log_betas(self, num: int) -> np.ndarray:
        if self.learn_beta:
            return self.rng.uniform(*self._log_beta_bounds, size=num)
        return np.full(num, np.log(self.beta))

    def _proposal_scale(self) -> float:
        """Random-walk step from the current spread (:func:`proposal_scales`)."""
        return float(proposal_scales(self._samples[None], self.weights[None])[0])

    def _metropolis_step(
        self, samples: np.ndarray, log_betas: np.ndarray, log_target: np.ndarray, scale: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One random-walk MH move of every chain at once (:func:`metropolis_step`)."""
        return metropolis_step(samples, log_betas, log_target, scale, self.rng,
                               self._log_posterior,
                               self._log_beta_bounds if self.learn_beta else None)

    # ------------------------------------------------------------------ updates
    @one_blas_thread
    def update(self, query: Query, answer: Any) -> None:
        """Condition on the person's ``answer`` to ``query`` (with one BLAS thread)."""
        check_query(query, self.dim)
        response = query.query_type.response_index(answer)
        with unchanged_on_error(self, self._data_copies()):
            self._log.answers.add(query.query_type, response, query.features)
            self.history.append((query, answer))
            self._incorporate(query, response)

    def add_demonstrations(
        self, demonstrations: Sequence[Demonstration] | np.ndarray, pool: TrajectorySet
    ) -> None:
        """Condition on demonstrations, each a Boltzmann choice (β_D) over ``pool``.

        ``log P(ξ_D | w) = β_D·w·φ_D − logsumexp_j β_D·w·φ_j`` — normalised over the pool (the
        reference leaves it unnormalised, which biases w towards small-reward directions).
        """
        if not isinstance(pool, TrajectorySet):
            raise TypeError("pool: expected a TrajectorySet")
        if isinstance(demonstrations, np.ndarray):
            if demonstrations.ndim == 2 and len(demonstrations) == 0:
                return  # (0, d): nothing demonstrated
            features = as_feature_matrix(demonstrations, "demonstrations")
        else:
            if not hasattr(demonstrations, "__iter__"):  # "'int' object is not iterable"
                raise TypeError(f"demonstrations: expected Demonstration objects or an (n, d) "
                                f"array, got {type(demonstrations).__name__}")
            demonstrations = list(demonstrations)  # a generator is read once
            if not all(isinstance(demo, Demonstration) for demo in demonstrations):
                raise TypeError("demonstrations: expected Demonstration objects or an (n, d) array")
            if len(demonstrations) == 0:
                return
            sizes = sorted({len(demo.features) for demo in demonstrations})
            if sizes != [self.dim]:
                raise ValueError(f"demonstrations: expected d = {self.dim} features each, got "
                                 f"d = {', '.join(map(str, sizes))}")
            features = np.stack([demo.features for demo in demonstrations])
        if features.shape[1] != self.dim or pool.dim != self.dim:
            raise ValueError(f"demonstrations: expected d = {self.dim} features (pool d = "
                             f"{pool.dim}, demonstrations d = {features.shape[1]})")
        with unchanged_on_error(self, self._data_copies()):
            self._log.add_demonstrations(features, pool.features)
            self._refit()

    def _data_copies(self) -> dict[str, Any]:
        """Copies of what an update changes in place, for :func:`unchanged_on_error`."""
        return {"_log": self._log.copy(), "history": list(self.history)}

    def response_probabilities(self, query: Query) -> np.ndarray:
        """Predictive probability of each answer under the belief, shape (R,)."""
        return predictive_probabilities(self, check_query(query, self.dim))

    @abstractmethod
    def _incorporate(self, query: Query, response: int) -> None:
        """Bring the samples up to date after one more answer."""

    @abstractmethod
    def _refit(self) -> None:
        """Bring the samples up to date after arbitrary new data."""

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(dim={self.dim}, num_samples={self.num_samples}, "
                f"answers={self.num_answers}, ess={self.effective_sample_size:.1f})")


class ParticleBelief(Belief):
    """Sequential Monte Carlo belief (the default): M weighted particles.

    Parameters
    ----------
    dim, num_samples, beta, delta, beta_demo, learn_beta, beta_range, log_prior, rng
        As for :class:`Belief`; ``num_samples`` defaults to 1000 particles.
    ess_threshold : float in (0, 1]
        Resample and move when the effective sample size drops below this fraction of M.
    move_steps : int
        Metropolis–Hastings moves per particle after each resampling.
    """

    def __init__(
        self,
        dim: int,
        num_samples: int = 1000,
        *,
        ess_threshold: float = ESS_THRESHOLD,
        move_steps: int = MOVE_STEPS,
        **options: Any,
    ) -> None:
        super().__init__(dim, num_samples, **options)
        self.ess_threshold = probability(ess_threshold, "ess_threshold", allow_one=True)
        if self.ess_threshold == 0:
            raise ValueError("ess_threshold: expected a number in (0, 1], got 0 (it would "
                             "never resample)")
        self.move_steps = positive_int(move_steps, "move_steps", minimum=0)
        self._samples = sample_unit_sphere(self.num_samples, self.dim, self.rng)
        self._log_betas = self._initial_log_betas(self.num_samples)
        self._log_target = self._initial_log_prior(self._samples)
        self._log_weights = self._log_target.copy()
        self._resample_if_degenerate()

    @property
    def _log_weights(self) -> np.ndarray:
        return self._log_weights_value

    @_log_weights.setter
    def _log_weights(self, value: np.ndarray) -> None:
        self._log_weights_value = value
        self._weights = softmax(value)

    @property
    def weights(self) -> np.ndarray:
        return self._weights

    def _incorporate(self, query: Query, response: int) -> None:
        log_lik = sample_log_likelihoods(self, query)[:, response]
        self._log_weights = self._log_weights + log_lik
        self._log_target = self._log_target + log_lik
        self._resample_if_degenerate()

    def _refit(self) -> None:
        target = self._log_posterior(self._samples, self._log_betas)
        with np.errstate(invalid="ignore"):  # −inf − (−inf): a particle the prior rules out
            gained = np.where(np.isneginf(self._log_target), -np.inf, target - self._log_target)
        self._log_weights = self._log_weights + gained  # was NaN there, and then everywhere
        self._log_target = target
        self._resample_if_degenerate()

    def _resample_if_degenerate(self) -> None:
        if not needs_resampling(self.weights, self.ess_threshold):
            return
        scale = self._proposal_scale()
        chosen = systematic_resample(self.weights[None], np.array([self.rng.random()]))[0]
        samples, log_betas = self._samples[chosen], self._log_betas[chosen]
        log_target = self._log_target[chosen]
        for _ in range(self.move_steps):
            samples, log_betas, log_target = self._metropolis_step(
                samples, log_betas, log_target, scale
            )
        self._samples, self._log_betas, self._log_target = samples, log_betas, log_target
        self._log_weights = np.zeros(self.num_samples)


class MCMCBelief(Belief):
    """Metropolis–Hastings belief, re-sampled from the whole data set after each answer.

    Every refit runs ``num_chains`` chains at once (one array), started from the previous
    samples, and keeps every ``thin``-th step after ``burn_in``. The default step size
    follows the spread of the previous samples; with it the defaults (1000 samples, 200
    chains, burn-in 30, thin 5) are within 0.4° (mean) of an exact grid posterior in d = 2
    after 15 answers, at about 9 ms per answer. :meth:`aprel` gives the reference's
    settings (1.6° on average, 5.2° at worst, on the same check — 4.0° and 15.5° with other
    sampler seeds — at about 18 ms per answer; ``prefgym bench beliefs``).

    Parameters
    ----------
    dim, num_samples, beta, delta, beta_demo, learn_beta, beta_range, log_prior, rng
        As for :class:`Belief`; ``num_samples`` defaults to 1000.
    burn_in : int
        Steps discarded at the start of each chain.
    thin : int
        Keep every ``thin``-th step after burn-in.
    proposal_scale : float or None
        Standard deviation of the random-walk proposal before renormalising; None sets it
        from the current samples' spread at every refit.
    num_chains : int
        Chains run in parallel (vectorised); each contributes ``num_samples / num_chains``.
    """

    def __init__(
        self,
        dim: int,
        num_samples: int = 1000,
        *,
        burn_in: int = 30,
        thin: int = 5,
        proposal_scale: float | None = None,
        num_chains: int = 200,
        **options: Any,
    ) -> None:
        super().__init__(dim, num_samples, **options)
        self.burn_in = positive_int(burn_in, "burn_in", minimum=0)
        self.thin = positive_int(thin, "thin")
        self.proposal_scale = (None if proposal_scale is None
                               else positive_float(proposal_scale, "proposal_scale"))
        self.num_chains = min(positive_int(num_chains, "num_chains"), self.num_samples)
        self._samples = sample_unit_sphere(self.num_samples, self.dim, self.rng)
        self._log_betas = self._initial_log_betas(self.num_samples)
        self._log_target = self._initial_log_prior(self._samples)
        if options.get("log_prior") is not None:
            self._refit()

    @classmethod
    def aprel(cls, dim: int, **options: Any) -> MCMCBelief:
        """APReL's sampler settings: 100 samples, proposal ``w + 0.05·N(0, I)``, burn-in 200,
        thin 20 (run as 10 parallel chains of 10 samples each)."""
        settings = {"num_samples": 100, "burn_in": 200, "thin": 20, "proposal_scale": 0.05,
                    "num_chains": 10}
        return cls(dim, **{**settings, **options})

    weights = EquallyWeighted.weights  # the chains' draws: π = 1/M

    def _incorporate(self, query: Query, response: int) -> None:
        self._refit()

    def _refit(self) -> None:
        scale = self._proposal_scale() if self.proposal_scale is None else self.proposal_scale
        finite = np.isfinite(self._log_target)
        if finite.all():
            starts = self.rng.choice(self.num_samples, size=self.num_chains, replace=False)
        else:  # a chain started where the prior rules out could stay there: a kept sample
            support = np.flatnonzero(finite) if finite.any() else np.arange(self.num_samples)
            starts = self.rng.choice(support, size=self.num_chains,
                                     replace=len(support) < self.num_chains)
        samples, log_betas = self._samples[starts], self._log_betas[starts]
        log_target = self._log_posterior(samples, log_betas)
        per_chain = -(-self.num_samples // self.num_chains)
        kept_samples, kept_betas, kept_targets = [], [], []
        for step in range(self.burn_in + self.thin * per_chain):
            samples, log_betas, log_target = self._metropolis_step(
                samples, log_betas, log_target, scale
            )
            if step >= self.burn_in and (step - self.burn_in + 1) % self.thin == 0:
                kept_samples.append(samples)
                kept_betas.append(log_betas)
                kept_targets.append(log_target)
        self._samples = np.concatenate(kept_samples)[: self.num_samples]
        self._log_betas = np.concatenate(kept_betas)[: self.num_samples]
        self._log_target = np.concatenate(kept_targets)[: self.num_samples]
