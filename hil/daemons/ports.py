"""The plant daemon on several buses: one :class:`~firmware_model.bus.BusPort` per bus, used as one.

The plant emulator is on every bus of a scenario (``buses:``): robot i's frames go
out on robot i's bus only, the global ones (Sync, PlantStatus, PlantTiming, the
lockstep supervisor's frames) on every bus, each bus with its own copy
(:class:`~hil.run.bus.BusLayout`). A receive takes the next frame from whichever bus
has one and says which (:attr:`PortGroup.last_bus`): the plant node keeps one E2E
receiver per bus for the global frames it reads.

python-can has no receive over several buses for every interface (the virtual bus
has no file descriptor to wait on), so a blocking receive polls: every bus without
waiting, then a short blocking receive on one bus in turn (:data:`POLL_SLICE_S`).
One bus is the single port itself, unchanged.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import can

from firmware_model.bus import BusPort
from firmware_model.scheduler import Clock
from hil.run.bus import BusLayout

#: Longest a frame already waiting on one bus waits while a blocking receive waits on
#: another (s). A tenth of the shipped 2 ms control period: a lockstep plant on several
#: buses still collects every answer well inside the period, and the poll costs at most
#: 5000 short waits per second of idle time.
POLL_SLICE_S = 2e-4


class PortGroup:
    """Several buses' ports as one: frames routed by id on send, merged on receive.

    Parameters
    ----------
    ports : sequence of BusPort
        One per bus, in the scenario's bus order (index = bus = logical log channel).
    layout : BusLayout
        Which frame ids go on which bus.
    clock : callable
        Monotonic clock (s), for the bounded blocking receive.
    slice_s : float
        The poll slice of a blocking receive over several buses (s).
    """

    def __init__(
        self,
        ports: Sequence[BusPort],
        layout: BusLayout,
        clock: Clock,
        slice_s: float = POLL_SLICE_S,
    ) -> None:
        if len(ports) != layout.n:
            raise ValueError(f"{len(ports)} ports for {layout.n} buses {layout.names}")
        if not slice_s > 0:
            raise ValueError(f"slice_s = {slice_s}: must be > 0 s")
        self.ports = list(ports)
        self.layout = layout
        self.clock = clock
        self.slice_s = slice_s
        #: bus of the frame the last :meth:`recv` returned
        self.last_bus = 0
        self._next = 0

    @property
    def frames_sent(self) -> int:
        """Frames sent, every bus's copy counted (each is a frame on a wire)."""
        return sum(p.frames_sent for p in self.ports)

    @property
    def frames_received(self) -> int:
        return sum(p.frames_received for p in self.ports)

    @property
    def send_errors(self) -> int:
        return sum(p.send_errors for p in self.ports)

    @property
    def down(self) -> str | None:
        """Why the first bus that went down did (``None`` while every bus is up)."""
        return next((p.down for p in self.ports if p.down), None)

    def send(self, frames: list[can.Message], stamp: float | None = None) -> None:
        """Send each of ``frames`` on its bus(es): a copy per bus (stamped with ``stamp``)."""
        if len(self.ports) == 1:
            self.ports[0].send(frames, stamp)
            return
        for m in frames:
            for j, b in enumerate(self.layout.route(m.arbitration_id)):
                self.ports[b].send([m if j == 0 else copy.copy(m)], stamp)

    def recv(self, timeout: float) -> can.Message | None:
        """The next frame from any bus within ``timeout`` (s), or ``None``; see :attr:`last_bus`."""
        ports = self.ports
        n = len(ports)
        if n == 1:
            return ports[0].recv(timeout)
        deadline = self.clock() + timeout
        while True:
            for j in range(n):
                b = (self._next + j) % n
                msg = ports[b].recv(0.0)
                if msg is not None:
                    return self._got(b, msg)
            remaining = deadline - self.clock()
            if remaining <= 0.0:
                return None
            b = self._next
            msg = ports[b].recv(min(remaining, self.slice_s))
            if msg is not None:
                return self._got(b, msg)
            self._next = (b + 1) % n

    def _got(self, b: int, msg: can.Message) -> can.Message:
        self.last_bus = b
        self._next = (b + 1) % len(self.ports)  # the other buses first next time
        return msg
