"""Data efficiency on the bundled pools: alignment after 10/20/30 queries per acquisition.

Run ``python -m prefgym.sources.efficiency --workers 2`` to print the Markdown table of
``docs/sources.md``. Seed s draws w* uniformly on the sphere and a β = 1 softmax person;
every acquisition sees the same people (paired comparison), choosing among all N(N−1)/2
pairs (or ``--candidates`` random pairs drawn afresh for each query).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from prefgym.beliefs import ParticleBelief, sample_unit_sphere
from prefgym.loop import simulate
from prefgym.optimizer import QueryOptimizer
from prefgym.sources.pools import BUNDLED_POOLS, load_pool
from prefgym.users import SoftmaxUser

ACQUISITIONS = ("random", "volume_removal", "mutual_information")
MARKS = (10, 20, 30)


def alignment_curve(pool_name: str, acquisition: str, seed: int, num_queries: int = 30,
                    num_candidates: int | None = None, num_samples: int = 200) -> np.ndarray:
    """Alignment before and after each query for one simulated person, shape (num_queries + 1,).

    ``num_candidates`` pairs are drawn afresh for every query (None: all N(N−1)/2 pairs).
    """
    pool = load_pool(pool_name)
    rng = np.random.default_rng(seed)
    user = SoftmaxUser(sample_unit_sphere(1, pool.dim, rng)[0])
    belief = ParticleBelief(pool.dim, num_samples, rng=rng)
    optimizer = QueryOptimizer(acquisition, num_candidates=num_candidates)
    return simulate(pool, user, optimizer, belief, num_queries, rng).alignment


def efficiency(pools: Sequence[str] = tuple(BUNDLED_POOLS.values()),
               acquisitions: Sequence[str] = ACQUISITIONS, seeds: int = 20,
               num_queries: int = 30, num_candidates: int | None = None, workers: int = 1
               ) -> dict[tuple[str, str], np.ndarray]:
    """Alignment curves per (pool, acquisition), each of shape (seeds, num_queries + 1)."""
    tasks = [(p, a, s) for p in pools for a in acquisitions for s in range(seeds)]
    args = [[t[i] for t in tasks] for i in range(3)]
    with ProcessPoolExecutor(workers, mp_context=get_context("fork")) as executor:
        curves = list(executor.map(alignment_curve, *args, [num_queries] * len(tasks),
                                   [num_candidates] * len(tasks)))
    return {(p, a): np.array([c for t, c in zip(tasks, curves, strict=True) if t[:2] == (p, a)])
            for p in pools for a in acquisitions}


def markdown_table(curves: dict[tuple[str, str], np.ndarray]) -> str:
    """Mean alignment ± 95% half-width after each mark, one row per (pool, acquisition)."""
    marks = [m for m in MARKS if m < next(iter(curves.values())).shape[1]]
    lines = ["| pool | d | acquisition | " + " | ".join(f"{m} queries" for m in marks) + " |",
             "|---|---|---|" + "---|" * len(marks)]
    for (pool, acquisition), curve in curves.items():
        cells = []
        for m in marks:
            half = 1.96 * curve[:, m].std(ddof=1) / np.sqrt(len(curve))
            cells.append(f"{curve[:, m].mean():.3f} ± {half:.3f}")
        lines.append(f"| {pool} | {load_pool(pool).dim} | {acquisition} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """Print the efficiency table for the bundled pools."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pools", nargs="+", default=list(BUNDLED_POOLS.values()))
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--queries", type=int, default=30)
    parser.add_argument("--candidates", type=int, default=None,
                        help="random pairs per query (default: all pairs)")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    curves = efficiency(args.pools, seeds=args.seeds, num_queries=args.queries,
                        num_candidates=args.candidates, workers=args.workers)
    print(markdown_table(curves))


if __name__ == "__main__":
    main()
