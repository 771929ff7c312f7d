"""How far the GP belief's pathwise samples are from its exact Laplace posterior.

``GaussianProcessBelief.utilities`` draws functions f_m(x) = g_m(x) + k(x, X) K⁻¹ (f_{n,m} −
g_m(X)) with g_m a prior draw from D random Fourier features; ``posterior`` is the exact Laplace
predictive. Their covariances differ through the Fourier approximation of the prior only
(the means agree in expectation, E[g_m] = 0). For each D this script builds a belief after 30
answers on a synthetic 1000×4 pool (ℓ = half the median distance) and, at 200 pool points,
reports relative to the mean posterior variance v̄:

- ``cov max / mean``: |sample covariance − exact| from M samples (in chunks, same Fourier
  frequencies, new weights and latent draws per chunk) — what a user of M samples sees;
- ``fourier``: the same for the M → ∞ covariance of the samples given the belief's
  frequencies, computed in closed form (A Aᵀ + B Σ Bᵀ with A = ψ(x) − k(x, X) K⁻¹ ψ(X)):
  the Fourier error alone;
- ``mc``: |sample covariance − that closed form|: the Monte Carlo error alone;
- ``mean max / mean``: |sample mean − exact mean| / √v̄ (Monte Carlo only), with its
  expected size √(v̄/M) alongside.

It reads the belief's private state (its Fourier features, Cholesky factor and sample
weights) to resample in chunks and for the closed form; run ``python
scripts/gp_approximation_error.py --seed 0``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from prefgym._argtypes import at_least
from prefgym.gaussian_process import GaussianProcessBelief
from prefgym.kernels import median_lengthscale
from prefgym.queries import Preference, Query


def _answers(features, count, rng):
    """``count`` random pairs answered by a softmax person with a non-linear reward."""
    reward = (np.sin(2.0 * features[:, 0]) + 0.5 * features[:, 1] ** 2
              - 0.5 * features[:, 2] * features[:, 3])
    out = []
    for _ in range(count):
        i, j = rng.choice(len(features), 2, replace=False)
        p_first = 1.0 / (1.0 + np.exp(-3.0 * (reward[i] - reward[j])))
        out.append((Query(Preference(2), features[[i, j]]), int(rng.random() > p_first)))
    return out


def measure(num_features, features, answers, points, lengthscale, samples, chunk, seed):
    belief = GaussianProcessBelief(features.shape[1], chunk, lengthscale=lengthscale,
                                   num_features=num_features, rng=seed)
    for query, answer in answers:
        belief.update(query, answer)
    mean, cov = belief.posterior(points)
    scale = float(np.mean(np.diag(cov)))
    # M samples in chunks: same frequencies Ω, fresh prior weights and latent draws
    rng = np.random.default_rng(seed + 1)
    total, outer, count = np.zeros(len(points)), np.zeros((len(points),) * 2), 0
    for _ in range(samples // chunk):
        belief._prior_weights = rng.standard_normal(belief._prior_weights.shape)
        belief._linear_weights = rng.standard_normal(belief._linear_weights.shape)
        belief._draw_samples()
        values = belief.utilities(points) / belief.beta  # (r, chunk)
        total += values.sum(axis=1)
        outer += values @ values.T
        count += values.shape[1]
    sample_mean = total / count
    sample_cov = (outer - count * np.outer(sample_mean, sample_mean)) / (count - 1)
    # the M → ∞ covariance of the samples given Ω (closed form)
    latent = belief.latent_points
    cholesky = belief._cholesky
    psi_x, psi_n = belief._prior(points), belief._prior(latent)
    cross = np.linalg.solve(cholesky, belief.covariance(latent, points))  # L⁻¹ k(X, x)
    a = psi_x - cross.T @ np.linalg.solve(cholesky, psi_n)
    spread = np.linalg.solve(belief._precision, cross)
    given_omega = a @ a.T + spread.T @ spread

    def rel(diff):
        diff = np.abs(diff) / scale
        return diff.max(), diff.mean()

    return {
        "cov": rel(sample_cov - cov),
        "fourier": rel(given_omega - cov),
        "mc": rel(sample_cov - given_omega),
        "mean": tuple(v * np.sqrt(scale) for v in rel(sample_mean - mean)),
        "mean_mc": 1.0 / np.sqrt(count),  # sd of the mean error in units of √v̄ (≈)
        "scale": scale,
        "outputscale": belief.outputscale,
        "points": len(latent),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=at_least(0), default=0)
    parser.add_argument("--samples", type=at_least(1), default=20000, help="M, in chunks")
    parser.add_argument("--chunk", type=at_least(1), default=2000)
    parser.add_argument("--answers", type=at_least(0), default=30)
    parser.add_argument("--features", type=at_least(1), nargs="+",
                        default=[128, 256, 512, 1024, 2048])
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    pool = rng.standard_normal((1000, 4))
    lengthscale = 0.5 * median_lengthscale(pool)
    answers = _answers(pool, args.answers, rng)
    points = pool[rng.choice(len(pool), 200, replace=False)]
    print(f"seed {args.seed}: pool 1000×4, ℓ = {lengthscale:.3f} (half the median distance), "
          f"{args.answers} answers, 200 points, M = {args.samples}")
    header = (f"{'D':>5} {'cov max':>8} {'cov mean':>8} {'fourier max':>11} {'fourier mean':>12}"
              f" {'mc max':>7} {'mc mean':>7} {'mean max':>8} {'mean mean':>9} {'√(2/D)':>7}"
              f" {'s':>5}")
    print(header)
    first = None
    for num_features in args.features:
        start = time.perf_counter()
        r = measure(num_features, pool, answers, points, lengthscale, args.samples, args.chunk,
                    args.seed)
        first = first or r
        print(f"{num_features:>5} {r['cov'][0]:8.4f} {r['cov'][1]:8.4f} {r['fourier'][0]:11.4f}"
              f" {r['fourier'][1]:12.4f} {r['mc'][0]:7.4f} {r['mc'][1]:7.4f}"
              f" {r['mean'][0]:8.4f} {r['mean'][1]:9.4f}"
              f" {r['outputscale'] * np.sqrt(2 / num_features) / r['scale']:7.4f}"
              f" {time.perf_counter() - start:5.1f}")
    print(f"v̄ (mean posterior variance) = {first['scale']:.3f} (prior σ² = "
          f"{first['outputscale']:g}), {first['points']} latent points; covariance errors "
          f"/ v̄, mean errors / √v̄ (their MC sd ≈ {first['mean_mc']:.4f}); √(2/D) column = "
          f"σ²·√(2/D) / v̄")


if __name__ == "__main__":
    main()
