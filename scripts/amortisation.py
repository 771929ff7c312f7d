"""A learned policy against mutual information on a 100,000-trajectory pool.

Mutual information chooses each pair by the large-pool search over all ~5·10⁹ pairs (slate
mode, ``num_candidates=None``: :mod:`prefgym.search`). The learned policy scores the C
unasked pairs the env offers each step: drawn uniformly from the pool, or drawn among the
``--focus`` U trajectories the belief is least sure of (the env's ``focus_candidates``:
:func:`prefgym.search.focused_slates`; U = 64 by default, chosen on validation seeds
10000–10029 among 32–512, never on the test seeds); mutual information over
the same focused candidates is run too, to show what the candidates alone are worth. The
same test seeds give every run the same people and answer noise. Prints each one's AUC
(alignment over 30 queries), its paired difference to and ratio with search MI, and the
milliseconds per decision (the policy's call) and per query (the whole episode, env steps
and candidate draws included)::

    python scripts/amortisation.py --model runs/synthetic-bc/model.zip --seeds 30
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

import prefgym
from prefgym._argtypes import at_least
from prefgym.learned import load_policy
from prefgym.learned_report import TEST_SEED
from prefgym.policies import make
from prefgym.stats import area_under_curve, bootstrap_half_width, paired_difference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a model.zip saved by prefgym train")
    parser.add_argument("--seeds", type=at_least(1), default=10)
    parser.add_argument("--pool-size", type=at_least(1), default=100_000)
    parser.add_argument("--num-candidates", type=at_least(1), default=4096,
                        help="pairs the learned policy scores per step")
    parser.add_argument("--focus", type=at_least(1), default=64,
                        help="trajectories the focused candidates are drawn among")
    args = parser.parse_args()
    prefgym.limit_threads()
    seeds = list(range(TEST_SEED, TEST_SEED + args.seeds))
    common = {"pool_size": args.pool_size, "budget": 30, "measure_ranking": False}
    offered = {"num_candidates": args.num_candidates, **common}
    focused = {"focus_candidates": args.focus, **offered}
    try:
        learned = load_policy(args.model)
    except ValueError as error:  # a missing file or another zip was a traceback
        parser.error(f"--model: {str(error).removeprefix('path: ')}")
    runs = {
        "mutual_information (search)": (make("mutual_information"), {
            "action_mode": "slates", **common}),
        f"mutual_information (focused, U = {args.focus})": (
            make("mutual_information"), focused),
        f"learned (focused, U = {args.focus})": (learned, focused),
        f"learned ({args.num_candidates} uniform)": (learned, offered),
    }
    areas, rows = {}, []
    for label, (policy, options) in runs.items():
        env = gym.make("prefgym/Synthetic-v0", **options)
        start = time.perf_counter()
        result = prefgym.evaluate(policy, env, seeds)
        wall = time.perf_counter() - start
        areas[label] = area_under_curve(result.alignment)
        rows.append((label, areas[label].mean(), bootstrap_half_width(areas[label]),
                     1e3 * result.seconds.mean(), 1e3 * wall / result.seconds.size))
    print(f"pool of {args.pool_size:,} × 4, {args.seeds} seeds from {TEST_SEED}, 30 queries")
    search = next(iter(areas.values()))
    for label, auc, half, decision, query in rows:
        difference, below, above = paired_difference(areas[label], search)
        print(f"{label:36s} AUC {auc:.3f} ± {half:.3f}  − search MI {difference:+.3f} "
              f"[{below:+.3f}, {above:+.3f}] ({auc / search.mean():.3f}×)  "
              f"{decision:7.1f} ms/decision  {query:7.1f} ms/query")


if __name__ == "__main__":
    main()
