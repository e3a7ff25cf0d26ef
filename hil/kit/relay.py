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

In lockstep the plant waits for every robot's answer to its ``Sync``; an in-process run
never waits. When the relay withholds a robot's ``Sync`` (or delivers it corrupted, which
the robot must reject) the robot cannot answer, and when it withholds or corrupts a
command on its way to the plant that answer will not arrive: :meth:`FaultRelay.settled`
tells the plant so (``PlantOptions.settled``), and the plant goes on at once, as the
in-process run does, instead of waiting a reply timeout per withheld frame.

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

#: After a gap the relay made in a controller's SYNCs (withheld, corrupted, out of
#: sequence), the controller may take a few more SYNCs to trust the bus again before it
#: steps — ours needs one confirming SYNC after a gap longer than its hold budget. For
#: this many ticks after a gap, an answer that does not come within
#: :data:`ANSWER_GRACE_S` is taken as not coming.
RESYNC_TICKS = 3
#: How long the plant waits for such an answer (s): two orders of magnitude above a
#: controller process's answer time on a loaded 2-core machine, far below a reply timeout.
ANSWER_GRACE_S = 0.5

#: A ``Sync`` that reaches a controller intact but with a tick that does not advance (a
#: frozen or reordered one) is rejected by a controller that checks its ticks, as ours
#: does; one that does not check answers within milliseconds. The plant waits this long
#: for such an answer before it goes on (s).
STALE_SYNC_GRACE_S = 0.05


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
    clock : callable
        Monotonic clock (s), for :data:`STALE_SYNC_GRACE_S`.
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
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.scn = scn
        self.clock = clock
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
        # per port, the contract's E2E receiver of Sync as that port's controller runs it:
        # a Sync it rejects (CRC, repeated or out-of-sequence counter) cannot be answered
        self._sync_rx = {p.name: codec.receiver(K.SYNC) for p in ports}
        self._nodes = [
            _Restartable(self._restart.get(f"r{i + 1}"), self._power_cycled, f"r{i + 1}")
            for i in range(scn.n_robots)
        ]
        self.recorder = Recorder(log_path)
        self._sync_id = codec.frame_id(K.SYNC)
        self._plant_status_id = codec.frame_id(K.PLANT_STATUS)
        # the plant sends its PlantStatus right after the Sync of every status tick (as
        # PlantNode.begin_tick does): it belongs to that tick's burst
        self._status_every = max(1, round(codec.cycle_time_s(K.PLANT_STATUS) / self.T_s))
        self._burst_open = False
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
        # what each controller can answer (``settled``), per tick of the plant's Sync
        self._sync_seen = -1  # the last Sync that arrived from the plant
        self._delivered = -1  # the last tick whose burst went out to the controllers
        self._robot_port = {
            i: next(p.name for p in ports if f"r{i + 1}" in p.roles)
            for i in range(scn.n_robots)
            if any(f"r{i + 1}" in p.roles for p in ports)
        }
        self._cmd_robot = {codec.frame_id(K.MOTOR_CMD, i + 1): i for i in range(scn.n_robots)}
        # the plant's E2E receivers of the commands, fed what the plant is fed: a command it
        # will reject (CRC, counter, range) is an answer that will not arrive
        self._cmd_rx = {
            fid: codec.receiver(K.MOTOR_CMD, i + 1) for fid, i in self._cmd_robot.items()
        }
        self._expect: dict[str, int] = {}  # port → tick in which a fresh Sync reached it
        self._stale: dict[str, tuple[int, float]] = {}  # port → (tick, when) of a stale Sync
        self._last_sync: dict[str, int] = {}  # port → the highest Sync tick delivered to it
        self._withheld: dict[int, int] = {}  # robot → tick its command did not reach the plant
        self._gap: dict[str, int] = {}  # port → the last tick in which no fresh Sync reached it
        self._delivered_at: dict[str, float] = {}  # port → when its last fresh Sync went out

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
            if self._pending:
                self._close_burst()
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
            if self._burst_open and msg.arbitration_id == self._plant_status_id:
                self._pending.append(msg)
                self._close_burst()
                return
            if self._burst_open:
                self._close_burst()  # no PlantStatus came after all
            if kind in BEFORE_SYNC:
                self._pending.append(msg)
                return
            if msg.arbitration_id == self._sync_id and not msg.is_extended_id:
                tick = self._tick_of(msg)
                if tick is not None:
                    self.ticks_seen += 1
                    self._sync_seen = tick
                    self.injector.on_tick(tick, self._nodes, None)
                self._pending.append(msg)
                if tick is not None and tick % self._status_every == 0:
                    self._burst_open = True  # its PlantStatus follows at once
                    return
                self._close_burst()
                return
        self._deliver(src, [msg])

    def _close_burst(self) -> None:
        """Deliver the plant's burst of a tick to each proxy as one batch, as the in-process
        run does (frames a delay releases in this tick come after all of it)."""
        burst, self._pending = self._pending, []
        self._burst_open = False
        self._deliver(self.plant_port, burst)
        tick = self._delivered = self._sync_seen
        for name in self.ports:
            if name != self.plant_port and self._expect.get(name) != tick:
                self._gap[name] = tick

    def _deliver(self, src: str, msgs: list[can.Message]) -> None:
        """Record ``msgs`` (the wire) and hand them to every other port through its proxy."""
        for msg in msgs:
            self.recorder.write(self._stamped(msg))
        for name, port in self.ports.items():
            if name == src:
                continue
            for msg in msgs:
                self._inboxes[name].put(msg)
            proxy = self.proxies[name]
            outs = []
            while (out := proxy.recv(timeout=0.0)) is not None:
                outs.append(out)
                try:
                    port.bus.send(out)
                    self.frames_out[name] += 1
                except can.CanError as e:
                    self.errors.append(f"port {name}: send failed: {e}")
            if name == self.plant_port:
                self._note_command(msgs[0] if len(msgs) == 1 else None, outs)
            else:
                self._note_syncs(name, outs)

    def _power_cycled(self, role: str) -> None:
        """A restarted controller's E2E receive state starts afresh (crash fault)."""
        for p in self.ports.values():
            if p.roles == (role,):
                self._sync_rx[p.name] = self.codec.receiver(K.SYNC)
                self._last_sync.pop(p.name, None)

    def _note_syncs(self, port: str, outs: list[can.Message]) -> None:
        """Which of the Sync frames that reached ``port`` its controller can answer."""
        rx = self._sync_rx[port]
        for m in outs:
            if m.arbitration_id != self._sync_id or m.is_extended_id:
                continue
            if not rx.check(m.data).ok:
                continue  # the contract has it rejected (CRC, counter): no answer can come
            tick = self._tick_of(m)
            if tick is None:
                continue
            if tick > self._last_sync.get(port, -1):
                self._last_sync[port] = tick
                self._expect[port] = self._sync_seen
                self._delivered_at[port] = self.clock()
            else:
                self._stale[port] = (self._sync_seen, self.clock())

    def _note_command(self, msg: can.Message | None, outs: list[can.Message]) -> None:
        """Commands the plant will accept (its E2E and range checks) among ``outs``, and
        whether robot ``msg``'s command of this tick is not among them."""
        accepted = set()
        for o in outs:
            rx = self._cmd_rx.get(o.arbitration_id)
            if rx is None or o.is_extended_id:
                continue
            ok = rx.check(o.data).ok
            if ok:
                values = rx.decode(o.data)
                ok = self.codec.range_violation(K.MOTOR_CMD, values) is None
            if ok:
                accepted.add((o.arbitration_id, bytes(o.data)))
        if msg is None:
            return
        i = self._cmd_robot.get(msg.arbitration_id)
        if i is None or msg.is_extended_id:
            return
        if (msg.arbitration_id, bytes(msg.data)) not in accepted:
            self._withheld[i] = self._sync_seen

    def settled(self, k: int, i: int) -> bool:
        """Robot ``i``'s (0-based) answer to tick ``k`` will not reach the plant (lockstep).

        True when no fresh ``Sync`` that the contract's E2E check accepts reached its
        controller in tick ``k`` (withheld, delayed, corrupted, out of sequence, or its
        port crashed), or when its command of tick ``k`` was
        withheld, altered or invalid on its way to the plant; after
        :data:`STALE_SYNC_GRACE_S` also when only a stale ``Sync`` reached it, and after
        :data:`ANSWER_GRACE_S` when a fresh one reached it within :data:`RESYNC_TICKS` of
        a gap.
        """
        with self._lock:
            if self._delivered < k:
                return False  # the relay has not forwarded this tick's burst yet
            if self._delivered > k:
                return True
            port = self._robot_port.get(i)
            if port is None or self._withheld.get(i) == k:
                return True
            if self._expect.get(port) == k:
                gap = self._gap.get(port)
                if gap is not None and k - gap <= RESYNC_TICKS:
                    return self.clock() - self._delivered_at[port] > ANSWER_GRACE_S
                return False  # it got a fresh Sync: its answer is on its way
            stale = self._stale.get(port)
            if stale is not None and stale[0] == k:
                return self.clock() - stale[1] > STALE_SYNC_GRACE_S
            return True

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

    def __init__(
        self, restart: Callable[[], None] | None, cycled: Callable[[str], None], role: str
    ) -> None:
        self._restart = restart
        self._cycled = cycled
        self._role = role

    def restart(self, unexpected: bool = False) -> None:
        if self._restart is not None:
            self._restart()
            self._cycled(self._role)
