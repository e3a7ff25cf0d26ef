"""The plant daemon's lockstep protocol: after each tick's frames, wait for every robot's answer.

Per tick the plant sends its sensor frames and SYNC, then blocks until every
answering controller has sent its ``R{i}_MotorCmd`` (and, on its Status
ticks, its ``R{i}_Status``) or ``reply_timeout_s`` has passed. A robot that
timed out is *silent*: it is not waited for again until it answers (its
emulated motor driver's watchdog cuts its torque meanwhile). After the last
tick, :meth:`LockstepWait.shutdown_frames` waits (bounded) for every
controller's motors-off command and last status, so the CAN log ends the same
way every run.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any

import can

from firmware_model.scheduler import Clock

log = logging.getLogger(__name__)

#: How long a robot's status may trail its command before it is no longer awaited (s).
STATUS_GRACE_S = 0.05

#: ``recv(timeout, handle)``: the daemon's receive; ``handle=False`` only records the frame.
Recv = Callable[..., can.Message | None]


class LockstepWait:
    """Which robots the plant waits for, and how long.

    Parameters
    ----------
    n : int
        Robots.
    status_every : int
        Ticks between two ``R{i}_Status`` of a controller (as the node sends them).
    recv : callable
        The daemon's receive (``recv(timeout, handle=True)``).
    clock : callable
        Monotonic clock (s).
    poll_s : float
        Longest blocking receive (s).
    stop : threading.Event
        Ends any wait.
    events : list of dict
        Where reply timeouts and status-alignment events are appended.
    settled : callable, optional
        ``settled(k, i)``: robot ``i``'s (0-based) answer to tick ``k`` will not arrive,
        and that is known (a relay between the plant and the robot withheld its SYNC,
        or its command, on purpose: fault injection). Such a robot is not waited for in
        that tick, as an in-process run would not wait for it either.
    """

    def __init__(
        self,
        n: int,
        status_every: int,
        recv: Recv,
        clock: Clock,
        poll_s: float,
        stop: threading.Event,
        events: list[dict[str, Any]],
        settled: Callable[[int, int], bool] | None = None,
    ) -> None:
        self.n = n
        self.status_every = status_every
        self._recv = recv
        self._clock = clock
        self.poll_s = poll_s
        self.stop = stop
        self.events = events
        self.silent: set[int] = set()
        self.reply_timeouts = [0] * n
        self.status_aligned = [True] * n
        self.status_seen = [False] * n  # set by the daemon when a robot's status arrives
        self.final_tick = False
        self.settled = settled
        self.excused = [0] * n  # ticks not waited for because ``settled`` said so

    def commands(self, k: int, cmds: list[int], timeout: float, last: bool = False) -> None:
        """Block until every answering robot's command of tick ``k`` is in.

        ``cmds`` are the plant node's per-robot command counts of this tick
        (updated as the daemon receives). On the ticks a controller also sends
        its status (every Status cycle, counted from its first tick) the status
        is awaited too, so what the plant (and its supervisor) knows at the
        next tick does not depend on the transport's interleaving. A status
        that does not follow within ``STATUS_GRACE_S`` of the command is not
        awaited again for that robot.
        """
        self.final_tick = last
        status_due = k % self.status_every == 0
        seen = self.status_seen
        for i in range(self.n):
            seen[i] = False
        expect = [i for i in range(self.n) if i not in self.silent]
        deadline = self._clock() + timeout
        grace: float | None = None
        settled = self.settled
        while not self.stop.is_set():
            if settled is not None:
                gone = [i for i in expect if not cmds[i] and settled(k, i)]
                for i in gone:
                    self.excused[i] += 1
                expect = [i for i in expect if i not in gone]
            expect = [
                i
                for i in expect
                if not cmds[i] or (status_due and self.status_aligned[i] and not seen[i])
            ]
            if not expect:
                break
            now = self._clock()
            if grace is None and all(cmds[i] for i in expect):
                grace = now + STATUS_GRACE_S
            if grace is not None and now > grace:
                for i in expect:
                    self.status_aligned[i] = False
                    self.events.append({"robot": i + 1, "event": "status_not_awaited", "tick": k})
                break
            remaining = deadline - now
            if remaining <= 0.0:
                for i in expect:
                    if cmds[i]:
                        continue
                    self.silent.add(i)
                    self.reply_timeouts[i] += 1
                    log.warning(
                        "plant: robot %d did not answer tick %d within %.3g s", i + 1, k, timeout
                    )
                    self.events.append({"robot": i + 1, "event": "reply_timeout", "tick": k})
                break
            self._recv(min(remaining, self.poll_s))
        # what follows the last tick's answers is the controllers' shutdown: left for
        # shutdown_frames; otherwise whatever else is already here belongs to this tick
        while not last and self._recv(0.0) is not None:
            pass
        for i in sorted(self.silent):
            if cmds[i]:
                self.silent.discard(i)
                self.events.append({"robot": i + 1, "event": "answering", "tick": k})

    def shutdown_frames(
        self, cmd_ids: Mapping[int, int], status_ids: Mapping[int, int], timeout: float
    ) -> None:
        """After the last tick: each answering robot's motors-off command, then its last status.

        ``cmd_ids``/``status_ids`` map a frame id to its robot (0-based). The
        frames are recorded only: the physics is over, and the plant node would
        count a second command in its last tick as a conflicting source.
        """
        phase = {i: 0 for i in range(self.n) if i not in self.silent}
        deadline = self._clock() + timeout
        while phase and not self.stop.is_set() and self._clock() < deadline:
            msg = self._recv(min(self.poll_s, max(deadline - self._clock(), 0.0)), handle=False)
            if msg is None:
                continue
            aid = msg.arbitration_id
            if aid in cmd_ids and cmd_ids[aid] in phase:
                phase[cmd_ids[aid]] = 1
            elif aid in status_ids and phase.get(status_ids[aid]) == 1:
                del phase[status_ids[aid]]
