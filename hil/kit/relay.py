"""A CAN gateway between the plant's bus and each controller's bus that injects the run's faults.

A controller that runs as its own process cannot be handed a proxied bus object. So
the kit puts the plant on one bus and each controller on its own, and this relay
between them: every frame that arrives on one port is recorded (the CAN log is the
wire: frames as their senders sent them) and forwarded to every other port — through
the same :class:`~hil.faults.proxy.FaultyBus` proxy, driven by the same
:class:`~hil.faults.injector.FaultInjector`, that the in-process run puts between a
node and the bus. A fault that targets ``r1`` therefore acts on what robot 1's
controller receives, one that targets ``plant`` on what the plant receives, and
nothing inside anybody's code changes.

The fault clock is the plant's ``Sync``: the relay's tick is the last ``Sync`` it
forwarded, and the frames the plant sends before its ``Sync`` in a tick (supervisor,
sensors) are held back until that ``Sync`` arrives, so they are judged at their own
tick, as in the in-process run. Link faults act here (drop, burst, delay, jitter,
duplicate, reorder, corrupt, freeze, babble, spoof, crash); device faults (force
sensor saturation and bias) act on the plant's sensors, wherever the plant runs.

Two differences from the in-process run, both of ordering: the controllers' frames of
one tick reach the relay in whatever order their processes answer (a probabilistic
fault on what the plant receives may then draw its random numbers for them in another
order), and a babbling node's arbitration admits frames in their order of arrival
within a period (the in-process proxy sees a tick's frames together and admits them
in id order).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from config import Scenario
from config.faults import Crash, Spoof
from dbc import Codec, MessageKind
from hil.errors import HilInitializationError
from hil.faults.injector import FaultInjector
from hil.faults.proxy import FaultyBus
from hil.run.recorder import Recorder

K = MessageKind
log = logging.getLogger(__name__)

#: Longest blocking receive of a port's reader thread (s): bounds how long a stop waits.
POLL_S = 0.05

#: The plant's frames that precede its ``Sync`` in a tick (held until that Sync).
BEFORE_SYNC = frozenset({K.SUPERVISOR, K.ODOMETRY, K.FORCE})


@dataclass
class Port:
    """One side of the relay: a bus and the nodes behind it.

    Attributes
    ----------
    name : str
        ``plant``, ``r1`` … (a port with one node is named after it), or ``robots``.
    bus : can.BusABC
        The relay's own connection to that bus.
    roles : tuple of str
        The nodes behind it (``("plant",)``, ``("r1",)``, ``("r1", "r2")``).
    """

    name: str
    bus: can.BusABC
    roles: tuple[str, ...]


class _Inbox(can.BusABC):
    """The inner bus of one port's fault proxy: frames the relay hands it, sends into the relay."""

    def __init__(self, relay: FaultRelay, port: str) -> None:
        self._relay = relay
        self._port = port
        self._q: deque[can.Message] = deque()
        self.channel_info = f"relay inbox {port}"
        super().__init__(channel=port)

    def put(self, msg: can.Message) -> None:
        self._q.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self._q.popleft() if self._q else None), True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        # a sender tapping the bus at this port (the injector's spoofer): on the wire
        self._relay.inject(msg, self._port)


