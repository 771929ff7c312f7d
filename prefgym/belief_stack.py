"""E particle beliefs as one set of arrays, for the vector env.

:class:`ParticleStack` holds E :class:`~prefgym.beliefs.ParticleBelief` s with a fixed β
(the env's default belief) stacked: samples (E, M, d), log-weights and log-targets (E, M),
and every answer so far as an (E, T, K, d) block (ParticleBelief's defaults: resampling
below ESS_THRESHOLD, MOVE_STEPS moves). An update, the resampling test and the
Metropolis–Hastings moves of the rows that resample are each one array computation over
the rows concerned, made by the same stacked functions of :mod:`prefgym.beliefs` that a
ParticleBelief calls with E = 1 (utilities, answer likelihoods, weights, resampling, moves);
each row draws from its own generator in the order a ParticleBelief draws from its own, so
row e follows exactly the belief one env would have: the tests find every sample and
weight equal to the last bit. :func:`alignments` and :func:`mean_cosines` are the stacked
:func:`prefgym.metrics.alignment` and :func:`prefgym.metrics.mean_cosine`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from prefgym._numerics import softmax
from prefgym.beliefs import (
    ESS_THRESHOLD,
    MOVE_STEPS,
    answer_log_likelihoods,
    linear_utilities,
    metropolis_step,
    needs_resampling,
    proposal_scales,
    sample_unit_sphere,
    stacked_linear_utilities,
    systematic_resample,
)
from prefgym.queries import QueryType


class ParticleStack:
    """E particle beliefs over reward weights with a fixed rationality β.

    Parameters
    ----------
    num_beliefs, dim, num_samples : int
        E, d, M.
    query_type : QueryType
        The type of every query answered.
    capacity : int
        The most answers one row can hold (the env's budget).
    beta, delta : float
        The assumed user model (as for :class:`~prefgym.beliefs.Belief`).

    Attributes
    ----------
    samples : ndarray, shape (E, M, d)
        Reward-weight samples on the unit sphere.
    weights : ndarray, shape (E, M)
        Normalised sample weights π.
    betas : ndarray, shape (E, M)
        β of every sample (all equal).
    num_answers : ndarray of int, shape (E,)
    """

    def __init__(self, num_beliefs: int, dim: int, num_samples: int, query_type: QueryType,
                 capacity: int, *, beta: float, delta: float) -> None:
        self.num_samples, self.dim = num_samples, dim
        self.query_type, self.delta = query_type, delta
        self.num_responses = query_type.num_responses
        self.beta = float(np.exp(np.log(beta)))  # as a ParticleBelief stores it: exp(log β)
        shape = (num_beliefs, num_samples)
        self.samples = np.zeros(shape + (dim,))
        self.betas = np.full(shape, self.beta)
        self.weights = np.full(shape, 1.0 / num_samples)
        self._log_weights = np.zeros(shape)
        self._log_target = np.zeros(shape)
        self._features = np.zeros((num_beliefs, capacity, query_type.size, dim))
        self._responses = np.zeros((num_beliefs, capacity), dtype=np.intp)
        self.num_answers = np.zeros(num_beliefs, dtype=np.intp)
        self._rngs: list[np.random.Generator | None] = [None] * num_beliefs

    def reset(self, rows: Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """Fresh beliefs (uniform prior, no answers) in ``rows``, each drawing from its rng."""
        for row, rng in zip(rows, rngs, strict=True):
            self.samples[row] = sample_unit_sphere(self.num_samples, self.dim, rng)
            self._rngs[row] = rng
        self._log_weights[rows] = 0.0
        self._log_target[rows] = 0.0
        self.weights[rows] = softmax(self._log_weights[rows])
        self.num_answers[rows] = 0

    # ------------------------------------------------------------------ views
    def utilities(self, features: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``β·φ·w_m`` under row e's samples (:func:`~prefgym.beliefs.linear_utilities`):
        features (r, n, d) → (r, M, n)."""
        return stacked_linear_utilities(self.samples[rows], self.betas[rows],
                                        features).transpose(0, 2, 1)

    def log_likelihoods(self, features: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Log-probability of each answer to one slate per row under each sample:
        features (r, K, d) → (r, M, R)."""
        return self.query_type.log_likelihoods(self.utilities(features, rows), self.delta)

    def row(self, row: int) -> _Row:
        """Row ``row`` as a belief that hands out utilities, weights and δ (a view: it
        follows the row as it changes) — what :func:`~prefgym.metrics.answer_accuracy`
        reads."""
        return _Row(self, row)

    # ------------------------------------------------------------------ updates
    def update(self, rows: np.ndarray, features: np.ndarray, responses: np.ndarray,
               log_likelihoods: np.ndarray) -> None:
        """Condition row ``rows[i]`` on answer ``responses[i]`` to the slate ``features[i]``
        (K, d), whose ``log_likelihoods`` (r, M, R) are :meth:`log_likelihoods`'s."""
        slots = self.num_answers[rows]
        self._features[rows, slots] = features
        self._responses[rows, slots] = responses
        self.num_answers[rows] += 1
        gained = log_likelihoods[np.arange(len(rows))[:, None], np.arange(self.num_samples),
                                 responses[:, None]]
        self._log_weights[rows] += gained
        self._log_target[rows] += gained
        self.weights[rows] = softmax(self._log_weights[rows])
        degenerate = rows[needs_resampling(self.weights[rows], ESS_THRESHOLD)]
        if degenerate.size:
            self._resample(degenerate)

    def _resample(self, rows: np.ndarray) -> None:
        """Systematic resampling, then MOVE_STEPS Metropolis–Hastings moves of all particles
        of ``rows`` at once (ParticleBelief's ``_resample_if_degenerate``, row by row)."""
        rngs = [self._rngs[row] for row in rows.tolist()]
        scales = proposal_scales(self.samples[rows], self.weights[rows])
        chosen = systematic_resample(self.weights[rows], np.array([rng.random() for rng in rngs]))
        samples = np.take_along_axis(self.samples[rows], chosen[..., None], axis=1)
        target = np.take_along_axis(self._log_target[rows], chosen, axis=1)
        log_betas = np.log(self.betas[rows])
        log_likelihood = self._history(rows)
        for _ in range(MOVE_STEPS):
            samples, log_betas, target = metropolis_step(
                samples, log_betas, target, scales, rngs,
                lambda proposal, _: log_likelihood(proposal))
        self.samples[rows], self._log_target[rows] = samples, target
        self._log_weights[rows] = 0.0
        self.weights[rows] = softmax(self._log_weights[rows])

    def _history(self, rows: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """The log-likelihood of each row's answers as a function of samples, (r, M, d) →
        (r, M) (:func:`~prefgym.beliefs.answer_log_likelihoods`, rows padded to the
        longest history)."""
        answered = self.num_answers[rows]
        depth = int(answered.max())
        features, responses = self._features[rows, :depth], self._responses[rows, :depth]
        betas = self.betas[rows]
        unanswered = np.arange(depth) >= answered[:, None, None]  # padding of shorter rows

        def log_likelihood(samples: np.ndarray) -> np.ndarray:
            chosen = answer_log_likelihoods(self.query_type, samples, betas, self.delta,
                                            features, responses)  # (r, M, n)
            if unanswered.any():
                chosen = np.where(unanswered, 0.0, chosen)
            return chosen.sum(axis=2)

        return log_likelihood


class _Row:
    """One row of a :class:`ParticleStack`, read as a linear belief's utilities."""

    def __init__(self, stack: ParticleStack, row: int) -> None:
        self._stack, self._row = stack, row
        self.delta = stack.delta

    @property
    def weights(self) -> np.ndarray:
        return self._stack.weights[self._row]

    def utilities(self, features: np.ndarray) -> np.ndarray:
        """``β_m·φ·w_m`` of each feature row under each sample: (..., d) → (..., M)."""
        stack = self._stack
        return linear_utilities(stack.samples[self._row], stack.betas[self._row], features)
