"""``prefgym compare``: which query-selection method learns fastest, at what compute cost."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from prefgym._argtypes import all_as_none, count_or_all, path_text, positive_count
from prefgym._backends import add_backend_arguments
from prefgym.acquisition import ACQUISITIONS
from prefgym.batch import BATCH_METHODS
from prefgym.belief_factory import BELIEFS
from prefgym.people import PEOPLE
from prefgym.queries import QUERY_TYPES


def _run_compare(args: argparse.Namespace) -> None:
    from prefgym.benchmark import CompareConfig, compare, default_config
    from prefgym.queries import make_query_type
    from prefgym.report import (
        few_seeds_note,
        format_paired,
        format_table,
        paired_differences,
        summarize,
        write_report,
    )

    default = default_config()
    config = CompareConfig(
        envs=tuple(args.env or default.envs),
        policies=tuple(args.policies or default.policies),
        seeds=args.seeds, budget=args.budget, batch_size=args.batch_size,
        batch_method=args.batch_method, query_type=args.query_type,
        query_size=args.query_size,
        num_candidates=all_as_none(args.num_candidates),
        action_mode=args.action_mode, beliefs=tuple(args.belief), person=args.person,
        env_options={} if args.pool_size is None else {"pool_size": args.pool_size},
    )
    max_bits = make_query_type(config.query_type, config.query_size).max_bits
    written: dict[str, Any] = {}

    def report(episodes: list[dict[str, Any]]) -> None:
        """The report of the whole folder, written while compare still holds its lock."""
        covered = {"envs": list(dict.fromkeys(e["env"] for e in episodes)),
                   "policies": list(dict.fromkeys(e["policy"] for e in episodes)),
                   "beliefs": list(dict.fromkeys(e["belief"] for e in episodes)),
                   **config.settings()}
        try:
            written["paths"] = write_report(args.out, episodes, max_bits,
                                            {"config": covered, "config_key": config.key()})
        except OSError as error:  # a full disk: each file is the old one or none
            raise ValueError(f"out: cannot write the report into {str(args.out)!r} "
                             f"({error.strerror}); every episode is saved: once it can be "
                             "written, run the same command again to write it") from None
        written["episodes"] = episodes

    ran = compare(config, args.out, workers=args.workers, backend=args.backend,
                  ray_address=args.ray_address, progress=not args.quiet, on_finish=report)
    episodes, paths = written["episodes"], written["paths"]
    rows = summarize(episodes, max_bits)
    print(format_table(rows))
    note = few_seeds_note(row["seeds"] for row in rows)
    if note:
        print(note)
    paired = paired_differences(episodes)
    if paired:
        print(f"\n{format_paired(paired)}")
    if len(episodes) > len(ran):
        print(f"\nThe report covers all {len(episodes)} episodes in {args.out}, of which this "
              f"run asked for {len(ran)}.")
    print(f"\nwrote {', '.join(str(p) for p in paths.values())}")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``compare`` to the ``prefgym`` sub-command parser."""
    parser = commands.add_parser(
        "compare", help="compare query-selection policies over envs and seeds",
        description="Run every (env, policy, seed) episode, then write results.json, "
        "summary.csv, alignment.png, ranking.png and time.png to --out and print a summary "
        "table. "
        "With no arguments: every pool's env, every single-query baseline but "
        "ranking_error_reduction, 20 seeds. "
        "Seed s is the same simulated person, with the same answer noise, for every policy "
        "(common random numbers). Re-running with the same --out resumes from the finished "
        "episodes, and the report always covers every episode in --out.")
    parser.add_argument("--env", nargs="+", metavar="ID",
                        help="env ids, each once (default: every pool's env, Synthetic-v0 then "
                        "the bundled domains; the settings TiringTeacher-v0 and QueryKinds-v0 "
                        "only when named)")
    parser.add_argument("--policies", nargs="+", metavar="NAME",
                        help=f"each once: any of {', '.join(ACQUISITIONS)}, with +METHOD for "
                        "a batch method (mutual_information+dpp), mutual_information(skips<T), "
                        "mi_per_second or mutual_information[KIND] (prefgym/QueryKinds-v0), or "
                        "ppo:PATH (default: every acquisition but ranking_error_reduction)")
    parser.add_argument("--batch-method", default="greedy", choices=list(BATCH_METHODS),
                        help="how a baseline picks B queries at once")
    parser.add_argument("--batch-size", type=positive_count, default=1, metavar="B",
                        help="queries asked per decision")
    parser.add_argument("--query-type", default="preference", choices=list(QUERY_TYPES),
                        help="best-of-K, A/B/about equal, or a full ranking")
    parser.add_argument("--query-size", type=positive_count, default=2, metavar="K",
                        help="trajectories per query")
    parser.add_argument("--seeds", type=positive_count, default=20, metavar="N",
                        help="how many seeds: episodes with seeds 0 … N−1 per (env, policy)")
    parser.add_argument("--budget", type=positive_count, default=30, metavar="T",
                        help="queries per episode")
    parser.add_argument("--num-candidates", type=count_or_all, default=1000, metavar="N|all",
                        help="random slates a baseline scores per decision ('all': every "
                        "K-subset)")
    parser.add_argument("--action-mode", choices=["slates", "candidates"], default=None,
                        help="the env's action mode for every policy (default: each policy's "
                        "own — baselines name slates from the pool, learned policies pick "
                        "among the env's candidates)")
    parser.add_argument("--belief", nargs="+", default=["particles"], choices=list(BELIEFS),
                        metavar="NAME", help=f"each once: any of {', '.join(BELIEFS)}; every "
                        "(env, policy, seed) is run with each (default: particles)")
    parser.add_argument("--person", default="linear", metavar="NAME",
                        help=f"the simulated people: {', '.join(PEOPLE)} (a domain's own "
                        "only on its pool; default: linear)")
    parser.add_argument("--pool-size", type=positive_count, default=None, metavar="N",
                        help="trajectories in the synthetic pool (envs on a synthetic pool: "
                        "Synthetic-v0 and the settings; default: the env's, 200)")
    parser.add_argument("--workers", type=positive_count, default=2, metavar="W",
                        help="local processes")
    add_backend_arguments(parser)
    parser.add_argument("--out", type=lambda text: Path(path_text(text)),
                        default=Path("compare-results"), metavar="DIR",
                        help="results folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=_run_compare, error_names={
        "envs": "env", "policy": "policies", "beliefs": "belief", "acquisition": "policies",
        "path": "policies", "size": "query_size", "skip_ties": "policies", "kind": "policies"})
