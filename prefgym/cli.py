"""The ``prefgym`` command.

Bad arguments print one line (``prefgym: error: …``) and exit with status 2, no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from prefgym._argtypes import positive_count
from prefgym._text import print_records
from prefgym._threads import limit_threads
from prefgym._version import __version__
from prefgym.acquisition import ACQUISITIONS

# Modules that add sub-commands; each has ``add_commands(subparsers)``.
_COMMAND_MODULES = (
    "prefgym.sources.commands",  # build-pool, render
    "prefgym.benchmark_commands",  # compare
    "prefgym.learned_commands",  # train, learned report|timing
    "prefgym.human.commands",  # ask, serve, export
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"prefgym: error: {message}\n")


def _bench_speed(args: argparse.Namespace) -> None:
    from prefgym.bench import speed

    if args.quick:
        records = speed(pool_sizes=(100,), sample_counts=(50,), answer_counts=(10,), repeats=1,
                        env_steps=200)
    else:
        records = speed()
    print_records(records, group_by="bench")


def _bench_efficiency(args: argparse.Namespace) -> None:
    from prefgym.bench import efficiency

    records = efficiency(args.acquisitions, seeds=args.seeds, num_queries=args.queries,
                         pool_size=args.pool_size, num_samples=args.num_samples,
                         workers=args.workers)
    print_records(records, group_by="bench")


def _bench_beliefs(args: argparse.Namespace) -> None:
    from prefgym.bench import belief_accuracy

    print_records(belief_accuracy(args.problems), group_by="bench")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``prefgym`` command."""
    parser = _Parser(prog="prefgym", description="Active preference-based reward learning.")
    parser.add_argument("--version", action="version", version=f"prefgym {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    bench = commands.add_parser("bench", help="print speed and data-efficiency figures")
    benches = bench.add_subparsers(dest="bench", required=True, parser_class=_Parser)
    speed = benches.add_parser(
        "speed", help="time MI selection over all pairs, belief updates and env steps")
    speed.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke test")
    speed.set_defaults(run=_bench_speed)

    efficiency = benches.add_parser(
        "efficiency", help="alignment after 10/20/30 queries on synthetic pools")
    efficiency.add_argument("--acquisitions", nargs="+", choices=ACQUISITIONS,
                            default=["mutual_information", "volume_removal", "random"],
                            metavar="NAME", help=f"any of: {', '.join(ACQUISITIONS)}")
    efficiency.add_argument("--seeds", type=positive_count, default=20)
    efficiency.add_argument("--queries", type=positive_count, default=30)
    efficiency.add_argument("--pool-size", type=positive_count, default=200)
    efficiency.add_argument("--num-samples", type=positive_count, default=200)
    efficiency.add_argument("--workers", type=positive_count, default=2, help="local processes")
    efficiency.set_defaults(run=_bench_efficiency)

    beliefs = benches.add_parser(
        "beliefs", help="belief means against the exact posterior (d = 2), ms per answer")
    beliefs.add_argument("--problems", type=positive_count, default=10,
                         help="problems per query type (default 10)")
    beliefs.set_defaults(run=_bench_beliefs)

    for module in _COMMAND_MODULES:
        importlib.import_module(module).add_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``prefgym`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    limit_threads()
    try:
        args.run(args)
    except (ValueError, TypeError) as error:
        print(f"prefgym: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("prefgym: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
