"""argparse value types shared by the ``prefgym`` sub-commands."""

from __future__ import annotations

import argparse


def positive_count(text: str) -> int:
    """An integer ≥ 1; anything else is an argparse error naming the value."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value
