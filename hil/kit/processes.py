"""The processes a kit run starts: one per robot's controller (and the plant, when it is a process).

Each is a :class:`~hil.daemons.launch.Daemon` (stdout and stderr to a log file in the
run's directory), ended by the kit only: by its own process handle, SIGTERM first,
SIGKILL after a bound.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hil.daemons.launch import Daemon
from hil.errors import HilInitializationError, HilTimeoutError

#: How often the kit looks at a ready file or a process (s).
POLL_S = 0.02


class ControllerProcess:
    """Robot ``robot``'s controller as a process.

    Parameters
    ----------
    name : str
        ``r1`` …
    argv : list of str
        The command, placeholders substituted.
    log_path : Path
        stdout and stderr.
    ready_file : Path, optional
        Written by the process once it listens (``{ready_file}``).
    env : mapping, optional
        Extra environment variables.
    """

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        log_path: Path,
        ready_file: Path | None,
        env: Mapping[str, str] | None = None,
    ) -> None:
        self.name = name
        self.daemon = Daemon(name, list(argv), log_path)
        self.ready_file = ready_file
        self.env = {**os.environ, **(env or {})}
        self.exits: list[int] = []  # exit statuses of earlier lives (crash faults)
        self.killed_by_kit = False

    def start(self) -> None:
        if self.ready_file is not None:
            self.ready_file.unlink(missing_ok=True)
        self.daemon.close()
        try:
            self.daemon.start(self.env)
        except OSError as e:
            raise HilInitializationError(
                f"{self.name}: cannot start {self.daemon.argv[0]!r}: {e.strerror}"
            ) from e

    @property
    def ready(self) -> bool:
        return self.ready_file is not None and self.ready_file.exists()

    def poll(self) -> int | None:
        return self.daemon.poll()

    def restart(self) -> None:
        """Power-cycle: kill the process now and start it again (a crash fault's restart)."""
        code = self._kill()
        if code is not None:
            self.exits.append(code)
        self.start()

    def _kill(self) -> int | None:
        p = self.daemon.proc
        if p is None:
            return None
        if p.poll() is None:
            self.killed_by_kit = True
            p.kill()
        return p.wait()

    def wait(self) -> int:
        """Until the process exits; its exit status."""
        p = self.daemon.proc
        if p is None:
            raise HilInitializationError(f"{self.name}: not started")
        return p.wait()

    def report(self) -> dict[str, Any]:
        p = self.daemon.proc
        code = None if p is None else p.poll()
        return {
            "argv": self.daemon.argv,
            "pid": None if p is None else p.pid,
            "exit": code,
            "killed_by_kit": self.killed_by_kit,
            "earlier_exits": list(self.exits),
            "log": str(self.daemon.log_path),
        }

    def tail(self, lines: int = 5) -> str:
        return self.daemon.tail(lines)


def stop_all(procs: Sequence[ControllerProcess], grace_s: float, term_s: float) -> None:
    """Let every process end by itself for ``grace_s``, then SIGTERM; SIGKILL after ``term_s``."""
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline and any(p.poll() is None for p in procs):
        time.sleep(POLL_S)
    for p in procs:
        p.daemon.signal(signal.SIGTERM)
    deadline = time.monotonic() + term_s
    while time.monotonic() < deadline and any(p.poll() is None for p in procs):
        time.sleep(POLL_S)
    for p in procs:
        if p.poll() is None:
            p._kill()
        p.daemon.close()


def wait_ready(procs: Sequence[ControllerProcess], timeout_s: float, after_s: float | None) -> None:
    """Block until every process is ready (its ready file, or ``after_s`` after the start).

    Raises
    ------
    HilInitializationError
        A process exited before it was ready (its log's last lines in the message).
    HilTimeoutError
        Not ready within ``timeout_s``.
    """
    t0 = time.monotonic()
    pending = list(procs)
    while pending:
        for p in list(pending):
            code = p.poll()
            if code is not None:
                tail = p.tail(3).replace("\n", " | ")
                raise HilInitializationError(
                    f"{p.name}: {p.daemon.argv[0]} exited with {code} before it was ready"
                    + (f": {tail}" if tail else "")
                    + f" (log: {p.daemon.log_path})"
                )
            if p.ready_file is not None:
                if p.ready:
                    pending.remove(p)
            elif after_s is not None and time.monotonic() - t0 >= after_s:
                pending.remove(p)
        if not pending:
            return
        if time.monotonic() - t0 > timeout_s:
            names = ", ".join(p.name for p in pending)
            raise HilTimeoutError(
                f"controller process(es) {names} not ready after {timeout_s} s "
                f"(no ready file; logs in {pending[0].daemon.log_path.parent})"
            )
        time.sleep(POLL_S)
