"""Recorder: every frame on the bus into a python-can log file.

The file is written by python-can's own writers (BLF by default, ASC on
request), so ``can.LogReader`` and ``python -m can.player`` read it. In
lockstep every frame carries simulated time, so two runs with the same
seed produce byte-identical BLF files.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import can

SUFFIXES = (".blf", ".asc")


class Recorder:
    """Write frames to ``path`` (``.blf`` or ``.asc``); ``None`` only counts them.

    Every frame is logged on logical channel ``channel`` (0 → "CAN 1" in BLF,
    "1" in ASC), or on the one :meth:`write` is given: a scenario with several
    buses logs bus b on logical channel b (``can.LogReader`` gives it back as
    ``msg.channel == b``). The interface's channel *name* (a fresh virtual
    channel per run) must not leak into the log, or two identical runs would differ.
    """

    def __init__(self, path: Path | None, channel: int = 0) -> None:
        self.channel = channel
        if path is not None and path.suffix not in SUFFIXES:
            raise ValueError(f"CAN log {path}: suffix must be one of {', '.join(SUFFIXES)}")
        self.path = path
        self.count = 0
        self._writer: can.Listener | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = can.Logger(path)

    def write(self, msg: can.Message, channel: int | None = None) -> None:
        """Log ``msg`` on logical ``channel`` (default: the recorder's)."""
        self.count += 1
        msg.channel = self.channel if channel is None else channel
        if self._writer is not None:
            self._writer.on_message_received(msg)

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self._writer is not None:
            self._writer.stop()
            self._writer = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
