"""The bus as one node sees it: a python-can bus proxy that applies frame faults on receive.

It changes what the node *receives* (drop, burst, delay, jitter, duplicate,
reorder, corrupt, freeze; a crashed node receives and sends nothing), never
what is on the bus, so the CAN log stays the wire.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import can

from config.faults import Burst, Corrupt, Delay, Drop, Duplicate, Freeze, Jitter, Reorder
from dbc import DecodeError, MessageKind
from dbc.e2e import protect

if TYPE_CHECKING:
    from hil.faults.injector import FaultInjector

K = MessageKind

#: The faults a proxy applies to received frames.
FrameFault = Drop | Burst | Delay | Jitter | Duplicate | Reorder | Corrupt | Freeze


class FaultyBus(can.BusABC):
    """The bus as one node sees it, with faults applied to what it receives.

    While the node is crashed nothing gets through in either direction and
    whatever arrives is lost (a crashed ECU's receive buffer).
    """

    def __init__(self, bus: can.BusABC, role: str, injector: FaultInjector) -> None:
        self._bus = bus
        self.role = role
        self._inj = injector
        self._ready: deque[can.Message] = deque()
        self._held: list[tuple[int, int, can.Message]] = []  # (release tick, seq, msg)
        self._seq = 0
        self._reorder: dict[int, can.Message] = {}
        self._frozen: dict[tuple[int, int], bytearray] = {}  # (fault idx, id) → payload
        self._burst_left: dict[int, int] = {}
        self._burst_next: dict[int, float] = {}
        self.crashed = False
        self.dropped_sends = 0
        self.channel_info = f"faulty({role}) {bus.channel_info}"
        super().__init__(channel=role)

    # -------------------------------------------------------------- io
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.crashed:
            self.dropped_sends += 1
            return
        self._bus.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        inj = self._inj
        batch = []
        while (m := self._bus.recv(timeout=0.0)) is not None:
            batch.append(m)
        if batch and inj.arbiter is not None:
            ok = inj.arbiter.admit(inj.tick, inj.t, batch)
            batch = [m for m, keep in zip(batch, ok, strict=True) if keep]
        if self.crashed:
            self._ready.clear()
            self._held.clear()
            return None, True
        for m in batch:
            self._arrive(m)
        if self._held:
            due = sorted(h for h in self._held if h[0] <= inj.tick)
            if due:
                self._held = [h for h in self._held if h[0] > inj.tick]
                self._ready.extend(m for _, _, m in due)
        if self._ready:
            return self._ready.popleft(), True
        return None, True

    def shutdown(self) -> None:
        super().shutdown()
        self._bus.shutdown()

    # ---------------------------------------------------------- faults
    def _arrive(self, msg: can.Message) -> None:
        inj = self._inj
        try:
            kind, robot = inj.codec.identify(msg.arbitration_id)
        except DecodeError:
            kind, robot = None, None
        if self.role == "plant" and kind is K.MOTOR_CMD and len(msg.data) >= 2:
            inj.sniff(msg)
        out: list[can.Message] = [msg]
        for j, f in inj.frame_faults(self.role, kind, robot):
            if not f.active(inj.t):
                continue
            out = self._apply(j, f, out, kind)
            if not out:
                return
        for m in out:
            self._ready.append(m)

    def _apply(
        self, j: int, f: FrameFault, msgs: list[can.Message], kind: MessageKind | None
    ) -> list[can.Message]:
        inj = self._inj
        rng = inj.rngs[j]
        st = inj.stats[j]
        out: list[can.Message] = []
        for m in msgs:
            if isinstance(f, Drop):
                if rng.random() < f.probability:
                    st.affected += 1
                    continue
            elif isinstance(f, Burst):
                nxt = self._burst_next.setdefault(j, f.start_s)
                if inj.t >= nxt:
                    self._burst_left[j] = f.burst_frames
                    self._burst_next[j] = nxt + f.every_s * (1 + int((inj.t - nxt) / f.every_s))
                if self._burst_left.get(j, 0) > 0:
                    self._burst_left[j] -= 1
                    st.affected += 1
                    continue
            elif isinstance(f, Delay | Jitter):
                d = f.delay_ticks if isinstance(f, Delay) else rng.randint(0, f.max_ticks)
                if d > 0:
                    st.affected += 1
                    self._seq += 1
                    self._held.append((inj.tick + d, self._seq, m))
                    continue
            elif isinstance(f, Duplicate):
                if rng.random() < f.probability:
                    st.affected += 1
                    out.append(m)
            elif isinstance(f, Reorder):
                prev = self._reorder.pop(j, None)
                if prev is not None:
                    out.extend([m, prev])  # the held frame comes after its successor
                    continue
                if rng.random() < f.probability:
                    st.affected += 1
                    self._reorder[j] = m
                    continue
            elif isinstance(f, Corrupt):
                if rng.random() < f.probability and len(m.data):
                    st.affected += 1
                    data = bytearray(m.data)
                    for b in rng.sample(range(8 * len(data)), min(f.bits, 8 * len(data))):
                        data[b // 8] ^= 1 << (b % 8)
                    m = copy_frame(m, bytes(data))
                    if kind is not None and inj.codec.is_protected(kind):
                        if inj.codec.verify_crc(m.arbitration_id, m.data):
                            # CRC-8 has Hamming distance 3 here: ≥ 3 flipped bits escape it
                            # about once in 256; counted, never hidden
                            st.details["crc_escapes"] = st.details.get("crc_escapes", 0) + 1
            elif isinstance(f, Freeze):
                key = (j, m.arbitration_id)
                frozen = self._frozen.get(key)
                if frozen is None:
                    self._frozen[key] = bytearray(m.data)  # the last good payload
                else:
                    st.affected += 1
                    if f.advance_counter and kind is not None and inj.codec.is_protected(kind):
                        counter = int(m.data[1]) & 0x0F  # keep the live counter, stale content
                        buf = bytearray(frozen)
                        protect(buf, inj.data_id(m.arbitration_id), counter)
                        m = copy_frame(m, bytes(buf))
                    else:
                        m = copy_frame(m, bytes(frozen))
            out.append(m)
        return out


def copy_frame(m: can.Message, data: bytes) -> can.Message:
    return can.Message(
        timestamp=m.timestamp,
        arbitration_id=m.arbitration_id,
        is_extended_id=m.is_extended_id,
        data=data,
        channel=m.channel,
    )
