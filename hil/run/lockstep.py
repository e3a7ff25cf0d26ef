"""Lockstep run of a scenario: plant, N controller nodes and a recorder on one bus.

The plant owns simulated time. Each tick it publishes the sensor frames and
SYNC; every controller node reads only its own frames (bus acceptance
filters + its own id check), answers with its motor command; the plant
applies commands with the configured transport delay and integrates one
period. One thread, so the frame order is deterministic: two runs with the
same seed write byte-identical CAN logs.

The plant's side of a tick (supervisor frame, sensors + SYNC, telemetry,
instability monitor, integration) is :class:`PlantTicker`, shared with the
plant daemon (``hil.daemons.plant``), which runs it on a real bus against
controller daemons in other processes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from config import Scenario
from dbc import Codec, MessageKind
from dbc import load_file as load_dbc
from firmware_model.bus import can_filters, drain, open_bus
from firmware_model.node import ControllerNode
from firmware_model.params import PathField, path_field
from firmware_model.reports import write_json
from firmware_model.scheduler import (
    FixedRateLoop,
    RealtimeSetup,
    configure_realtime,
    restore_realtime,
)
from firmware_model.telemetry import NodeRow, node_row
from hil.analysis.metrics import orientation_task, summarize
from hil.analysis.monitor import make_monitor
from hil.analysis.telemetry import Telemetry
from hil.emulator.node import PlantNode
from hil.emulator.supervisor import Supervisor
from hil.run.bus import unique_virtual_channel
from hil.run.recorder import Recorder

K = MessageKind


@dataclass
class RunOptions:
    """How to run (not what: that is the scenario)."""

    out_dir: Path | None = None
    interface: str = "virtual"
    channel: str | None = None
    log_name: str = "can.blf"
    telemetry_every: int = 1
    plots: bool = True
    stop_on_unstable: bool = True
    progress: Callable[[int, int], None] | None = None
    codec: Codec | None = None
    #: extra per-tick hook (fault injection, tests): (tick, nodes, plant) -> None
    on_tick: Callable[[int, list[ControllerNode], PlantNode], None] | None = None
    #: wraps the bus a node talks through (fault injection between bus and node):
    #: (role, bus) -> bus, role "plant" or "r1".."rN"
    bus_wrapper: Callable[[str, can.BusABC], can.BusABC] | None = None
    #: pace the ticks in wall time with the realtime scheduler (``summary["loop"]``)
    realtime: bool = False
    #: with ``realtime``: SCHED_FIFO priority (None: default policy)
    rt_priority: int | None = None


@dataclass
class RunResult:
    summary: dict[str, Any]
    telemetry: Telemetry
    nodes: list[ControllerNode]
    plant: PlantNode
    frames_sent: int
    frames_recorded: int
    wall_s: float
    files: dict[str, str] = field(default_factory=dict)


def run_lockstep(scn: Scenario, opts: RunOptions | None = None) -> RunResult:
    """Run ``scn`` in lockstep on one bus and return metrics, telemetry and nodes.

    With ``opts.out_dir`` set, writes the CAN log, ``telemetry.csv``,
    ``summary.json`` and (``opts.plots``) the figures. Everything recorded
    up to an error is still written before the error propagates.
    """
    opts = opts or RunOptions()
    codec = opts.codec or load_dbc()
    channel = opts.channel or (unique_virtual_channel() if opts.interface == "virtual" else None)
    ticker = PlantTicker(scn, codec, telemetry_every=opts.telemetry_every)
    plant = ticker.plant
    n_ticks = ticker.n_ticks
    nodes = [ControllerNode(scn, i + 1, codec) for i in range(scn.n_robots)]
    out = opts.out_dir
    log_path = out / opts.log_name if out is not None else None
    mon = ticker.monitor
    buses: list[can.BusABC] = []
    sent = 0
    loop: FixedRateLoop | None = None
    rt_setup: RealtimeSetup | None = None
    t0 = time.perf_counter()
    recorder = Recorder(log_path)
    try:
        monitor = open_bus(opts.interface, channel, receive_own_messages=True)
        buses.append(monitor)
        wrap = opts.bus_wrapper or (lambda _role, b: b)
        plant_bus = wrap(
            "plant", open_bus(opts.interface, channel, can_filters=can_filters(plant.accepted_ids))
        )
        buses.append(plant_bus)
        ctrl_buses = []
        for nd in nodes:
            b = wrap(f"r{nd.robot}", open_bus(opts.interface, channel, can_filters=nd.can_filters))
            buses.append(b)
            ctrl_buses.append(b)
        if opts.realtime:
            rt_setup = configure_realtime(opts.rt_priority)
            loop = FixedRateLoop(ticker.T_s)
            loop.start()
        for k in range(n_ticks):
            if loop is not None:
                loop.wait()
            t = k * ticker.T_s
            for msg in ticker.supervisor_frames(k):
                monitor.send(msg)
                sent += 1
            for msg in ticker.sensor_frames(k):
                plant_bus.send(msg)
                sent += 1
            if opts.on_tick is not None:
                opts.on_tick(k, nodes, plant)
            for nd, bus in zip(nodes, ctrl_buses, strict=True):
                for msg in drain(bus):
                    if nd.receive(msg, t) is not None:
                        for m in nd.step(t):
                            bus.send(m)
                            sent += 1
            for msg in drain(plant_bus):
                plant.receive(msg)
            u = plant.plant.velocity
            e_aug = sum(nd.controller.energy(u[0], u[1]) for nd in nodes)
            ticker.end_tick(k, [node_row(nd) for nd in nodes], e_aug)
            for msg in drain(monitor):
                recorder.write(msg)
            if opts.progress is not None:
                opts.progress(k + 1, n_ticks)
            if loop is not None:
                loop.done()
            if mon.reason is not None and opts.stop_on_unstable:
                break
    finally:
        if rt_setup is not None:
            restore_realtime(rt_setup)  # never leave the caller under SCHED_FIFO
        for b in buses:
            for msg in drain(b) if b is buses[0] else ():
                recorder.write(msg)
            b.shutdown()
        recorder.close()
    wall = time.perf_counter() - t0
    tel = ticker.telemetry
    summary = ticker.summary()
    if loop is not None:
        summary["loop"] = loop.report()
    summary["frames_sent"] = sent
    summary["frames_recorded"] = recorder.count
    summary["wall_time_s"] = wall
    summary["rejected_frames"] = {f"r{nd.robot}": dict(nd.counters.rejected) for nd in nodes} | {
        "plant": dict(plant.counters.rejected)
    }
    # measured at each node's decoders (frames of another robot that reached one): must be 0
    summary["foreign_frames_decoded"] = sum(nd.counters.foreign_decoded for nd in nodes)
    guards = guard_summary(nodes)
    if guards is not None:
        summary["guard"] = guards
    res = RunResult(summary, tel, nodes, plant, sent, recorder.count, wall)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        tel.write_csv(out / "telemetry.csv")
        write_json(out / "summary.json", summary)
        res.files = {
            "can_log": str(log_path),
            "telemetry": str(out / "telemetry.csv"),
            "summary": str(out / "summary.json"),
        }
        if opts.plots:
            from hil.analysis.plots import plot_run

            res.files.update(plot_run(scn, tel, out))
    return res


class PlantTicker:
    """The plant's side of a run, one tick at a time.

    Per tick ``k``: :meth:`supervisor_frames` (every Supervisor cycle, the
    supervisor's RUN request) and :meth:`sensor_frames` go on the bus; the
    controllers answer; the plant node receives their commands; then
    :meth:`end_tick` records the telemetry row, feeds the
    :class:`~hil.analysis.monitor.InstabilityMonitor` and integrates one period.
    Transport-free: the in-process runner and the plant daemon move the
    frames.

    Parameters
    ----------
    scn : Scenario
        The validated scenario (``duration_s`` sets :attr:`n_ticks`).
    codec : Codec
        The bus contract.
    telemetry_every : int
        Record every n-th tick.
    """

    def __init__(self, scn: Scenario, codec: Codec, telemetry_every: int = 1) -> None:
        self.scn = scn
        self.T_s = T = scn.timing.T_s
        self.n_ticks = round(scn.duration_s / T)
        self.plant = PlantNode(scn, codec)
        self.every = max(telemetry_every, 1)
        self.telemetry = Telemetry(scn.n_robots, self.n_ticks // self.every + 1)
        self.monitor = make_monitor(scn)
        self.supervisor = Supervisor(scn, codec)
        self._path = path = path_field(scn)
        self._phi_target = orientation_task(scn, path).target

    def supervisor_frames(self, k: int) -> list[can.Message]:
        """The team supervisor's frame of tick ``k``, when one is due (cycle or change)."""
        p = self.plant
        self.supervisor.observe(k * self.T_s, p.ctrl_state, p.ctrl_status_t)
        return self.supervisor.frames(k)

    def sensor_frames(self, k: int) -> list[can.Message]:
        """The plant's frames of tick ``k``: sensors, SYNC (and PlantStatus when due)."""
        return self.plant.begin_tick(k)

    def end_tick(self, k: int, node_rows: list[NodeRow], e_aug: float) -> bool:
        """Record tick ``k``, check it, integrate one period; True once the run is unstable.

        Parameters
        ----------
        k : int
            The tick whose commands have been received.
        node_rows : list of NodeRow
            Per robot, the node's own values (``firmware_model.telemetry.node_row``).
        e_aug : float
            Σ k_i at the true object velocity (J).
        """
        t = k * self.T_s
        plant = self.plant
        if k % self.every == 0:
            self.telemetry.append(
                _row(self.scn, plant, node_rows, t, e_aug, self._phi_target, self._path)
            )
        p = plant.plant
        unstable = self.monitor.update(t, plant.tau, p.velocity, e_aug, p.work[2])
        if not unstable:
            try:
                plant.end_tick()
            except (ArithmeticError, ValueError) as e:
                self.monitor.trip(t, f"plant integration failed: {e}")
        return self.monitor.reason is not None

    def summary(self) -> dict[str, Any]:
        """Metrics and verdict of the ticks recorded so far."""
        return summarize(self.scn, self.telemetry, self.monitor.reason, self.monitor.tripped_at)


def _row(
    scn: Scenario,
    plant: PlantNode,
    node_rows: list[NodeRow],
    t: float,
    e_aug: float,
    phi_target: Callable[[float, float], float],
    path: PathField,
) -> list[float]:
    """One telemetry row (``hil.analysis.telemetry`` column order): the truth and each node's own.

    ``e_aug`` is Σ k_i at the true object velocity; ``phi_target`` the task's φ_d; the radial
    error is the signed distance of the object centre to ``path`` (positive outside).
    """
    p = plant.plant
    x, y, phi = p.pose
    phi_d = phi_target(x, y)
    vx, vy, w = p.velocity
    fe = plant.disturbance(t)
    row = [
        t,
        x,
        y,
        phi,
        vx,
        vy,
        w,
        path.radial_error(x, y),
        math.hypot(vx, vy),
        phi_d,
        e_aug,
        p.work[2],
        p.kinetic_energy(),
        fe[0],
        fe[1],
    ]
    for i, nr in enumerate(node_rows):
        rx, ry, th = p.robot_pose(i)
        j = plant.joints[i] if plant.joints else None
        tau = plant.tau[i]
        row += [
            rx,
            ry,
            th,
            p.castor(i),
            nr.est_x_o_m,
            nr.est_y_o_m,
            nr.est_phi_rad,
            j.lam_x if j else math.nan,
            j.lam_y if j else math.nan,
            nr.est_lam_x_N,
            nr.est_lam_y_N,
            tau[0],
            tau[1],
            nr.qF_dot,
            nr.k_J,
            nr.state,
        ]
    return row


def guard_summary(nodes: list[ControllerNode]) -> dict[str, Any] | None:
    """Each robot's passivity-guard statistics (``firmware_model.passivity``) and their sums,
    or None when no node runs a guard."""
    robots = {
        f"r{nd.robot}": g.stats.as_dict()
        for nd in nodes
        if (g := getattr(nd.controller, "guard", None)) is not None
    }
    if not robots:
        return None
    mode = next(g.mode for nd in nodes if (g := getattr(nd.controller, "guard", None)))
    return {
        "mode": mode,
        "removed_J": sum(float(v["removed_J"]) for v in robots.values()),
        "max_generated_J": sum(float(v["max_generated_J"]) for v in robots.values()),
        "robots": robots,
    }
