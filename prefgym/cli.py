"""The ``prefgym`` command.

Bad arguments print one line (``prefgym: error: …``) naming the flag, and exit with status
2, no traceback. SIGINT exits 130, SIGTERM 143, both after an orderly shutdown (worker
processes stopped, finished episodes kept). A reader of stdout that goes away (``prefgym
export f | head``) ends the command quietly with 141, as SIGPIPE ends other programs.
"""

from __future__ import annotations

import argparse
import importlib
import os
import select
import signal
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from prefgym._argtypes import add_deprecated, at_least, positive_count
from prefgym._text import print_records
from prefgym._threads import limit_threads
from prefgym._validation import did_you_mean
from prefgym._version import __version__
from prefgym.acquisition import ACQUISITIONS

# Modules that add sub-commands; each has ``add_commands(subparsers)``.
_COMMAND_MODULES = (
    "prefgym.sources.commands",  # build-pool, render
    "prefgym.benchmark_commands",  # compare
    "prefgym.learned_commands",  # train, learned report|timing
    "prefgym.human.commands",  # ask, serve, export
)


class _HelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, unless the help states it already or
    there is none to state (None, a flag that is off)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        unset = default is None or default is False or default is argparse.SUPPRESS
        if not action.option_strings or unset or "default" in text:
            return action.help
        shown = " ".join(map(str, default)) if isinstance(default, list | tuple) else default
        return f"{text} (default: {str(shown).replace('%', '%%')})".lstrip()


class _Parser(argparse.ArgumentParser):
    """The parser of ``prefgym`` and of each command. One given no sub-command where it has
    some (``prefgym``, ``prefgym bench``) prints its help, the list of them, on stderr and
    exits 2: argparse's own error for a required one named only the missing "command". A
    command given a flag it does not have suggests the closest one it has."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        kwargs.setdefault("allow_abbrev", False)  # --n is not silently --num-candidates
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args: Any = None,
                         namespace: Any = None) -> tuple[argparse.Namespace, list[str]]:
        parsed, extras = super().parse_known_args(args, namespace)
        groups = _command_groups(self)
        if any(getattr(parsed, group.dest) is None for group in groups):
            if extras:  # `prefgym --bogus`: one line naming what was typed, not the help
                self.error(f"unrecognized arguments: {' '.join(extras)}")
            self.print_help(sys.stderr)
            self.exit(2)
        if extras and not groups:  # a command's misspelt flag: suggest its closest option
            typed = next((extra.partition("=")[0].lstrip("-") for extra in extras
                          if extra.startswith("-")), None)
            self.error(f"unrecognized arguments: {' '.join(extras)}"
                       f"{did_you_mean(typed, self._option_string_actions)}")
        return parsed, extras

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"prefgym: error: {message}\n")

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        """argparse's "invalid choice" error, with the closest choice suggested."""
        try:
            super()._check_value(action, value)
        except argparse.ArgumentError as error:
            raise argparse.ArgumentError(
                action, f"{error.message}{did_you_mean(value, action.choices)}") from None


class _Terminated(BaseException):
    """SIGTERM, raised where the program is so that it shuts down in order."""


def _terminate(signum: int, frame: Any) -> NoReturn:
    raise _Terminated


