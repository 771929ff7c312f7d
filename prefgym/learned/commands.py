"""Sub-commands of ``prefgym`` (placeholder until the feature lands)."""

from __future__ import annotations

import argparse


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Add this module's sub-commands to the ``prefgym`` sub-command parser."""
