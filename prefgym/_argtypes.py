"""argparse value types and option helpers shared by the ``prefgym`` sub-commands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any


def at_least(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer ≥ ``minimum`` (and ≤ ``maximum`` when given); anything
    else is an error naming the value."""
    if maximum is not None:
        wanted = f"an integer from {minimum} to {maximum}"
    else:
        wanted = "a positive integer" if minimum == 1 else f"an integer ≥ {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}")
        return value

    return parse


positive_count = at_least(1)
"""An integer ≥ 1."""


def count_or_all(text: str) -> int | str:
    """An argparse type: a positive integer, or ``"all"`` (every K-subset of the pool)."""
    return "all" if text == "all" else positive_count(text)


def add_deprecated(parser: argparse.ArgumentParser, old: str, new: str) -> None:
    """Accept ``old`` as a hidden, deprecated spelling of ``parser``'s option ``new``: it sets
    the same value and prints a one-line warning on stderr."""
    target = next(a for a in parser._actions if new in a.option_strings)

    class Deprecated(argparse.Action):
        def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
            print(f"prefgym: warning: {old} is deprecated; use {new}", file=sys.stderr)
            setattr(namespace, self.dest, values)

    parser.add_argument(old, dest=target.dest, type=target.type, nargs=target.nargs,
                        choices=target.choices, metavar=target.metavar, action=Deprecated,
                        help=argparse.SUPPRESS)
