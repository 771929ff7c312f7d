"""Beliefs by name — what the env's ``belief`` option and ``prefgym compare --belief`` take.

- ``"particles"`` — :class:`~prefgym.beliefs.ParticleBelief`, linear reward ``w·φ`` (default).
- ``"mcmc"`` — :class:`~prefgym.beliefs.MCMCBelief`, linear.
- ``"gp"`` — :class:`~prefgym.gaussian_process.GaussianProcessBelief`: RBF kernel with ℓ
  0.8 × the pool's median feature distance (:data:`GP_LENGTHSCALE_FRACTION`), output scale
  half the squared spread of a linear person's reward over the pool
  (:func:`prefgym.people.linear_spread`, :data:`GP_OUTPUTSCALE_FRACTION`), plus a linear
  kernel ``xᵀy / d`` (a linear person's reward has that prior variance), so a
  linear reward is as easy to learn as a curved one.
- ``"ensemble"`` — :class:`~prefgym.ensemble_belief.EnsembleBelief`: M reward networks.

The GP's defaults are chosen from the pool, which is why :func:`make_belief` takes it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from prefgym._validation import choice
from prefgym.beliefs import MCMCBelief, ParticleBelief, UtilityBelief
from prefgym.kernels import median_lengthscale
from prefgym.people import linear_spread
from prefgym.trajectories import TrajectorySet

BELIEFS = ("particles", "mcmc", "gp", "ensemble")
"""The belief names."""

LINEAR_BELIEFS = ("particles", "mcmc")
"""The names of beliefs over linear reward weights (they have ``samples`` and alignment)."""

GP_LENGTHSCALE_FRACTION = 0.8
"""The ``"gp"`` belief's lengthscale, as a fraction of the pool's median feature distance."""

GP_OUTPUTSCALE_FRACTION = 0.5
"""The ``"gp"`` belief's RBF output scale, as a fraction of the linear spread squared.

Both were chosen on tuning seeds 100–119 (``scripts/tune_gp.py``; 30 MI queries, 1000
candidates, Synthetic N = 1000): of the settings tried, the one best on the ``"gp"`` person
(+0.056 τ over particles, interval [−0.022, +0.131]) that is also level with particles on
linear people (+0.005 [−0.032, +0.043]). Fitting the hyperparameters by marginal
likelihood was worse on both (30 noisy answers leave the evidence flat)."""


def _gaussian_process(pool: TrajectorySet, num_samples: int, **options: Any) -> UtilityBelief:
    from prefgym.gaussian_process import GaussianProcessBelief  # scipy.optimize: on first use

    spread = linear_spread(pool.features)
    if spread == 0 and "outputscale" not in options:
        raise ValueError("pool: every trajectory has the same features, and the GP belief's "
                         "default output scale is their spread; pass outputscale=")
    defaults = {"lengthscale": GP_LENGTHSCALE_FRACTION * median_lengthscale(pool.features),
                "outputscale": GP_OUTPUTSCALE_FRACTION * spread ** 2,
                "linear_variance": 1.0 / pool.dim}
    return GaussianProcessBelief(pool.dim, num_samples, **{**defaults, **options})


def _ensemble(pool: TrajectorySet, num_samples: int, **options: Any) -> UtilityBelief:
    from prefgym.ensemble_belief import EnsembleBelief

    return EnsembleBelief(pool.dim, num_samples, **options)


_FACTORIES: dict[str, Callable[..., UtilityBelief]] = {
    "particles": lambda pool, num, **options: ParticleBelief(pool.dim, num, **options),
    "mcmc": lambda pool, num, **options: MCMCBelief(pool.dim, num, **options),
    "gp": _gaussian_process,
    "ensemble": _ensemble,
}

DEFAULT_NUM_SAMPLES = {"particles": 200, "mcmc": 200, "gp": 200, "ensemble": 16}
"""M when the env or ``compare`` does not set it: particles, chains' samples, GP function
samples, networks."""

MIN_NUM_SAMPLES = {"ensemble": 2}
"""The least M of a belief, where it is not 1 (one network has no disagreement)."""


def make_belief(name: str, pool: TrajectorySet, num_samples: int | None = None, *,
                beta: float = 1.0, delta: float = 1.0, rng: Any = None,
                **options: Any) -> UtilityBelief:
    """A fresh belief of kind ``name`` (one of :data:`BELIEFS`) for queries over ``pool``,
    with M = ``num_samples`` (default :data:`DEFAULT_NUM_SAMPLES`).

    ``options`` go to the belief's constructor (for ``"gp"`` they override the defaults
    set from the pool, e.g. ``lengthscale=``, ``fit_hyperparameters=True``).
    """
    name = choice(name, "belief", BELIEFS)
    if not isinstance(pool, TrajectorySet):
        raise TypeError("pool: expected a TrajectorySet")
    count = DEFAULT_NUM_SAMPLES[name] if num_samples is None else num_samples
    return _FACTORIES[name](pool, count, beta=beta, delta=delta, rng=rng, **options)
