"""Shared pieces of the subcommands: exit codes and argument types."""

from __future__ import annotations

import argparse

# a daemon died (3), or lost its CAN interface mid-run (4): defined with the launcher
from hil.daemons.launch import EXIT_BUS_DOWN as EXIT_BUS_DOWN
from hil.daemons.launch import EXIT_DAEMON_DIED as EXIT_DAEMON_DIED

#: Bad input (scenario, DBC, option): one line on stderr, this status.
EXIT_USAGE = 2
#: The command ran but its verdict failed (unstable run, loop below margins).
EXIT_VERDICT = 1


def positive_int(text: str) -> int:
    """argparse type: an integer ≥ 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be >= 1")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{v} must be a finite number > 0")
    return v