class FaultRelay:
    """Forward every frame between ``ports``, through the faults of ``scn``, and record the wire.

    Parameters
    ----------
    scn : Scenario
        Its ``faults`` are the link faults the relay applies (device faults: none here).
    codec : Codec
        The bus contract.
    ports : sequence of Port
        The plant's port (role ``plant``) and the controllers'.
    log_path : Path, optional
        The CAN log of the wire (``.blf``/``.asc``); ``None`` only counts.
    lockstep : bool
        Stamp logged frames with simulated time (tick · T_s), else with the wall clock.
    restart : mapping of str to callable, optional
        Per robot role, how to power-cycle its controller when a crash fault ends
        (``crash`` with ``restart_after_s``).
    """

    def __init__(
        self,
        scn: Scenario,
        codec: Codec,
        ports: Sequence[Port],
        *,
        log_path: Path | None = None,
        lockstep: bool = True,
        restart: Mapping[str, Callable[[], None]] | None = None,
    ) -> None:
        self.scn = scn
        self.codec = codec
        self.T_s = scn.timing.T_s
        self.lockstep = lockstep
        self.ports = {p.name: p for p in ports}
        if len(self.ports) != len(ports):
            raise HilInitializationError("relay: two ports with the same name")
        plant = [p for p in ports if "plant" in p.roles]
        if len(plant) != 1 or plant[0].roles != ("plant",):
            raise HilInitializationError("relay: the plant needs a port of its own")
        self.plant_port = plant[0].name
        self._check_faults(scn, ports, restart or {})
        self.injector = FaultInjector(scn, codec)
        self.proxies: dict[str, FaultyBus] = {}
        self._inboxes: dict[str, _Inbox] = {}
        for p in ports:
            role = p.roles[0] if len(p.roles) == 1 else f"shared:{p.name}"
            box = _Inbox(self, p.name)
            self._inboxes[p.name] = box
            self.proxies[p.name] = self.injector.bus_wrapper(role, box)  # type: ignore[assignment]
        self._restart = dict(restart or {})
        self._nodes = [_Restartable(self._restart.get(f"r{i + 1}")) for i in range(scn.n_robots)]
        self.recorder = Recorder(log_path)
        self._sync_id = codec.frame_id(K.SYNC)
        self._sync_rx = codec.receiver(K.SYNC)
        self._q: queue.Queue[tuple[str, can.Message]] = queue.Queue()
        self._pending: list[can.Message] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.frames_in: Counter[str] = Counter()
        self.frames_out: Counter[str] = Counter()
        self.dropped_from_crashed = 0
        self.errors: list[str] = []
        self.ticks_seen = 0
        self._lock = threading.Lock()

    # ------------------------------------------------------------ set-up
    @staticmethod
    def _check_faults(
        scn: Scenario, ports: Sequence[Port], restart: Mapping[str, Callable[[], None]]
    ) -> None:
        alone = {p.roles[0] for p in ports if len(p.roles) == 1}
        behind = {r for p in ports for r in p.roles}
        for j, f in enumerate(scn.faults):
            tgt = getattr(f, "target", None)
            if tgt in (None, "bus"):
                pass
            elif tgt not in behind:
                raise HilInitializationError(f"faults[{j}] ({f.kind}) targets {tgt}: no such node")
            elif tgt not in alone and f.kind not in ("saturate", "bias"):
                raise HilInitializationError(
                    f"faults[{j}] ({f.kind}) targets {tgt}, whose controller shares its bus with "
                    "others: a fault between the bus and one controller needs that controller on "
                    "a bus of its own (per-robot channels)"
                )
            if isinstance(f, Crash) and f.restart_after_s is not None and f.target not in restart:
                raise HilInitializationError(
                    f"faults[{j}] (crash of {f.target}, restart_after_s = {f.restart_after_s}): "
                    "the kit cannot power-cycle a controller it did not start"
                )
            if isinstance(f, Spoof):
                taps = [r for r in alone if r.startswith("r") and r != f"r{f.robot}"]
                if not taps:
                    raise HilInitializationError(
                        f"faults[{j}] (spoof of robot {f.robot}): the spoofer taps the bus at "
                        "another robot's connection; no other robot has a port of its own"
                    )

    def start(self) -> None:
        """Start the reader threads and the forwarding thread."""
        for p in self.ports.values():
            t = threading.Thread(target=self._read, args=(p,), name=f"relay-rx:{p.name}")
            t.daemon = True
            t.start()
            self._threads.append(t)
        t = threading.Thread(target=self._forward, name="relay")
        t.daemon = True
        t.start()
        self._threads.append(t)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Forward what is queued, then stop every thread and close the CAN log."""
        deadline = time.monotonic() + timeout_s
        while not self._q.empty() and time.monotonic() < deadline:
            time.sleep(0.01)
        self._stop.set()
        for t in self._threads:
            t.join(max(deadline - time.monotonic(), 0.1))
        with self._lock:
            for m in self._pending:
                self._deliver(self.plant_port, m)
            self._pending.clear()
        self.recorder.close()
        for proxy in self.proxies.values():
            proxy.shutdown()  # and its inbox; the ports' buses belong to the caller
        alive = [t.name for t in self._threads if t.is_alive()]
        if alive:
            self.errors.append(f"relay threads did not stop: {', '.join(alive)}")

    # ------------------------------------------------------------ threads
    def _read(self, port: Port) -> None:
        bus = port.bus
        while not self._stop.is_set():
            try:
                msg = bus.recv(timeout=POLL_S)
            except (can.CanError, OSError) as e:
                self.errors.append(f"port {port.name}: receive failed: {e}")
                time.sleep(POLL_S)
                continue
            if msg is not None:
                self._q.put((port.name, msg))

    def _forward(self) -> None:
        while not self._stop.is_set():
            try:
                src, msg = self._q.get(timeout=POLL_S)
            except queue.Empty:
                continue
            try:
                with self._lock:
                    self._arrive(src, msg)
            except Exception as e:  # one bad frame must not stop the relay; reported
                log.exception("relay: frame %s from %s", msg, src)
                self.errors.append(f"frame 0x{msg.arbitration_id:03X} from {src}: {e!r}")

    # ------------------------------------------------------------ frames
    def inject(self, msg: can.Message, port: str) -> None:
        """A frame put on the wire at ``port`` by the relay's own fault injector (spoofer)."""
        self._q.put((port, msg))

    def _arrive(self, src: str, msg: can.Message) -> None:
        if self.proxies[src].crashed:
            self.dropped_from_crashed += 1  # a crashed node sends nothing
            return
        self.frames_in[src] += 1
        if src == self.plant_port:
            kind = self._kind(msg.arbitration_id)
            if kind in BEFORE_SYNC:
                self._pending.append(msg)
                return
            if msg.arbitration_id == self._sync_id and not msg.is_extended_id:
                tick = self._tick_of(msg)
                if tick is not None:
                    self.ticks_seen += 1
                    self.injector.on_tick(tick, self._nodes, None)
                pending, self._pending = self._pending, []
                for m in pending:
                    self._deliver(src, m)
        self._deliver(src, msg)

    def _deliver(self, src: str, msg: can.Message) -> None:
        """Record ``msg`` (the wire) and hand it to every other port through its proxy."""
        self.recorder.write(self._stamped(msg))
        for name, port in self.ports.items():
            if name == src:
                continue
            self._inboxes[name].put(msg)
            proxy = self.proxies[name]
            while (out := proxy.recv(timeout=0.0)) is not None:
                try:
                    port.bus.send(out)
                    self.frames_out[name] += 1
                except can.CanError as e:
                    self.errors.append(f"port {name}: send failed: {e}")

    def _stamped(self, msg: can.Message) -> can.Message:
        t = self.injector.tick * self.T_s if self.lockstep else time.time()
        return can.Message(
            timestamp=t,
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
            dlc=msg.dlc,
            data=bytes(msg.data),
        )

    def _kind(self, frame_id: int) -> MessageKind | None:
        try:
            return self.codec.identify(frame_id)[0]
        except Exception:
            return None

    def _tick_of(self, msg: can.Message) -> int | None:
        """The tick of a plant ``Sync`` (a stateless decode: the relay is not a receiver)."""
        if not self.codec.verify_crc(msg.arbitration_id, msg.data):
            return None
        return int(self.codec.decode(msg.arbitration_id, msg.data).values["Tick"])

    def report(self) -> dict[str, Any]:
        """What the relay did (JSON-serialisable)."""
        return {
            "ports": {n: list(p.roles) for n, p in self.ports.items()},
            "frames_in": dict(self.frames_in),
            "frames_out": dict(self.frames_out),
            "frames_recorded": self.recorder.count,
            "dropped_from_crashed": self.dropped_from_crashed,
            "ticks_seen": self.ticks_seen,
            "faults": [
                {"kind": st.kind, "affected": st.affected, **st.details}
                for st in self.injector.stats
            ],
            "errors": list(self.errors),
        }


class _Restartable:
    """What the injector calls ``restart`` on when a crashed node comes back."""

    def __init__(self, restart: Callable[[], None] | None) -> None:
        self._restart = restart

    def restart(self, unexpected: bool = False) -> None:
        if self._restart is not None:
            self._restart()
