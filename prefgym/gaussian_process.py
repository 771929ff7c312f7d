"""A Gaussian-process belief: the person's reward as any smooth function of the features.

:class:`GaussianProcessBelief` puts a GP prior on the latent reward, ``f ~ GP(0, k)``, and
models every answer with the same likelihoods as the linear beliefs, on utilities
``u = β·f`` (preference, weak comparison with δ, best-of-K, ranking). It keeps the
:class:`~prefgym.beliefs.UtilityBelief` contract, so the acquisitions, batch methods, the
optimizer, the loop core and the env use it unchanged.

**Inference (Laplace).** The latent values ``f_n`` at the n distinct trajectories asked so
far have the posterior ``p(f_n | answers) ∝ Π P(answer | β·f_n) · N(f_n; 0, K_nn)``; every
likelihood is log-concave in ``f``, so Newton's method finds its mode ``f̂``, and the Laplace
approximation is ``N(f̂, (K_nn⁻¹ + W)⁻¹)`` with ``W`` the negative Hessian of the
log-likelihood at ``f̂`` (K×K blocks, one per answer). Newton runs in whitened coordinates
``f = L a`` (``K_nn = L Lᵀ``), where the Hessian ``Lᵀ W L + I`` is always positive definite.
This is the model of preference GPs (Chu & Ghahramani, 2005) and of BoTorch's
``PairwiseGP``, extended to every query type.

**Samples are functions (pathwise conditioning).** Sample m is ``f_m(x) = g_m(x) +
k(x, X_n) K_nn⁻¹ (f_{n,m} − g_m(X_n))``, with ``f_{n,m}`` drawn from the Laplace posterior
and ``g_m`` a prior draw from D random Fourier features (:class:`prefgym.kernels.
FourierFeatures`; exact features for the linear part). It is defined at every feature
vector, the same function at every call between two updates, equal to ``f_{n,m}`` at the
asked points, and costs O(D + n) per point and sample — no N×N matrix for a pool of any
size. Its covariance at new points differs from the exact Laplace posterior
(:meth:`posterior`) only through the Fourier approximation of the prior (error ~ σ²·√(2/D);
measured in docs/nonlinear.md).

**Hyperparameters** — the lengthscale ℓ, output scale σ² of the stationary kernel
(``"rbf"`` or ``"matern52"``) and the variance of an optional linear kernel ``σ_l²·xᵀy``
(0 by default) — are set, or with ``fit_hyperparameters=True`` ℓ, σ² and, when it is set
above 0, σ_l² (a third amplitude: how much of the reward is linear) are refitted after
every answer by maximising the Laplace approximation of the marginal likelihood
(``log Z ≈ log p(answers | f̂) − ½ âᵀâ − ½ log det(Lᵀ W L + I)``), each within 100× of
its set value. The evidence is flat where ℓ is far too long, so a local optimiser started
only from the previous fit can drift to the bound and stay there, below the set values
(a bug of the first version). The fit therefore evaluates several starts — the previous
fit, the set values, ℓ × {¼, ½, 2, 4} and each amplitude × {¼, 4} at the set values —
refines the best of them by a short bounded L-BFGS-B (20 evaluations) and keeps the best
point it evaluated, so it never ends below the evidence of the set values or of the
previous fit on the same answers. It costs ~30 evidence evaluations: ~35 ms CPU per
update at 30 answers (d = 4, M = 200), against ~4 ms without fitting.

Cost: an update is a few Newton steps on an n×n system (n ≤ K × answers); utilities of N
points take O(N·(D + n)·M).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from prefgym._threads import one_blas_thread
from prefgym._validation import (
    as_feature_matrix,
    as_feature_rows,
    as_generator,
    boolean,
    non_negative_float,
    positive_float,
    positive_int,
)
from prefgym.beliefs import AnswerGroups, EquallyWeighted, check_query, unchanged_on_error
from prefgym.kernels import FourierFeatures, kernel_matrix
from prefgym.queries import Query

_CHUNK_ROWS = 4096
_NEWTON_STEPS = 100
_NEWTON_TOLERANCE = 1e-10
_LOG_SCALE_BOUNDS = (np.log(1e-2), np.log(1e2))  # hyperparameter fits: × the value set
_LENGTHSCALE_STEPS = np.log([0.25, 0.5, 2.0, 4.0])  # the fit's coarse starts, × the value set
_AMPLITUDE_STEPS = np.log([0.25, 4.0])
_LOCAL_EVALUATIONS = 20  # evidence evaluations of the fit's local refinement


class SingularKernelError(ValueError):
    """K_nn of the asked trajectories is singular even with the most jitter: the fit's own
    named error, which :meth:`GaussianProcessBelief.update` passes through as it is."""


def _frozen_key(features: np.ndarray) -> tuple | None:
    """Where and how ``features`` lies in memory, when neither it nor the memory it views
    can be written (so equal keys mean equal rows); None otherwise."""
    owner = features
    while isinstance(owner.base, np.ndarray):
        owner = owner.base
    # memory numpy does not own (a bytearray, a memory map, shared memory) may be written
    # behind a read-only array's back
    if features.flags.writeable or owner.flags.writeable or not owner.flags.owndata:
        return None
    return (features.__array_interface__["data"][0], features.shape, features.strides)


class GaussianProcessBelief(EquallyWeighted):
    """A preference Gaussian process over trajectory features (see the module docstring).

    Parameters
    ----------
    dim : int
        Feature dimension d.
    num_samples : int
        M posterior function samples (equally weighted).
    kernel : {"rbf", "matern52"}
    lengthscale, outputscale : float
        ℓ and σ² of the stationary kernel (> 0). :func:`prefgym.kernels.median_lengthscale`
        of the pool is the usual ℓ.
    linear_variance : float
        σ_l² ≥ 0 of an added linear kernel ``σ_l²·xᵀy`` (the attribute holds the fitted
        value when ``fit_hyperparameters`` and σ_l² > 0).
    fit_hyperparameters : bool
        Refit ℓ, σ² and (when set > 0) σ_l² by Laplace marginal likelihood after each
        answer (within 100× of the values set; multi-start, see the module docstring).
    num_features : int
        D random Fourier features of the prior part of each sample.
    beta, delta : float
        The answer model: utilities ``β·f``, weak-comparison margin δ.
    jitter : float
        Added to the diagonal of K_nn, relative to σ² + σ_l².
    rng : numpy.random.Generator or int, optional

    Attributes
    ----------
    history : list of (Query, answer)
    """

    def __init__(
        self,
        dim: int,
        num_samples: int = 200,
        *,
        kernel: str = "rbf",
        lengthscale: float = 1.0,
        outputscale: float = 1.0,
        linear_variance: float = 0.0,
        fit_hyperparameters: bool = False,
        num_features: int = 512,
        beta: float = 1.0,
        delta: float = 1.0,
        jitter: float = 1e-6,
        rng: Any = None,
    ) -> None:
        self.dim = positive_int(dim, "dim")
        self.num_samples = positive_int(num_samples, "num_samples")
        self.linear_variance = non_negative_float(linear_variance, "linear_variance")
        self.fit_hyperparameters = boolean(fit_hyperparameters, "fit_hyperparameters")
        self.beta = positive_float(beta, "beta")
        self.delta = positive_float(delta, "delta")
        self.jitter = positive_float(jitter, "jitter")
        self.rng = as_generator(rng)
        self._prior = FourierFeatures(kernel, self.dim, positive_int(num_features, "num_features"),
                                      self.rng, lengthscale, outputscale)
        self._set_scales = (self._prior.lengthscale, self._prior.outputscale,
                            self.linear_variance)
        self._prior_weights = self.rng.standard_normal((self._prior.num_features,
                                                        self.num_samples))
        self._linear_weights = self.rng.standard_normal((self.dim, self.num_samples))
        self.history: list[tuple[Query, Any]] = []
        self._points = np.empty((0, self.dim))  # the distinct asked trajectories (n, d)
        self._point_index: dict[bytes, int] = {}
        # the answered slates as latent-point indices (K,) per answer, by query type
        self._answers = AnswerGroups()
        self._whitened = np.empty(0)  # â, the mode in whitened coordinates
        self._fit_state(self._prior.lengthscale, self._prior.outputscale, self.linear_variance)
        self._draw_samples()

    # ----------------------------------------------------------------- read-only views
    @property
    def kernel(self) -> str:
        """The stationary kernel's name."""
        return self._prior.kernel

    @property
    def lengthscale(self) -> float:
        """ℓ now (refitted when ``fit_hyperparameters``)."""
        return self._prior.lengthscale

    @property
    def outputscale(self) -> float:
        """σ² now (refitted when ``fit_hyperparameters``)."""
        return self._prior.outputscale

    @property
    def num_answers(self) -> int:
        """Answers incorporated so far."""
        return len(self.history)

    @property
    def latent_points(self) -> np.ndarray:
        """The distinct trajectories asked so far, (n, d), in the order first asked."""
        return self._points.copy()

    @property
    def latent_mean(self) -> np.ndarray:
        """The Laplace posterior mode ``f̂`` of the latent reward at :attr:`latent_points`, (n,)."""
        return self._cholesky @ self._whitened

    @property
    def latent_covariance(self) -> np.ndarray:
        """The Laplace posterior covariance ``(K_nn⁻¹ + W)⁻¹`` at :attr:`latent_points`, (n, n)."""
        spread = scipy.linalg.solve_triangular(self._precision, self._cholesky.T, lower=True)
        return spread.T @ spread

    # ----------------------------------------------------------------- the kernel
    def covariance(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The prior covariance ``k(left_i, right_j)``: (n, d), (m, d) → (n, m)."""
        return self._covariance(self._checked(left, "left"), self._checked(right, "right"))

    def _covariance(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """:meth:`covariance` of checked rows."""
        matrix = kernel_matrix(self.kernel, left, right, self.lengthscale, self.outputscale)
        if self.linear_variance:
            matrix += self.linear_variance * (left @ right.T)
        return matrix

    def _prior_values(self, features: np.ndarray) -> np.ndarray:
        """Each prior draw g_m at the rows: (r, d) → (r, M)."""
        values = self._prior(features) @ self._prior_weights
        if self.linear_variance:
            values += np.sqrt(self.linear_variance) * (features @ self._linear_weights)
        return values

    # ----------------------------------------------------------------- the contract
    def __getstate__(self) -> dict[str, Any]:
        # the utilities cache is keyed by a memory address, which means nothing in a copy
        # (another pool could come to live there and be handed these utilities)
        return {**self.__dict__, "_cache": None}

    def utilities(self, features: np.ndarray) -> np.ndarray:
        """``β·f_m(x)`` of each feature row under each sample: (..., d) → (..., M).

        The last result for frozen rows (a read-only array over read-only memory, such as
        a pool's features or a slice of them) is kept until the next update: the
        optimizer, the loop's measures and the env's observation all ask for the pool's."""
        features = as_feature_rows(features, self.dim)
        key = _frozen_key(features)
        if key is not None and self._cache is not None and self._cache[0] == key:
            return self._cache[2].copy()
        out = self._compute_utilities(features)
        if key is not None:
            # the rows are kept too: while they are alive their memory (the key) cannot be
            # handed to other rows
            self._cache = (key, features, out.copy())
        return out

    def _compute_utilities(self, features: np.ndarray) -> np.ndarray:
        rows = features.reshape(-1, self.dim)
        out = np.empty((len(rows), self.num_samples))
        for start in range(0, len(rows), _CHUNK_ROWS):
            chunk = rows[start:start + _CHUNK_ROWS]
            values = self._prior_values(chunk)
            if len(self._points):
                values += self._covariance(chunk, self._points) @ self._correction
            out[start:start + len(chunk)] = values
        out *= self.beta
        return out.reshape(*features.shape[:-1], self.num_samples)

    def log_density(self) -> np.ndarray:
        """Unnormalised log posterior density of each sample's latent values ``f_{n,m}``
        (log-likelihood of every answer + log prior), shape (M,)."""
        latent = self._cholesky @ self._sample_whitened  # (n, M)
        prior = -0.5 * np.sum(self._sample_whitened**2, axis=0)
        return prior + self._log_likelihood(latent)

    @one_blas_thread
    def update(self, query: Query, answer: Any) -> None:
        """Condition on the person's ``answer`` to ``query``: a new Laplace fit (and, with
        ``fit_hyperparameters``, new ℓ, σ² and σ_l²), then M new function samples."""
        check_query(query, self.dim)
        response = query.query_type.response_index(answer)
        copies = {"_point_index": dict(self._point_index), "_answers": self._answers.copy(),
                  "history": list(self.history)}
        scales = self._prior.lengthscale, self._prior.outputscale

        def restore_scales() -> None:
            self._prior.lengthscale, self._prior.outputscale = scales

        try:
            with unchanged_on_error(self, copies, restore_scales):
                members = np.array([self._point(row) for row in query.features],
                                   dtype=np.intp)
                self._answers.add(query.query_type, response, members)
                self.history.append((query, answer))
                if self.fit_hyperparameters:
                    self._fit_hyperparameters()
                else:
                    self._fit_state(self.lengthscale, self.outputscale, self.linear_variance)
                self._draw_samples()
        except np.linalg.LinAlgError as error:  # scipy's is numpy's
            # utilities far beyond |u| ≈ 1e4, features whose kernel overflows: no fit
            raise ValueError(f"query: the Laplace fit failed with this answer ({error}); the "
                             f"belief is unchanged (features this far apart need a smaller "
                             f"output scale or standardised features)") from None

    def _checked(self, features: Any, name: str) -> np.ndarray:
        """``features`` as finite rows (r, d) of this belief's d, or an error naming ``name``."""
        features = as_feature_matrix(features, name)
        if features.shape[1] != self.dim:
            raise ValueError(f"{name}: expected rows of d = {self.dim} features, got shape "
                             f"{features.shape}")
        return features

    def _point(self, row: np.ndarray) -> int:
        """The index of ``row`` among the latent points, added when new."""
        # + 0.0 makes −0.0 +0.0: equal rows, one latent point (K_nn singular else)
        key = (np.ascontiguousarray(row, dtype=np.float64) + 0.0).tobytes()
        if key not in self._point_index:
            self._point_index[key] = len(self._points)
            self._points = np.vstack([self._points, row[None]])
        return self._point_index[key]

    # ----------------------------------------------------------------- Laplace
    def _log_likelihood(self, latent: np.ndarray) -> np.ndarray:
        """Log-likelihood of every answer at latent values (n, M) → (M,)."""
        total = np.zeros(latent.shape[1])
        for kind, responses, slates in self._answers.groups():
            utilities = self.beta * latent[slates].transpose(2, 0, 1)  # (M, q, K)
            total += kind.chosen_log_likelihoods(utilities, responses, self.delta).sum(axis=1)
        return total

    def _derivatives(self, latent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gradient (n,) and negative Hessian W (n, n) of the log-likelihood at ``latent`` (n,)."""
        count = len(latent)
        gradient, curvature = np.zeros(count), np.zeros((count, count))
        for kind, responses, members in self._answers.groups():
            grad, hess = kind.log_likelihood_derivatives(self.beta * latent[members],
                                                         responses, self.delta)
            np.add.at(gradient, members, self.beta * grad)
            np.add.at(curvature, (members[:, :, None], members[:, None, :]),
                      -self.beta**2 * hess)
        return gradient, curvature

    def _fit_state(self, lengthscale: float, outputscale: float,
                   linear_variance: float) -> float:
        """Set ℓ, σ², σ_l², the Cholesky factor of K_nn, the Laplace mode and its precision;
        return the Laplace log marginal likelihood."""
        self._prior.lengthscale, self._prior.outputscale = lengthscale, outputscale
        self.linear_variance = linear_variance
        count = len(self._points)
        gram = self._covariance(self._points, self._points)
        if not np.all(np.isfinite(gram)):  # scipy's check_finite was a bare ValueError
            raise np.linalg.LinAlgError("the kernel matrix has infs or NaNs")
        scale = self.jitter * (outputscale + self.linear_variance)
        for attempt in range(6):  # more jitter for a near-singular K_nn
            try:
                cholesky = np.linalg.cholesky(gram + scale * 10**attempt * np.eye(count))
                break
            except np.linalg.LinAlgError:
                continue
        else:
            raise SingularKernelError("features: the asked trajectories' kernel matrix is "
                                      "singular even with jitter; increase jitter")
        whitened = np.zeros(count)
        known = min(len(self._whitened), count)
        whitened[:known] = self._whitened[:known]  # warm start; a new point starts at 0

        def objective(a: np.ndarray) -> float:
            return float(self._log_likelihood((cholesky @ a)[:, None])[0] - 0.5 * a @ a)

        value = objective(whitened)
        for _ in range(_NEWTON_STEPS):
            gradient, curvature = self._derivatives(cholesky @ whitened)
            precision = cholesky.T @ curvature @ cholesky + np.eye(count)
            step = scipy.linalg.cho_solve(scipy.linalg.cho_factor(precision, lower=True),
                                          cholesky.T @ gradient - whitened)
            size = 1.0
            while True:  # halve until the log posterior does not decrease
                candidate = whitened + size * step
                new_value = objective(candidate)
                if new_value >= value - 1e-12 or size < 1e-6:
                    break
                size /= 2
            converged = abs(new_value - value) < _NEWTON_TOLERANCE
            whitened, value = candidate, new_value
            if converged:
                break
        else:  # utilities far beyond |u| ≈ 1e4: the steps overshoot, f̂ is no mode
            raise np.linalg.LinAlgError(f"Newton's method found no mode in {_NEWTON_STEPS} "
                                        "steps")
        _, curvature = self._derivatives(cholesky @ whitened)
        precision = np.linalg.cholesky(cholesky.T @ curvature @ cholesky + np.eye(count))
        self._cholesky, self._whitened, self._precision = cholesky, whitened, precision
        return value - float(np.sum(np.log(np.diag(precision))))

    def _fit_hyperparameters(self) -> None:
        """ℓ, σ² (and σ_l² when set > 0) maximising the Laplace marginal likelihood, within
        100× of the set values: the best of a few starts (previous fit, set values, a coarse
        log grid), refined by a short bounded L-BFGS-B, keeping the best point evaluated."""
        fitted = self._set_scales[2] > 0  # fit the linear kernel's variance too
        base = np.log(self._set_scales if fitted else self._set_scales[:2])
        low, high = base + _LOG_SCALE_BOUNDS[0], base + _LOG_SCALE_BOUNDS[1]
        best = [-np.inf, base]
        seen: dict[bytes, float] = {}

        def evidence(logs: np.ndarray) -> float:
            logs = np.clip(np.asarray(logs, dtype=np.float64), low, high)
            key = logs.tobytes()
            if key not in seen:
                scales = np.exp(logs)
                seen[key] = self._fit_state(scales[0], scales[1],
                                            scales[2] if fitted else self.linear_variance)
                if seen[key] > best[0]:
                    best[:] = [seen[key], logs]
            return seen[key]

        previous = np.log([self.lengthscale, self.outputscale, self.linear_variance]
                          if fitted else [self.lengthscale, self.outputscale])
        axes = np.eye(len(base))
        starts = [previous, base]  # then ℓ along a log grid, then each amplitude alone
        starts += [base + axes[0] * step for step in _LENGTHSCALE_STEPS]
        starts += [base + axis * step for axis in axes[1:] for step in _AMPLITUDE_STEPS]
        for start in starts:
            evidence(start)
        start = best[1].copy()
        scipy.optimize.minimize(lambda logs: -evidence(logs), start, method="L-BFGS-B",
                                bounds=list(zip(low, high, strict=True)),
                                options={"maxfun": _LOCAL_EVALUATIONS, "eps": 1e-4})
        scales = np.exp(best[1])
        self._fit_state(scales[0], scales[1], scales[2] if fitted else self.linear_variance)

    def _draw_samples(self) -> None:
        """M latent samples from the Laplace posterior, and each one's pathwise correction
        ``K_nn⁻¹ (f_{n,m} − g_m(X_n))``."""
        self._cache: tuple[tuple, np.ndarray, np.ndarray] | None = None  # new functions
        count = len(self._points)
        noise = self.rng.standard_normal((count, self.num_samples))
        self._sample_whitened = self._whitened[:, None] + scipy.linalg.solve_triangular(
            self._precision.T, noise, lower=False)
        if count == 0:
            self._correction = np.empty((0, self.num_samples))
            return
        prior = scipy.linalg.solve_triangular(self._cholesky, self._prior_values(self._points),
                                              lower=True)
        self._correction = scipy.linalg.solve_triangular(
            self._cholesky.T, self._sample_whitened - prior, lower=False)

    def posterior(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exact Laplace predictive distribution of the latent reward ``f`` (not β·f) at
        ``features`` (r, d): mean (r,) and covariance (r, r) — O(r²) memory, for checks on
        small sets (the samples of :meth:`utilities` need no r×r matrix)."""
        features = self._checked(features, "features")
        prior = self._covariance(features, features)
        if not len(self._points):
            return np.zeros(len(features)), prior
        cross = scipy.linalg.solve_triangular(self._cholesky,
                                              self._covariance(self._points, features), lower=True)
        spread = scipy.linalg.solve_triangular(self._precision, cross, lower=True)
        return cross.T @ self._whitened, prior - cross.T @ cross + spread.T @ spread

    def __repr__(self) -> str:
        return (f"GaussianProcessBelief(dim={self.dim}, num_samples={self.num_samples}, "
                f"kernel={self.kernel!r}, lengthscale={self.lengthscale:.3g}, "
                f"answers={self.num_answers})")
