"""A learned policy against mutual information on a 100,000-trajectory pool.

Mutual information chooses each pair by the large-pool search over all ~5·10⁹ pairs (slate
mode, ``num_candidates=None``: :mod:`prefgym.search`); the learned policy scores the C
random unasked pairs the env draws each step. The same test seeds give both the same
people and answer noise. Prints each one's AUC (alignment over 30 queries), the paired
difference and ratio, the seconds per decision (the policy's call) and per query (the
whole episode, env steps included)::

    python scripts/amortisation.py --model runs/synthetic-bc/model.zip --seeds 10
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

import prefgym
from prefgym.learned import load_policy
from prefgym.learned_report import TEST_SEED
from prefgym.policies import make
from prefgym.stats import area_under_curve, bootstrap_mean, paired_difference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a model.zip saved by prefgym train")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--pool-size", type=int, default=100_000)
    parser.add_argument("--num-candidates", type=int, default=4096,
                        help="random pairs the learned policy scores per step")
    args = parser.parse_args()
    prefgym.limit_threads()
    seeds = list(range(TEST_SEED, TEST_SEED + args.seeds))
    common = {"pool_size": args.pool_size, "budget": 30, "measure_ranking": False}
    runs = {
        "mutual_information (search)": (make("mutual_information"), gym.make(
            "prefgym/Synthetic-v0", action_mode="slates", **common)),
        f"learned ({args.num_candidates} random pairs)": (load_policy(args.model), gym.make(
            "prefgym/Synthetic-v0", num_candidates=args.num_candidates, **common)),
    }
    areas, rows = {}, []
    for label, (policy, env) in runs.items():
        start = time.perf_counter()
        result = prefgym.evaluate(policy, env, seeds)
        wall = time.perf_counter() - start
        areas[label] = area_under_curve(result.alignment)
        _, low, high = bootstrap_mean(areas[label])
        rows.append((label, areas[label].mean(), (high - low) / 2,
                     1e3 * result.seconds.mean(), 1e3 * wall / result.seconds.size))
    mi, learned = areas.values()
    difference, below, above = paired_difference(learned, mi)
    print(f"pool of {args.pool_size:,} × 4, {args.seeds} seeds from {TEST_SEED}, 30 queries")
    for label, auc, half, decision, query in rows:
        print(f"{label:34s} AUC {auc:.3f} ± {half:.3f}   {decision:8.1f} ms/decision   "
              f"{query:8.1f} ms/query")
    print(f"learned − MI: {difference:+.3f} [{below:+.3f}, {above:+.3f}]; learned / MI: "
          f"{learned.mean() / mi.mean():.3f}; decision speed-up {rows[0][3] / rows[1][3]:.0f}×")


if __name__ == "__main__":
    main()
