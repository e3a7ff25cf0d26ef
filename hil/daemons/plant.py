"""The plant emulator as a long-lived process on a python-can bus.

:class:`PlantDaemon` runs the plant's side of a tick
(:class:`hil.runner.PlantTicker`, the same code the in-process runner uses)
against controller daemons in other processes:

``lockstep``
    Per tick: the supervisor frame when due (in lockstep the plant process
    plays the supervisor: its frames are tick-synchronous), the sensor
    frames and SYNC; then a blocking wait until every controller has answered
    the tick with its ``R{i}_MotorCmd`` or ``reply_timeout_s`` has passed (a
    robot that timed out is not waited for again until it answers; its
    emulated motor driver's watchdog cuts its torque); then integrate. After
    the last tick it waits (bounded) for every controller's shutdown frames,
    so the CAN log ends the same way every run.
``realtime``
    Its own fixed-rate loop: each tick drain the commands that arrived during
    the last period, send tick j's frames (wall-clock stamped; every
    ``PlantTiming`` cycle also its loop statistics), then integrate
    ``[t_j, t_j+1)``. A command answering tick j's sensors that arrives
    before the next deadline acts from tick j + ``bus_delay_samples``, as in
    lockstep. Plant tick j is deadline j: after an overrun the skipped ticks
    are integrated without frames (the emulated world does not pause).

In both modes it watches each robot's ``R{i}_Status`` heartbeat: one missing
for ``dbc.HEARTBEAT_MISSES`` Status cycles disables that robot's motor driver
(torque off) until the heartbeat returns, and is reported.

Outputs (``out_dir``): the CAN log of everything the plant saw and sent,
``plant_telemetry.npy`` (exact), ``telemetry.csv`` and ``summary.json`` (also
as ``summary_bus.json``) computed with what the bus tells about the
controllers (``AugEnergy`` of ``R{i}_Status``, 0.05 J), and ``plant.json``
(counters, heartbeats, loop statistics). :func:`merge_run` replaces the
bus-derived controller columns with the controllers' own telemetry files
after the run.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from config import Scenario
from dbc import Codec, MessageKind, PlantState
from dbc import load_file as load_dbc
from firmware_model.bus import BusPort
from firmware_model.daemon import MODES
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
from firmware_model.telemetry import node_row
from hil.daemons.merge import run_fields
from hil.errors import HilInitializationError
from hil.run.lockstep import PlantTicker
from hil.run.recorder import Recorder

K = MessageKind
log = logging.getLogger(__name__)

#: Lockstep: how long a robot's status may trail its command before it is no longer awaited.
STATUS_GRACE_S = 0.05

NAN = math.nan


@dataclass
class PlantOptions:
    """How the plant daemon runs.

    Attributes
    ----------
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    out_dir : Path, optional
        Output directory; ``None`` writes nothing.
    log_name : str
        CAN log file name (``.blf`` or ``.asc``).
    reply_timeout_s : float
        Lockstep: longest wait for a robot's command in one tick (s).
    startup_timeout_s : float
        Lockstep: the same for tick 0 (controllers may still be importing).
    poll_s : float
        Longest blocking receive (s): bounds the reaction to a stop request.
    rt_priority, cpus, spin_s
        Realtime loop settings (see ``firmware_model.scheduler``).
    stop_on_unstable : bool
        End the run when the online instability monitor trips (its energy
        check uses the bus-derived Σk_i).
    ready_file : Path, optional
        Written (with the process id) when the plant starts its first tick.
    """

    mode: str = "lockstep"
    out_dir: Path | None = None
    log_name: str = "can.blf"
    reply_timeout_s: float = 0.5
    startup_timeout_s: float = 10.0
    poll_s: float = 0.05
    rt_priority: int | None = None
    cpus: list[int] | None = None
    spin_s: float = 0.0
    stop_on_unstable: bool = True
    ready_file: Path | None = None
    clock: Clock = time.monotonic
    wall: Clock = time.time
    sleep: Sleep = time.sleep

    def check(self) -> None:
        if self.mode not in MODES:
            raise HilInitializationError(f"--mode {self.mode!r}: must be one of {MODES}")
        for name in ("reply_timeout_s", "startup_timeout_s", "poll_s"):
            v = getattr(self, name)
            if not v > 0:
                raise HilInitializationError(f"{name} = {v}: must be > 0 s")


class PlantDaemon:
    """The plant of ``scn`` on ``bus`` for ``scn.duration_s`` or until ``stop``.

    Parameters
    ----------
    scn : Scenario
        The validated scenario (its ``duration_s`` is the run's length).
    bus : can.BusABC
        An open bus (the caller shuts it down).
    codec : Codec, optional
        The bus contract.
    opts : PlantOptions, optional
        How to run.
    stop : threading.Event, optional
        Set it to end the run cleanly.
    """

    def __init__(
        self,
        scn: Scenario,
        bus: can.BusABC,
        *,
        codec: Codec | None = None,
        opts: PlantOptions | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.opts = opts = opts or PlantOptions()
        opts.check()
        self.codec = codec = codec or load_dbc()
        self.scn = scn
        self.bus = bus
        self.stop = stop or threading.Event()
        self.ticker = PlantTicker(scn, codec)
        self.plant = self.ticker.plant
        self.n = n = scn.n_robots
        self.T_s = T = scn.timing.T_s
        log_path = opts.out_dir / opts.log_name if opts.out_dir is not None else None
        self.recorder = Recorder(log_path)
        self.log_path = log_path
        self._status = {
            codec.frame_id(K.STATUS, i + 1): (i, codec.receiver(K.STATUS, i + 1)) for i in range(n)
        }
        self._cmd_ids = {codec.frame_id(K.MOTOR_CMD, i + 1): i for i in range(n)}
        self._timing_tx = codec.sender(K.PLANT_TIMING)
        # what the bus says about each controller: R{i}_Status, held
        fresh = [node_row(ControllerNode(scn, i + 1, codec)) for i in range(n)]
        self.bus_rows: list[tuple[float, ...]] = [(*[NAN] * 5, NAN, r[6], r[7]) for r in fresh]
        self.status_cycle_s = codec.cycle_time_s(K.STATUS)
        # a robot's motors go off when its heartbeat is gone for HEARTBEAT_MISSES Status
        # cycles and longer than its own motor watchdog (which would cut them anyway)
        self.heartbeat_timeout_s = max(
            codec.timeout_s(K.STATUS),
            max(r.motor.watchdog_ms for r in scn.robots) * 1e-3,
        )
        self._hb_ticks = max(1, round(self.heartbeat_timeout_s / T))
        self.last_status_tick: list[int | None] = [None] * n
        self.last_status_wall: list[float | None] = [None] * n
        self.heartbeat_lost = [False] * n
        self._disabled_by_us = [False] * n
        self.events: list[dict[str, Any]] = []
        self.silent: set[int] = set()
        self.reply_timeouts = [0] * n
        self.status_every = max(1, round(codec.cycle_time_s(K.STATUS) / T))  # as the node sends
        self.status_aligned = [True] * n
        self._status_seen = [False] * n
        self._final_tick = False
        self.superseded = [0] * n  # realtime: commands replaced by a newer one in the same period
        self.lost_ticks = 0  # realtime: ticks integrated without frames (skipped deadlines)
        self.port = BusPort(bus, "plant", self.recorder.write, opts.sleep)
        self.ticks_done = 0
        self.loop: FixedRateLoop | None = None
        self.realtime_setup: dict[str, list[str]] | None = None
        self._rt: RealtimeSetup | None = None  # given back at the end (threads, tests)
        self.end_reason = "running"
        self.wall_s = 0.0
        self.summary: dict[str, Any] = {}

    # ------------------------------------------------------------ frames
    def _send(self, frames: list[can.Message], stamp: float | None = None) -> None:
        self.port.send(frames, stamp)

    def _recv(self, timeout: float, *, handle: bool = True) -> can.Message | None:
        msg = self.port.recv(timeout)
        if msg is not None and handle:
            self._handle(msg)
        return msg

    def _handle(self, msg: can.Message) -> None:
        i_cmd = self._cmd_ids.get(msg.arbitration_id)
        if self._final_tick and i_cmd is not None and self.plant.commands_this_tick[i_cmd]:
            return  # after its last answer a controller sends its shutdown command
        self.plant.receive(msg)
        entry = self._status.get(msg.arbitration_id)
        if entry is None or msg.is_extended_id:
            return
        i, rx = entry
        if not rx.check(msg.data).ok:
            return
        v = rx.decode(msg.data)
        self.bus_rows[i] = (*[NAN] * 5, NAN, float(v["AugEnergy"]), float(v["State"]))
        self.last_status_tick[i] = self.plant.tick
        self._status_seen[i] = True
        self.last_status_wall[i] = self.opts.clock()
        if self.heartbeat_lost[i]:
            self._heartbeat(i, lost=False)

    # -------------------------------------------------------- heartbeats
    def _heartbeat(self, i: int, *, lost: bool) -> None:
        k = self.plant.tick
        self.heartbeat_lost[i] = lost
        d = self.plant.drivers[i]
        if lost:
            log.warning(
                "plant: R%d_Status heartbeat lost at t = %.3f s: robot %d's motors off",
                i + 1,
                k * self.T_s,
                i + 1,
            )
            if d.enabled:
                d.enabled = False
                self._disabled_by_us[i] = True
        else:
            log.warning("plant: R%d_Status heartbeat back at t = %.3f s", i + 1, k * self.T_s)
            if self._disabled_by_us[i] and self.plant.state != PlantState.ESTOP:
                d.enabled = True
            self._disabled_by_us[i] = False
        event = "heartbeat_lost" if lost else "heartbeat_restored"
        self.events.append({"robot": i + 1, "event": event, "tick": k, "t_s": k * self.T_s})

    def _check_heartbeats(self, k: int, now: float | None) -> None:
        for i in range(self.n):
            if self.heartbeat_lost[i]:
                continue
            if now is None:
                last_k = self.last_status_tick[i]
                if last_k is not None and k - last_k > self._hb_ticks:
                    self._heartbeat(i, lost=True)
            else:
                last_w = self.last_status_wall[i]
                if last_w is not None and now - last_w > self.heartbeat_timeout_s:
                    self._heartbeat(i, lost=True)

    # --------------------------------------------------------------- run
    def run(self) -> dict[str, Any]:
        """Run the scenario; returns the plant's report (outputs written)."""
        t0 = self.opts.clock()
        try:
            if self.opts.ready_file is not None:
                self.opts.ready_file.write_text(f"{os.getpid()}\n")
            if self.opts.mode == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            if self._rt is not None:
                restore_realtime(self._rt)
            if self.end_reason == "running":
                self.end_reason = "bus_down" if self.port.down else "error"
            for d in self.plant.drivers:  # the emulated motors stop with the emulator
                d.enabled = False
            self.recorder.close()
            self.wall_s = self.opts.clock() - t0
            self._write_outputs()
        return self.report()

    def _end_tick(self, k: int) -> bool:
        """Telemetry, monitor and integration of tick ``k``; True to stop."""
        e_aug = sum(r[6] for r in self.bus_rows)
        unstable = self.ticker.end_tick(k, list(self.bus_rows), e_aug)
        self.ticks_done = k + 1
        if unstable and self.opts.stop_on_unstable:
            self.end_reason = "unstable"
            return True
        return False

    def _run_lockstep(self) -> None:
        o = self.opts
        plant = self.plant
        for k in range(self.ticker.n_ticks):
            if self.stop.is_set():
                self.end_reason = "stopped"
                return
            self._send(self.ticker.supervisor_frames(k) + self.ticker.sensor_frames(k))
            last = k == self.ticker.n_ticks - 1
            self._await_commands(k, o.startup_timeout_s if k == 0 else o.reply_timeout_s, last)
            for i in range(self.n):
                if i in self.silent and plant.commands_this_tick[i]:
                    self.silent.discard(i)
                    self.events.append({"robot": i + 1, "event": "answering", "tick": k})
            self._check_heartbeats(k, None)
            if self._end_tick(k):
                return
        self.end_reason = "completed"
        self._await_shutdown_frames()

    def _await_commands(self, k: int, timeout: float, last: bool = False) -> None:
        """Block until every answering robot's command of tick ``k`` is in.

        On the ticks a controller also sends its status (every Status cycle,
        counted from its first tick) the status is awaited too, so what the
        plant (and its supervisor) knows at the next tick does not depend on
        the transport's interleaving. A status that does not follow within
        ``STATUS_GRACE_S`` of the command is not awaited again for that robot.
        """
        o = self.opts
        self._final_tick = last
        cmds = self.plant.commands_this_tick
        status_due = k % self.status_every == 0
        seen = self._status_seen
        for i in range(self.n):
            seen[i] = False
        expect = [i for i in range(self.n) if i not in self.silent]
        deadline = o.clock() + timeout
        grace: float | None = None
        while not self.stop.is_set():
            expect = [
                i
                for i in expect
                if not cmds[i] or (status_due and self.status_aligned[i] and not seen[i])
            ]
            if not expect:
                break
            now = o.clock()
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
            self._recv(min(remaining, o.poll_s))
        if last:  # what follows the last tick's answers is the controllers' shutdown
            return
        while self._recv(0.0) is not None:  # whatever else is already here
            pass

    def _await_shutdown_frames(self) -> None:
        """After the last tick: each answering robot's motors-off command and last status."""
        o = self.opts
        phase = {i: 0 for i in range(self.n) if i not in self.silent}
        deadline = o.clock() + o.reply_timeout_s
        status_ids = {sid: i for sid, (i, _) in self._status.items()}
        while phase and not self.stop.is_set() and o.clock() < deadline:
            # recorded only: the physics is over, and PlantNode would count a second
            # command in its last tick as a conflicting source
            msg = self._recv(min(o.poll_s, max(deadline - o.clock(), 0.0)), handle=False)
            if msg is None:
                continue
            aid = msg.arbitration_id
            if aid in self._cmd_ids and self._cmd_ids[aid] in phase:
                phase[self._cmd_ids[aid]] = 1
            elif aid in status_ids and phase.get(status_ids[aid]) == 1:
                del phase[status_ids[aid]]

    def _run_realtime(self) -> None:
        o = self.opts
        setup = self._rt = configure_realtime(o.rt_priority, o.cpus)
        self.realtime_setup = {"applied": setup.applied, "refused": setup.refused}
        T = self.T_s
        n_ticks = self.ticker.n_ticks
        loop = self.loop = FixedRateLoop(T, clock=o.clock, sleep=o.sleep, spin_s=o.spin_s)
        timing_every = max(1, round(self.codec.cycle_time_s(K.PLANT_TIMING) / T))
        state = {"j": 0}
        cmd_ids = self._cmd_ids

        def body(tick: Tick) -> bool:
            j = state["j"]
            frames = []
            while (msg := self._recv(0.0, handle=False)) is not None:
                frames.append(msg)
            # the frames of the period that ended (commands answering tick j−1: the
            # plant's tick is still j−1, so they act from tick j−1+delay). Of several
            # commands of one robot only the newest reaches the motor driver
            # (PlantNode treats a second command in one tick as a second source).
            newest = {
                m.arbitration_id: i for i, m in enumerate(frames) if m.arbitration_id in cmd_ids
            }
            for idx, msg in enumerate(frames):
                aid = msg.arbitration_id
                if aid in cmd_ids and newest[aid] != idx:
                    self.superseded[cmd_ids[aid]] += 1
                    continue
                self._handle(msg)
            # deadlines skipped by an overrun: the emulated world does not pause;
            # those ticks are integrated, their frames are lost
            while j < min(tick.index, n_ticks):
                self.ticker.sensor_frames(j)
                self.lost_ticks += 1
                if self._end_tick(j):
                    return False
                j += 1
            state["j"] = j
            if j >= n_ticks:
                self.end_reason = "completed"
                return False
            self._check_heartbeats(j, tick.woke)
            # sensors first (sampled at t_j), so they leave at the deadline; then
            # integrate [t_j, t_j+1) — its torques were decided one period ago
            out = self.ticker.supervisor_frames(j) + self.ticker.sensor_frames(j)
            if j % timing_every == 0:
                out.append(self._timing_frame(j * T))
            self._send(out, o.wall())
            state["j"] = j + 1
            return not self._end_tick(j)

        loop.run(body, stop=self.stop.is_set)
        if self.end_reason == "running":
            self.end_reason = "stopped"

    def _timing_frame(self, t: float) -> can.Message:
        assert self.loop is not None
        s = self.loop.stats()

        def sat(v: float, name: str) -> float:
            lo, hi = self.codec.signal_range(K.PLANT_TIMING, name)
            return float(min(max(round(v), lo), hi))

        return self._timing_tx.message(
            {
                "JitterP50": sat(s.jitter_p50_us, "JitterP50"),
                "JitterP99": sat(s.jitter_p99_us, "JitterP99"),
                "JitterMax": sat(s.jitter_max_us, "JitterMax"),
                "Misses": sat(s.misses, "Misses"),
            },
            timestamp=t,
        )

    # ------------------------------------------------------------ report
    def report(self) -> dict[str, Any]:
        """What the plant daemon did (JSON-serialisable)."""
        drivers = self.plant.drivers
        out: dict[str, Any] = {
            "mode": self.opts.mode,
            "end_reason": self.end_reason,
            "ticks": self.ticks_done,
            "ticks_planned": self.ticker.n_ticks,
            "frames_sent": self.port.frames_sent,
            "frames_received": self.port.frames_received,
            "frames_recorded": self.recorder.count,
            "send_errors": self.port.send_errors,
            "bus_down": self.port.down,
            "lost_ticks": self.lost_ticks,
            "rejected": dict(self.plant.counters.rejected),
            "robots": {
                f"r{i + 1}": {
                    "reply_timeouts": self.reply_timeouts[i],
                    "superseded_commands": self.superseded[i],
                    "heartbeat_lost_at_end": self.heartbeat_lost[i],
                    "watchdog_trips": drivers[i].watchdog_trips,
                    "valid_commands": drivers[i].valid_commands,
                    "last_state": self.plant.ctrl_state[i],
                    "last_faults": self.plant.ctrl_faults[i],
                }
                for i in range(self.n)
            },
            "events": self.events,
            "monitor_reason": self.ticker.monitor.reason,
            "monitor_tripped_at_s": self.ticker.monitor.tripped_at,
            "wall_time_s": self.wall_s,
        }
        if self.loop is not None:
            out["loop"] = self.loop.report()
        if self.realtime_setup is not None:
            out["realtime_setup"] = self.realtime_setup
        if self.log_path is not None:
            out["can_log"] = str(self.log_path)
        return out

    def _write_outputs(self) -> None:
        out = self.opts.out_dir
        summary = self.ticker.summary()
        summary["energy_source"] = "bus: R{i}_Status.AugEnergy (0.05 J), held between frames"
        summary.update(run_fields(self.report(), {}))
        self.summary = summary
        if out is None:
            return
        out.mkdir(parents=True, exist_ok=True)
        tel = self.ticker.telemetry
        with (out / "plant_telemetry.npy").open("wb") as f:
            np.save(f, tel.table)
        (out / "plant.json").write_text(json.dumps(self.report(), indent=2) + "\n")
        text = json.dumps(summary, indent=2) + "\n"
        (out / "summary_bus.json").write_text(text)  # kept when merge_run rewrites summary.json
        (out / "summary.json").write_text(text)
        if self.end_reason != "stopped":  # a CSV of a long run takes a while: not on a signal
            tel.write_csv(out / "telemetry.csv")
