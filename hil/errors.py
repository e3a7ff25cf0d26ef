"""Exceptions of the HIL side (python-can style tree).

``HilError`` → ``HilInitializationError`` (a run cannot be set up) and
``HilTimeoutError`` (a peer did not answer; also a built-in ``TimeoutError``,
as python-can's ``CanTimeoutError`` is).
"""

from __future__ import annotations


class HilError(Exception):
    """Base of every error raised by the plant emulator, runner and CLI."""


class HilInitializationError(HilError):
    """The emulator or a run cannot be set up (bad scenario/bus/DBC combination)."""


class HilTimeoutError(HilError, TimeoutError):
    """A peer did not answer in time (daemon start-up, a thread that does not end)."""
