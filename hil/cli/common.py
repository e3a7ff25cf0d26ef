"""Shared pieces of the subcommands: exit codes and argument types."""

from __future__ import annotations

import argparse
from typing import Any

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


#: ``--guard`` choices: the firmware's passivity guard around PVFC (``controller.guard.mode``)
GUARD_MODES = ("off", "rotation", "tdpa")


def add_guard_option(p: argparse.ArgumentParser) -> None:
    """``--guard MODE``: override the scenario's ``controller.guard.mode``."""
    p.add_argument(
        "--guard",
        choices=GUARD_MODES,
        default=None,
        help="override the scenario's passivity guard around PVFC (controller.guard.mode): "
        "rotation = energy-consistent discretisation, tdpa = passivity observer/controller",
    )


def with_guard(scn: Any, mode: str | None) -> Any:
    """``scn`` with ``controller.guard.mode`` = ``mode`` (unchanged when None)."""
    if mode is None:
        return scn
    import config

    return config.with_overrides(scn, {"controller.guard.mode": mode})
