"""What a kit run gives back: metrics, verdict, per-robot diagnostics and the paths of its files.

Everything in a :class:`HilResult` is measured: the summary is the run's own
``summary.json`` (``hil.analysis.metrics.summarize``); per-robot diagnostics come from
the wire (the CAN log, :mod:`hil.kit.wire`), the plant's truth (:mod:`hil.kit.drives`) and
the processes the kit started. Tables are read on first use.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from config import Scenario
from dbc import STOPPED_STATES, Codec, MessageKind
from dbc import load_file as load_dbc
from firmware_model.faults import FaultFlag
from hil.analysis.telemetry import Telemetry
from hil.kit.drives import DriveTrace
from hil.kit.wire import WireLog


@dataclass(frozen=True)
class RunPaths:
    """The files of one run (``None``: not written by this kind of run).

    Attributes
    ----------
    out_dir : Path
    report : Path
        ``report.json``: what ran, the faults and what they did, per-robot diagnostics.
    summary : Path
        ``summary.json``: the metrics and the verdict.
    telemetry : Path
        ``telemetry.csv``.
    can_log : Path
        The wire (every frame as sent), ``can.blf``.
    drives : Path
        ``drives.csv``: per tick, each robot's wheel torques, speeds and torque-off.
    scenario : Path
        The scenario as run (overrides and faults applied), ``scenario.yaml``.
    plant_log : Path, optional
        What the plant received (after faults): ``plant.blf`` of a run over a relay.
    process_logs : dict
        Per controller process (``r1`` …) and the plant process: its stdout/stderr.
    """

    out_dir: Path
    report: Path
    summary: Path
    telemetry: Path
    can_log: Path
    drives: Path
    scenario: Path
    plant_log: Path | None = None
    process_logs: dict[str, Path] = field(default_factory=dict)


@dataclass(frozen=True)
class RobotReport:
    """What one robot's controller did in a run.

    Attributes
    ----------
    robot : int
        1-based.
    final_state : str or None
        The last ``R{i}_Status.State`` on the wire (``None``: it never sent one).
    final_faults : tuple of str
        The fault flags of its last status, named as this project's firmware defines the
        bits (``firmware_model.faults.FaultFlag``); a third party may mean others.
    first_stop_report_s : float or None
        When it first reported SAFE_STOP or FAULT (s).
    commands : int
        ``R{i}_MotorCmd`` frames it sent.
    max_abs_torque_Nm : float
        Largest commanded wheel torque (as sent, N·m).
    torque_limit_Nm : float
        Its motor's limit in the scenario (N·m).
    commands_over_limit : int
        Commands with a wheel torque beyond it.
    bad_crc_frames : int
        Frames it sent with a wrong E2E CRC or length.
    watchdog_trips, command_conflicts : int
        Its emulated motor driver's counts (plant truth).
    stopped_driving_s : float or None
        Start of the final stretch in which its wheels never drove (plant truth,
        :mod:`hil.kit.drives`); ``None``: still driving at the end.
    process_exit : int or None
        Exit status of its process (``None``: not a process, or still running when killed).
    """

    robot: int
    final_state: str | None
    final_faults: tuple[str, ...]
    first_stop_report_s: float | None
    commands: int
    max_abs_torque_Nm: float
    torque_limit_Nm: float
    commands_over_limit: int
    bad_crc_frames: int
    watchdog_trips: int
    command_conflicts: int
    stopped_driving_s: float | None
    process_exit: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class FaultResponse:
    """How the team answered a fault that began at ``onset_s`` (all measured).

    The quantities the safety goals of a scenario bound (FTTI, excursion, energy,
    torque): a requirement compares them with its limits.

    Attributes
    ----------
    onset_s : float
        The fault's start (s).
    robots_stopped_s : dict of int to float or None
        Per robot, when its wheels stopped driving for good (s); ``None``: never.
    team_safe_s : float or None
        When the last robot stopped (s); ``None``: some robot never did.
    max_excursion_m : float
        Largest ``|radial error|`` of the object from ``onset_s`` to the end (m).
    max_excursion_at_s : float or None
    wheel_work_after_J : float
        Work of the team's wheel torques from ``onset_s`` to the end (J, plant truth).
    wheel_work_after_safe_J : float or None
        The same from ``team_safe_s`` on.
    max_abs_torque_after_Nm : float
        Largest commanded wheel torque from ``onset_s`` on (as sent, N·m).
    """

    onset_s: float
    robots_stopped_s: dict[int, float | None]
    team_safe_s: float | None
    max_excursion_m: float
    max_excursion_at_s: float | None
    wheel_work_after_J: float
    wheel_work_after_safe_J: float | None
    max_abs_torque_after_Nm: float


@dataclass
class HilResult:
    """One kit run (:func:`hil.run_scenario`).

    Attributes
    ----------
    scenario : Scenario
        As run (overrides and faults applied).
    mode : str
        ``lockstep`` or ``realtime``.
    controller : str
        What was under test.
    summary : dict
        ``summary.json``: the metrics and the verdict (``hil.analysis.metrics``).
    paths : RunPaths
    plant : str
        ``inprocess`` or ``process``.
    supervisor : list of dict
        Every change of the team supervisor's command (time, command, reason).
    fault_stats : list of dict
        Per injected fault, the frames it affected.
    processes : dict
        Per process the kit started: exit status and log.
    extra : dict
        Anything else the run reported (relay, daemons).
    """

    scenario: Scenario
    mode: str
    controller: str
    summary: dict[str, Any]
    paths: RunPaths
    plant: str = "inprocess"
    supervisor: list[dict[str, Any]] = field(default_factory=list)
    fault_stats: list[dict[str, Any]] = field(default_factory=list)
    processes: dict[str, dict[str, Any]] = field(default_factory=dict)
    driver_stats: list[dict[str, int]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    _telemetry: Telemetry | None = None
    _drives: DriveTrace | None = None
    _codec: Codec | None = None

    # ------------------------------------------------------------ verdict
    @property
    def verdict(self) -> str:
        """``converged``, ``not_converged``, ``stopped`` or ``unstable`` (``summarize``)."""
        return str(self.summary.get("verdict"))

    @property
    def checks(self) -> dict[str, bool]:
        """The scenario's convergence criteria, each met or not."""
        return dict(self.summary.get("checks", {}))

    @property
    def metrics(self) -> dict[str, Any]:
        """The summary's numbers (``summary.json`` without the bookkeeping)."""
        return {k: v for k, v in self.summary.items() if isinstance(v, int | float)}

    @property
    def T_s(self) -> float:
        return self.scenario.timing.T_s

    @property
    def faults(self) -> list[Any]:
        """The faults injected in this run (``config.faults`` models)."""
        return list(self.scenario.faults)

    # ------------------------------------------------------------ tables
    @property
    def codec(self) -> Codec:
        if self._codec is None:
            self._codec = load_dbc()
        return self._codec

    @property
    def telemetry(self) -> Telemetry:
        """The run's telemetry table (``hil.analysis.telemetry``)."""
        if self._telemetry is None:
            self._telemetry = Telemetry.read_csv(self.paths.telemetry)
        return self._telemetry

    @property
    def drives(self) -> DriveTrace:
        """What each robot's drives did, per tick (plant truth)."""
        if self._drives is None:
            self._drives = DriveTrace.read_csv(self.scenario, self.paths.drives)
        return self._drives

    @functools.cached_property
    def wire(self) -> WireLog:
        """The CAN log, read back per sender (:class:`~hil.kit.wire.WireLog`)."""
        return WireLog.read(self.paths.can_log, self.scenario, self.codec)

    # ------------------------------------------------------------ robots
    @functools.cached_property
    def robots(self) -> tuple[RobotReport, ...]:
        """Per robot, what its controller did (:class:`RobotReport`)."""
        wire = self.wire
        drives = self.drives
        out = []
        T = self.T_s
        for i in range(1, self.scenario.n_robots + 1):
            rw = wire.robot(i)
            lim = self.scenario.robots[i - 1].motor.torque_limit_Nm
            tol = 0.5 * self.codec.signal_scale(MessageKind.MOTOR_CMD, "TorqueRight")
            mags = np.max(np.abs(rw.cmd_torque), axis=1) if rw.commands else np.zeros(0)
            stops = np.nonzero(np.isin(rw.status_state, [int(s) for s in STOPPED_STATES]))[0]
            st = rw.final_state
            stats = self.driver_stats[i - 1] if len(self.driver_stats) >= i else {}
            proc = self.processes.get(f"r{i}", {})
            out.append(
                RobotReport(
                    robot=i,
                    final_state=None if st is None else st.name,
                    final_faults=_flag_names(rw.final_faults),
                    first_stop_report_s=float(rw.status_tick[stops[0]] * T) if stops.size else None,
                    commands=rw.commands,
                    max_abs_torque_Nm=float(mags.max()) if mags.size else 0.0,
                    torque_limit_Nm=lim,
                    commands_over_limit=int(np.count_nonzero(mags > lim + tol)),
                    bad_crc_frames=len(wire.bad_crc_of(i)),
                    watchdog_trips=int(stats.get("watchdog_trips", 0)),
                    command_conflicts=int(stats.get("command_conflicts", 0)),
                    stopped_driving_s=drives.stopped_at(i),
                    process_exit=proc.get("exit"),
                )
            )
        return tuple(out)

    def robot(self, i: int) -> RobotReport:
        """Robot ``i``'s report (1-based)."""
        return self.robots[i - 1]

    # ------------------------------------------------------------ faults
    def fault_onset(self) -> float | None:
        """The earliest start of an injected fault (s), or ``None`` without faults."""
        starts = [f.start_s for f in self.scenario.faults]
        return min(starts) if starts else None

    def fault_response(self, onset_s: float | None = None) -> FaultResponse:
        """How the team answered the fault that began at ``onset_s`` (default: the first one).

        Raises
        ------
        ValueError
            No ``onset_s`` and no fault in the run.
        """
        t0 = self.fault_onset() if onset_s is None else onset_s
        if t0 is None:
            raise ValueError("this run has no fault: pass onset_s (s)")
        drives = self.drives
        stopped = {i: drives.stopped_at(i, t0) for i in range(1, self.scenario.n_robots + 1)}
        team = None if any(v is None for v in stopped.values()) else max(stopped.values())  # type: ignore[type-var]
        tel = self.telemetry
        t = tel.col("t_s")
        sel = t >= t0 - 1e-12
        er = np.abs(tel.col("radial_err_m")[sel])
        if er.size and np.isfinite(er).any():
            j = int(np.nanargmax(er))
            exc, exc_t = float(er[j]), float(t[sel][j])
        else:
            exc, exc_t = math.nan, None
        wire = self.wire
        tmax = 0.0
        k0 = round(t0 / self.T_s)
        for rw in wire.robots:
            after = rw.cmd_tick >= k0
            if after.any():
                tmax = max(tmax, float(np.max(np.abs(rw.cmd_torque[after]))))
        return FaultResponse(
            onset_s=t0,
            robots_stopped_s=stopped,
            team_safe_s=team,
            max_excursion_m=exc,
            max_excursion_at_s=exc_t,
            wheel_work_after_J=drives.wheel_work_after(t0),
            wheel_work_after_safe_J=None if team is None else drives.wheel_work_after(team),
            max_abs_torque_after_Nm=tmax,
        )

    def describe(self) -> str:
        """One line: what ran, how, and where its files are."""
        return (
            f"{self.scenario.name}, {self.mode}, controller: {self.controller}, "
            f"plant {self.plant}; files in {self.paths.out_dir}"
        )


def _flag_names(bits: int) -> tuple[str, ...]:
    return tuple(f.name for f in FaultFlag if f and f.name and bits & int(f))
