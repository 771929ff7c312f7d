"""argparse value types and option helpers shared by the ``prefgym`` sub-commands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

#: The largest count any option takes: larger ones overflow the C integers of numpy and torch.
MAX_COUNT = 2**31 - 1


def at_least(minimum: int, maximum: int = MAX_COUNT) -> Callable[[str], int]:
    """An argparse type: an integer from ``minimum`` to ``maximum``; anything else is an
    error naming the value."""
    if maximum != MAX_COUNT:
        wanted = f"an integer from {minimum} to {maximum}"
    else:
        wanted = "a positive integer" if minimum == 1 else f"an integer ≥ {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}")
        if value > maximum:
            bound = "" if maximum != MAX_COUNT else f" up to {maximum:,}"
            raise argparse.ArgumentTypeError(f"expected {wanted}{bound}, got {text!r}")
        return value

    return parse


def path_text(text: str) -> str:
    """An argparse type: a file or folder name, not empty (an empty one would mean the
    current folder or a default name)."""
    if not text:
        raise argparse.ArgumentTypeError("expected a file or folder name, got ''")
    return text


positive_count = at_least(1)
"""An integer ≥ 1."""


def count_or_all(text: str) -> int | str:
    """An argparse type: a positive integer, or ``"all"`` (every K-subset of the pool)."""
    if text == "all":
        return "all"
    try:
        return positive_count(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'all', got "
                                         f"{text!r}") from None


def all_as_none(value: int | str) -> int | None:
    """A :func:`count_or_all` value as the library takes it: None for ``"all"`` (every
    K-subset of the pool), else the count. (The option's own default may be None for "not
    given"; convert only a value that was given.)"""
    return None if value == "all" else value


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
