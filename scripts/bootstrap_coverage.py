"""How often prefgym's 95 % bootstrap interval of a mean covers the true mean, by number of
seeds: the figures behind the README's "How far the intervals can be trusted" (which leaves
out the 3-seed row) and the few-seeds warning of compare and learned report.

    python scripts/bootstrap_coverage.py [--trials 4000] [--seed 1]

Each trial draws S values (normal, and lognormal for a skewed measure) and asks
:func:`prefgym.stats.bootstrap_mean` for its interval; the trials of one S share the
bootstrap's resampling (one call over a (S, trials) array), which leaves each trial's
coverage exact and only correlates their Monte-Carlo errors.
"""

from __future__ import annotations

import argparse

import numpy as np

from prefgym._argtypes import at_least
from prefgym.stats import bootstrap_mean

SEEDS = (2, 3, 5, 10, 20, 40)
"""Numbers of seeds measured."""


def coverage(values: np.ndarray, true_mean: float) -> float:
    """The fraction of columns of ``values`` (S, trials) whose 95 % bootstrap interval holds
    ``true_mean``."""
    _, low, high = bootstrap_mean(values)
    return float(np.mean((low <= true_mean) & (true_mean <= high)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=at_least(1), default=4000,
                        help="trials per S (default 4000)")
    parser.add_argument("--seed", type=at_least(0), default=1, help="random seed (default 1)")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    print("| seeds S | normal values | lognormal values (σ = 1) |")
    print("|---|---|---|")
    for seeds in SEEDS:
        normal = coverage(rng.standard_normal((seeds, args.trials)), 0.0)
        skewed = coverage(rng.lognormal(0.0, 1.0, (seeds, args.trials)), float(np.exp(0.5)))
        print(f"| {seeds} | {normal:.1%} | {skewed:.1%} |")


if __name__ == "__main__":
    main()
