"""The controller of one robot as a long-lived process on a python-can bus.

:class:`ControllerDaemon` drives one :class:`~firmware_model.node.ControllerNode`
(transport-free) from a real bus, in one of two time modes:

``lockstep``
    SYNC-driven and as fast as the plant goes: block on the bus, hand every
    frame to the node, step on each SYNC (simulated time ``tick · T_s``),
    send the answer. Frames between SYNC k−1 and SYNC k belong to tick k.
    A wall-clock watchdog notices a silent plant (no SYNC for
    ``plant_timeout_s``), latches ``PLANT_TIMEOUT`` and steps, so the node
    commands its safe stop; it repeats that step every timeout while the
    plant stays silent. The run ends after the scenario's last tick.

``realtime``
    Its own fixed-rate loop (:class:`~firmware_model.scheduler.FixedRateLoop`)
    at the scenario's control rate, phase-locked once to the plant: from the
    arrival times of the plant's first ``lock_syncs`` SYNCs (the earliest one
    is nearest the plant's grid: plant tick j ↔ ``base + j·T_s``) its
    deadlines sit ``phase · T_s`` after the plant's frames arrive, so they are
    in when the loop drains the bus and its command reaches the plant well
    before the plant's next deadline. Each tick: drain the bus into the node
    (each plant frame at its tick's time on that grid, so the node sees the
    true sample spacing whatever the transport's jitter), step, send (frames
    stamped with the wall clock, as python-can's interfaces stamp received
    frames), and every ``R{i}_Timing`` cycle the loop's statistics. A plant
    silent for ``plant_timeout_s`` latches ``PLANT_TIMEOUT``. Sensor→command
    latency: wall clock at the command's send minus the stamp of the
    odometry frame it answers (the plant's send time over virtual/remote, the
    kernel's receive time on SocketCAN).

On stop (SIGINT/SIGTERM via :func:`install_stop_signals`, or the end of the
run) the daemon sends the node's shutdown frames (motors off, zero torque, a
last status), flushes and closes its CAN log (python-can's own writer), and
writes its per-tick telemetry (``r{i}_telemetry.npy``) and a JSON report.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from config import Scenario
from dbc import Codec, MessageKind, NodeState
from dbc import load_file as load_dbc
from firmware_model.bus import BusPort
from firmware_model.errors import NodeInitializationError
from firmware_model.faults import FaultFlag
from firmware_model.node import ControllerNode
from firmware_model.scheduler import (
    Clock,
    FixedRateLoop,
    RealtimeSetup,
    Sleep,
    Tick,
    configure_realtime,
    restore_realtime,
)
from firmware_model.telemetry import FILE_COLUMNS, NodeTelemetry

K = MessageKind
log = logging.getLogger(__name__)

MODES = ("lockstep", "realtime")

#: A frame timestamp further than this from the wall clock is not on the wall
#: clock (e.g. simulated time): no latency sample is taken from it.
LATENCY_PLAUSIBLE_S = 1.0


@dataclass
class DaemonOptions:
    """How a controller daemon runs (what it runs is the scenario).

    Attributes
    ----------
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    out_dir : Path, optional
        Where the CAN log (``r{i}.blf``), telemetry and report go; ``None``
        writes nothing.
    duration_s : float, optional
        Lockstep: run length in simulated time (default: the scenario's).
        Realtime: wall time from the first tick (default: until stopped).
    plant_timeout_s : float
        Silence of the plant (no SYNC/PlantStatus) that counts as a fault (s).
    poll_s : float
        Longest blocking receive (s): bounds the reaction to a stop request.
    phase : float
        Realtime: deadlines ``phase · T_s`` after the plant's SYNCs arrive, in [0, 1).
    lock_syncs : int
        Realtime: SYNCs observed to find the plant's grid (the earliest arrival).
    rt_priority : int, optional
        Realtime: SCHED_FIFO priority (0/None: default policy).
    cpus : list of int, optional
        Realtime: CPU affinity.
    spin_s : float
        Realtime: poll the clock for the last ``spin_s`` before each deadline.
    ready_file : Path, optional
        Written (with the process id) once the daemon listens on the bus.
    """

    mode: str = "lockstep"
    out_dir: Path | None = None
    duration_s: float | None = None
    plant_timeout_s: float = 0.5
    poll_s: float = 0.05
    phase: float = 0.25
    lock_syncs: int = 20
    rt_priority: int | None = None
    cpus: list[int] | None = None
    spin_s: float = 0.0
    ready_file: Path | None = None
    clock: Clock = time.monotonic
    wall: Clock = time.time
    sleep: Sleep = time.sleep

    def check(self) -> None:
        """Raise :class:`NodeInitializationError` naming a bad option."""
        if self.mode not in MODES:
            raise NodeInitializationError(f"--mode {self.mode!r}: must be one of {MODES}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise NodeInitializationError(f"--duration {self.duration_s}: must be > 0 s")
        if not self.plant_timeout_s > 0:
            raise NodeInitializationError(f"--plant-timeout {self.plant_timeout_s}: must be > 0 s")
        if not 0.0 <= self.phase < 1.0:
            raise NodeInitializationError(f"--phase {self.phase}: must be in [0, 1)")


def install_stop_signals(stop: threading.Event) -> Callable[[], None]:
    """SIGINT and SIGTERM set ``stop`` (main thread only); returns a function that
    restores the previous handlers."""
    old = {
        s: signal.signal(s, lambda _sig, _frm: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)
    }

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore


class ControllerDaemon:
    """Robot ``robot``'s controller on ``bus`` until the run ends or ``stop`` is set.

    Parameters
    ----------
    scn : Scenario
        The validated scenario.
    robot : int
        Robot number, 1-based.
    bus : can.BusABC
        An open bus (the caller shuts it down).
    codec : Codec, optional
        The bus contract (default: the shipped DBC).
    opts : DaemonOptions, optional
        How to run.
    stop : threading.Event, optional
        Set it to end the run cleanly (signal handlers do).
    """

    def __init__(
        self,
        scn: Scenario,
        robot: int,
        bus: can.BusABC,
        *,
        codec: Codec | None = None,
        opts: DaemonOptions | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.opts = opts = opts or DaemonOptions()
        opts.check()
        self.codec = codec = codec or load_dbc()
        self.scn = scn
        self.node = ControllerNode(scn, robot, codec)
        self.robot = robot
        self.bus = bus
        self.stop = stop or threading.Event()
        self.T_s = scn.timing.T_s
        self._sync_id = codec.frame_id(K.SYNC)
        self._plant_status_id = codec.frame_id(K.PLANT_STATUS)
        self._odo_id = codec.frame_id(K.ODOMETRY, robot)
        self.telemetry = NodeTelemetry(round(scn.duration_s / self.T_s) + 1)
        self.loop: FixedRateLoop | None = None
        self.plant_timeouts = 0
        self.end_reason = "running"
        self.realtime_setup: dict[str, list[str]] | None = None
        self._rt: RealtimeSetup | None = None  # given back at the end (threads, tests)
        self.phase_lock: dict[str, float] | None = None
        self.wall_s = 0.0
        self._writer: can.Listener | None = None
        self.log_path: Path | None = None
        if opts.out_dir is not None:
            opts.out_dir.mkdir(parents=True, exist_ok=True)
            self.log_path = opts.out_dir / f"r{robot}.blf"
            self._writer = can.Logger(self.log_path)
        self.port = BusPort(bus, f"r{robot}", self._log, opts.sleep)

    # ------------------------------------------------------------ helpers
    def _log(self, msg: can.Message) -> None:
        if self._writer is not None:
            self._writer.on_message_received(msg)

    def _send(self, frames: list[can.Message], stamp: float | None = None) -> None:
        self.port.send(frames, stamp)

    def _recv(self, timeout: float) -> can.Message | None:
        return self.port.recv(timeout)

    def _plant_silent(self) -> None:
        if not self.node.faults & FaultFlag.PLANT_TIMEOUT:
            log.warning(
                "r%d: plant silent for more than %.3g s: safe stop",
                self.robot,
                self.opts.plant_timeout_s,
            )
        self.plant_timeouts += 1
        self.node.raise_fault(FaultFlag.PLANT_TIMEOUT)

    # --------------------------------------------------------------- run
    def run(self) -> dict[str, Any]:
        """Run until the end of the run or a stop request; returns the report."""
        t0 = self.opts.clock()
        t_end = 0.0
        try:
            if self.opts.ready_file is not None:
                self.opts.ready_file.write_text(f"{os.getpid()}\n")
            if self.opts.mode == "lockstep":
                t_end = self._run_lockstep()
            else:
                t_end = self._run_realtime(t0)
        finally:
            if self._rt is not None:
                restore_realtime(self._rt)
            if self.end_reason == "running":
                self.end_reason = "bus_down" if self.port.down else "error"
            stamp = self.opts.wall() if self.opts.mode == "realtime" else None
            self._send(self.node.shutdown_frames(t_end), stamp)
            self.close()
            self.wall_s = self.opts.clock() - t0
            self._write_outputs()
        return self.report()

    def close(self) -> None:
        """Flush and close the CAN log (idempotent)."""
        if self._writer is not None:
            self._writer.stop()
            self._writer = None

    def _run_lockstep(self) -> float:
        """Step on every SYNC; returns the simulated time for the shutdown frames."""
        o = self.opts
        T = self.T_s
        n_ticks = round((o.duration_s or self.scn.duration_s) / T)
        node = self.node
        poll = min(o.poll_s, o.plant_timeout_s / 2.0)
        last_tick = -1
        last_plant: float | None = None  # wall time of the last SYNC
        while not self.stop.is_set():
            msg = self._recv(poll)
            now = o.clock()
            if msg is None:
                if last_plant is not None and now - last_plant > o.plant_timeout_s:
                    self._plant_silent()
                    t = (last_tick + 1) * T
                    self._send(node.step(t))
                    last_plant = now  # step again after another timeout of silence
                continue
            tick = node.receive(msg, (last_tick + 1) * T)
            if tick is None:
                continue
            last_tick = tick
            last_plant = now
            t = tick * T
            self._send(node.step(t))
            self.telemetry.append(tick, t, node)
            if tick >= n_ticks - 1:
                self.end_reason = "completed"
                return (tick + 1) * T
        self.end_reason = "stopped"
        return (last_tick + 1) * T

    def _run_realtime(self, t0: float) -> float:
        """Fixed-rate loop phase-locked to the first SYNC; returns node time at the end."""
        o = self.opts
        T = self.T_s
        node = self.node
        setup = self._rt = configure_realtime(o.rt_priority, o.cpus)
        self.realtime_setup = {"applied": setup.applied, "refused": setup.refused}
        # phase lock: the plant's grid from the arrival of its first SYNCs
        arrivals: list[tuple[int, float]] = []
        while len(arrivals) < o.lock_syncs and not self.stop.is_set():
            msg = self._recv(o.poll_s)
            if msg is None:
                continue
            now = o.clock()
            tick = node.receive(msg, now - t0)
            if tick is not None:
                arrivals.append((tick, now - t0))
        if len(arrivals) < o.lock_syncs:
            self.end_reason = "stopped"
            return o.clock() - t0
        # each arrival = the plant's deadline of that tick + its send and transport
        # delay; the earliest is nearest the plant's grid: tick j ↔ base + j·T
        offsets = [a - k * T for k, a in arrivals]
        base = min(offsets)
        self.phase_lock = {
            "syncs": len(arrivals),
            "arrival_spread_us": 1e6 * (max(offsets) - base),
            "phase": o.phase,
        }
        last_tick = arrivals[-1][0]
        first = t0 + base + (last_tick + 1 + o.phase) * T
        first += max(0, math.ceil((o.clock() - first) / T)) * T
        loop = self.loop = FixedRateLoop(T, clock=o.clock, sleep=o.sleep, spin_s=o.spin_s)
        loop.start(at=first)
        max_ticks = None if o.duration_s is None else round(o.duration_s / T)
        timing_every = self.codec.cycle_time_s(K.TIMING)
        state = {"last_plant": arrivals[-1][1] + t0, "sync": last_tick, "next_timing": -math.inf}

        def body(tick: Tick) -> bool:
            t = tick.deadline - t0
            odo_stamp: float | None = None
            while (msg := self._recv(0.0)) is not None:
                # a plant frame is sampled at its tick's time on the plant's grid
                # (frames before SYNC j belong to tick j): exact sample spacing,
                # whatever the transport's jitter
                k = node.receive(msg, base + (state["sync"] + 1) * T)
                aid = msg.arbitration_id
                if k is not None:
                    state["sync"] = k
                    state["last_plant"] = tick.woke
                elif aid == self._plant_status_id:
                    state["last_plant"] = tick.woke
                elif aid == self._odo_id:
                    odo_stamp = msg.timestamp
            if tick.woke - state["last_plant"] > o.plant_timeout_s:
                if not node.faults & FaultFlag.PLANT_TIMEOUT:
                    self._plant_silent()
            wall = o.wall()
            self._send(node.step(t), wall)
            if odo_stamp is not None and 0.0 <= wall - odo_stamp < LATENCY_PLAUSIBLE_S:
                loop.record_latency(wall - odo_stamp)
            if t >= state["next_timing"]:
                self._send(node.timing_frames(t, loop.stats()), wall)
                state["next_timing"] = t + timing_every - 0.5 * T
            self.telemetry.append(int(state["sync"]), t, node)
            return True

        loop.run(body, stop=self.stop.is_set, max_ticks=max_ticks)
        self.end_reason = "stopped" if self.stop.is_set() else "completed"
        return o.clock() - t0

    # ------------------------------------------------------------ report
    def report(self) -> dict[str, Any]:
        """What the daemon did (JSON-serialisable)."""
        node = self.node
        c = node.counters
        faults = [f.name for f in FaultFlag if f and f in node.faults and f.name]
        out: dict[str, Any] = {
            "robot": self.robot,
            "mode": self.opts.mode,
            "end_reason": self.end_reason,
            "state": NodeState(node.state).name,
            "faults": faults,
            "ticks": c.ticks,
            "frames_received": self.port.frames_received,
            "frames_sent": self.port.frames_sent,
            "send_errors": self.port.send_errors,
            "bus_down": self.port.down,
            "plant_timeouts": self.plant_timeouts,
            "accepted": c.accepted,
            "ignored_foreign": c.ignored_foreign,
            "rejected": dict(c.rejected),
            "saturated_ticks": c.saturated_ticks,
            "telemetry_columns": list(FILE_COLUMNS),
            "telemetry_rows": self.telemetry.rows,
            "wall_time_s": self.wall_s,
        }
        if self.loop is not None:
            out["loop"] = self.loop.report()
        if self.realtime_setup is not None:
            out["realtime_setup"] = self.realtime_setup
        if self.phase_lock is not None:
            out["phase_lock"] = self.phase_lock
        if self.log_path is not None:
            out["can_log"] = str(self.log_path)
        return _finite(out)

    def _write_outputs(self) -> None:
        out = self.opts.out_dir
        if out is None:
            return
        self.telemetry.save(out / f"r{self.robot}_telemetry.npy")
        (out / f"r{self.robot}.json").write_text(json.dumps(self.report(), indent=2) + "\n")


def _finite(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
