"""``prefgym compare``: which query-selection method learns fastest, at what compute cost."""

from __future__ import annotations

import argparse
from pathlib import Path

from prefgym._argtypes import positive_count
from prefgym.acquisition import ACQUISITIONS
from prefgym.batch import BATCH_METHODS
from prefgym.queries import QUERY_TYPES


def _candidates(text: str) -> int | None:
    return None if text == "all" else positive_count(text)


def _run_compare(args: argparse.Namespace) -> None:
    from prefgym.benchmark import CompareConfig, compare, default_config
    from prefgym.queries import make_query_type
    from prefgym.report import format_table, summarize, write_report

    default = default_config()
    config = CompareConfig(
        envs=tuple(args.env or default.envs),
        policies=tuple(args.policies or default.policies),
        seeds=args.seeds, budget=args.budget, batch_size=args.batch_size,
        batch_method=args.batch_method, query_type=args.query_type,
        query_size=args.query_size, num_candidates=args.num_candidates,
        action_mode=args.action_mode,
    )
    episodes = compare(config, args.out, workers=args.workers, backend=args.backend,
                       ray_address=args.ray_address, progress=not args.quiet)
    max_bits = make_query_type(config.query_type, config.query_size).max_bits
    paths = write_report(args.out, episodes, max_bits,
                         {"config": config.as_dict(), "config_key": config.key()})
    print(format_table(summarize(episodes, max_bits)))
    print(f"\nwrote {', '.join(str(p) for p in paths.values())}")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``compare`` to the ``prefgym`` sub-command parser."""
    parser = commands.add_parser(
        "compare", help="compare query-selection policies over envs and seeds",
        description="Run every (env, policy, seed) episode, then write results.json, "
        "summary.csv, alignment.png and time.png to --out and print a summary table. "
        "With no arguments: every registered env, every single-query baseline, 20 seeds. "
        "Seed s is the same simulated person, with the same answer noise, for every policy "
        "(common random numbers). Re-running with the same --out resumes from the finished "
        "episodes.")
    parser.add_argument("--env", nargs="+", metavar="ID", help="env ids (default: all prefgym)")
    parser.add_argument("--policies", nargs="+", metavar="NAME",
                        help=f"any of {', '.join(ACQUISITIONS)}, or ppo:PATH "
                        "(default: every acquisition)")
    parser.add_argument("--batch-method", default="greedy", choices=list(BATCH_METHODS))
    parser.add_argument("--batch-size", type=positive_count, default=1)
    parser.add_argument("--query-type", default="preference", choices=list(QUERY_TYPES))
    parser.add_argument("--query-size", type=positive_count, default=2, help="K")
    parser.add_argument("--seeds", type=positive_count, default=20)
    parser.add_argument("--budget", type=positive_count, default=30, help="queries per episode")
    parser.add_argument("--num-candidates", type=_candidates, default=1000, metavar="N|all",
                        help="random slates a baseline scores per decision (default 1000)")
    parser.add_argument("--action-mode", choices=["slates", "candidates"], default=None,
                        help="the env's action mode for every policy (default: each policy's "
                        "own — baselines name slates from the pool, learned policies pick "
                        "among the env's candidates)")
    parser.add_argument("--workers", type=positive_count, default=2, help="local processes")
    parser.add_argument("--backend", default="local", choices=["local", "ray"])
    parser.add_argument("--ray-address", default=None, help="an existing Ray cluster")
    parser.add_argument("--out", type=Path, default=Path("compare-results"))
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=_run_compare)