def _stdout_reader_gone() -> bool:
    """Whether stdout is a pipe whose reading end is closed (``| head`` after its lines)."""
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(event & select.POLLERR for _, event in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll here, or stdout is no file
        return False


def _command_groups(parser: argparse.ArgumentParser) -> list[argparse._SubParsersAction]:
    """``parser``'s groups of sub-commands (none for a parser that runs a command)."""
    return [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]


def _leaf_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The parsers below ``parser`` that run a command."""
    groups = _command_groups(parser)
    if not groups:
        return [parser]
    return [leaf for group in groups for child in dict.fromkeys(group.choices.values())
            for leaf in _leaf_parsers(child)]


def _name_flags(parser: argparse.ArgumentParser) -> None:
    """Give each command its ``flags``: library argument names → the flag a user types.

    An option's dest names its own flag (``query_size`` → ``--query-size``), a positional
    argument's its name in the usage line; a command's ``error_names`` default maps other
    names its library code uses to a dest."""
    for leaf in _leaf_parsers(parser):
        flags = {a.dest: max(a.option_strings, key=len) if a.option_strings
                 else a.metavar or a.dest
                 for a in leaf._actions if a.help is not argparse.SUPPRESS}
        for name, dest in (leaf.get_default("error_names") or {}).items():
            flags[name] = flags[dest]
        leaf.set_defaults(flags=flags)


def _message(error: Exception, flags: dict[str, str]) -> str:
    """``error``'s text, its leading ``name:`` replaced by the flag that sets ``name``."""
    text = str(error)
    name, colon, rest = text.partition(": ")
    return f"{flags[name]}: {rest}" if colon and name in flags else text


def _bench_speed(args: argparse.Namespace) -> None:
    from prefgym.bench import speed

    if args.quick:
        records = speed(pool_sizes=(100,), sample_counts=(50,), answer_counts=(10,), repeats=1,
                        env_steps=200, search_sizes=(), exhaustive=False, under_load=False,
                        vector_steps=0)
    else:
        records = speed()
    print_records(records, group_by="bench")


def _bench_efficiency(args: argparse.Namespace) -> None:
    from prefgym.bench import efficiency

    records = efficiency(args.policies, seeds=args.seeds, num_queries=args.budget,
                         pool_size=args.pool_size, num_samples=args.num_samples,
                         workers=args.workers)
    print_records(records, group_by="bench")


def _bench_search(args: argparse.Namespace) -> None:
    from prefgym.bench import search_quality

    print_records(search_quality(args.episodes, pool_size=args.pool_size), group_by="bench")


def _bench_nonlinear(args: argparse.Namespace) -> None:
    from prefgym.bench import nonlinear_speed

    print_records(nonlinear_speed(repeats=args.repeats), group_by="bench")


def _bench_beliefs(args: argparse.Namespace) -> None:
    from prefgym.bench import belief_accuracy

    print_records(belief_accuracy(args.problems), group_by="bench")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``prefgym`` command."""
    parser = _Parser(
        prog="prefgym", description="Active preference-based reward learning.",
        epilog="Options are named after the env options they set (--budget, "
        "--num-candidates, --query-size, --pool-size). --seed S is one seed, --seeds N a "
        "count (seeds 0 … N−1); --policy NAME is one policy, --policies NAME … several. "
        "Bad arguments print one line and exit 2.")
    parser.add_argument("--version", action="version", version=f"prefgym {__version__}")
    commands = parser.add_subparsers(dest="command", parser_class=_Parser)

    bench = commands.add_parser("bench", help="print speed and data-efficiency figures")
    benches = bench.add_subparsers(dest="bench", parser_class=_Parser)
    speed = benches.add_parser(
        "speed", help="time MI selection (all slates, large-pool search), belief updates, "
        "env steps and the vector env (several minutes)")
    speed.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke test")
    speed.set_defaults(run=_bench_speed)

    efficiency = benches.add_parser(
        "efficiency", help="alignment after 10/20/30 queries on synthetic pools")
    efficiency.add_argument("--policies", nargs="+", choices=ACQUISITIONS,
                            default=["mutual_information", "volume_removal", "random"],
                            metavar="NAME", help=f"any of: {', '.join(ACQUISITIONS)}")
    add_deprecated(efficiency, "--acquisitions", "--policies")
    efficiency.add_argument("--seeds", type=positive_count, default=20, metavar="N",
                            help="how many seeds (a pool and a person each)")
    efficiency.add_argument("--budget", type=positive_count, default=30, metavar="T",
                            help="queries per episode")
    add_deprecated(efficiency, "--queries", "--budget")
    efficiency.add_argument("--pool-size", type=positive_count, default=200, metavar="N",
                            help="trajectories per synthetic pool")
    efficiency.add_argument("--num-samples", type=positive_count, default=200, metavar="M",
                            help="belief samples")
    efficiency.add_argument("--workers", type=positive_count, default=2, metavar="W",
                            help="local processes")
    efficiency.set_defaults(run=_bench_efficiency, error_names={
        "num_queries": "budget", "acquisitions": "policies", "policy": "policies",
        "skip_ties": "policies", "kind": "policies", "query_size": "pool_size",
        "size": "pool_size"})

    search = benches.add_parser(
        "search", help="the large-pool search against exhaustive search (real episodes)")
    search.add_argument("--episodes", type=positive_count, default=6, metavar="N",
                        help="episodes, 4 beliefs each (after 0, 5, 15, 30 answers)")
    search.add_argument("--pool-size", type=at_least(9), default=5000, metavar="N",
                        help="trajectories per synthetic pool (at least 9: an episode asks "
                             "31 different pairs)")
    search.set_defaults(run=_bench_search)

    beliefs = benches.add_parser(
        "beliefs", help="belief means against the exact posterior (d = 2), ms per answer")
    beliefs.add_argument("--problems", type=positive_count, default=10, metavar="N",
                         help="problems per query type")
    beliefs.set_defaults(run=_bench_beliefs)

    nonlinear = benches.add_parser(
        "nonlinear", help="a Gaussian-process / ensemble update plus an MI choice among "
        "10,000 candidate pairs (N = 1000), next to particles, and the same choice by "
        "ranking error reduction")
    nonlinear.add_argument("--repeats", type=positive_count, default=5, metavar="R",
                           help="timed runs per belief (the best is printed)")
    nonlinear.set_defaults(run=_bench_nonlinear)

    for module in _COMMAND_MODULES:
        importlib.import_module(module).add_commands(commands)
    _name_flags(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``prefgym`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    limit_threads()
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        args.run(args)
    except (ValueError, TypeError) as error:
        print(f"prefgym: error: {_message(error, args.flags)}", file=sys.stderr)
        return 2
    except MemoryError:  # numpy's names the array's shape, not the option that made it
        print("prefgym: error: out of memory: these options need more than this machine "
              "has (a --budget, --pool-size or --size this large?)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("prefgym: interrupted", file=sys.stderr)
        return 130
    except _Terminated:
        print("prefgym: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except BrokenPipeError:
        if not _stdout_reader_gone():
            raise
        # What is still buffered for the gone reader would raise again at exit's flush.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 128 + signal.SIGPIPE
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
