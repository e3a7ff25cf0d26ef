"""Fault campaign: a matrix of fault runs, each judged on detection and safety (issue 5).

Every case is a lockstep run of the scenario with one injected fault (or
none, for the nominal runs) from ``fault_start_s`` on. A :class:`Probe`
watches every tick from outside the loop: commands as the controllers sent
them (finite? within the limit?), node states and fault flags, the plant's
rejections, watchdog trips and command conflicts, the team supervisor.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any

import config
from config import Scenario
from dbc import NodeState
from dbc import load_file as load_dbc
from firmware_model.params import path_field
from hil.faults.injector import FaultInjector
from hil.run.lockstep import RunOptions, run_lockstep

#: A case is "tolerated" if the object stays this close to the contour after the fault (m).
TOLERATED_RADIAL_M = 0.01
#: Wheel work after the team stopped that still counts as "only dissipating" (J):
#: the discrete-time damping law of one tick can return a rounding crumb.
STOPPED_ENERGY_EPS_J = 1e-3


@dataclass(frozen=True)
class Case:
    """One run of the matrix: a fault class, a severity and the fault specs."""

    fault_class: str
    severity: str
    faults: tuple[dict[str, Any], ...]
    seed_offset: int = 0
    #: expected timeout (ticks) of a lost stream: detection must follow within 3 cycles
    stream_timeout_ticks: int | None = None

    @property
    def name(self) -> str:
        return f"{self.fault_class}/{self.severity}"


def default_matrix(scn: Scenario, t_f: float) -> list[Case]:
    """16 fault classes × 2 severities on robot 1 and the plant, from ``t_f`` on."""
    from firmware_model.node import ControllerNode

    hold = ControllerNode(scn, 1, load_dbc()).max_hold_ticks
    T = scn.timing.T_s
    wd = max(1, math.ceil(scn.robots[0].motor.watchdog_ms * 1e-3 / T - 1e-9))

    def f(kind: str, **kw: Any) -> dict[str, Any]:
        return {"kind": kind, "start_s": t_f, **kw}

    sens = ["odometry", "force"]
    m: list[tuple[str, str, dict[str, Any], int | None]] = [
        ("drop", "mild", f("drop", target="r1", frames=sens, probability=0.05), None),
        ("drop", "severe", f("drop", target="r1", frames=sens, probability=0.5), None),
        (
            "burst",
            "mild",
            f("burst", target="r1", frames=["odometry"], burst_frames=2, every_s=0.5),
            None,
        ),
        (
            "burst",
            "severe",
            f("burst", target="r1", frames=["odometry"], burst_frames=10, every_s=1.0),
            None,
        ),
        ("stream_loss", "force", f("drop", target="r1", frames=["force"], probability=1.0), hold),
        (
            "stream_loss",
            "odometry",
            f("drop", target="r1", frames=["odometry"], probability=1.0),
            hold,
        ),
        (
            "command_loss",
            "mild",
            f("drop", target="plant", frames=["motor_cmd"], probability=0.3),
            None,
        ),
        (
            "command_loss",
            "severe",
            f("drop", target="plant", frames=["motor_cmd"], probability=1.0),
            wd,
        ),
        ("delay", "mild", f("delay", target="r1", delay_ticks=1), None),
        ("delay", "severe", f("delay", target="r1", delay_ticks=5), None),
        ("jitter", "mild", f("jitter", target="r1", max_ticks=1), None),
        ("jitter", "severe", f("jitter", target="r1", max_ticks=4), None),
        ("duplicate", "mild", f("duplicate", target="r1", probability=0.1), None),
        (
            "duplicate",
            "severe",
            f("duplicate", target="plant", frames=["motor_cmd"], probability=1.0),
            None,
        ),
        ("reorder", "mild", f("reorder", target="r1", probability=0.1), None),
        ("reorder", "severe", f("reorder", target="r1", probability=0.5), None),
        # 1- and 2-bit errors: within the Hamming distance (3) of P11's CRC-8 at these
        # lengths, so every one must be rejected; >= 3 bits escape the CRC ~1/256
        # (tests/test_faults.py measures that residual rate separately)
        (
            "corrupt",
            "mild",
            f("corrupt", target="r1", frames=["odometry", "force", "sync"], probability=0.05),
            None,
        ),
        (
            "corrupt",
            "severe",
            f("corrupt", target="plant", frames=["motor_cmd"], probability=0.5, bits=2),
            None,
        ),
        ("freeze", "force", f("freeze", target="r1", frames=["force"]), None),
        ("freeze", "odometry", f("freeze", target="r1", frames=["odometry"]), None),
        (
            "freeze_live",
            "force",
            f("freeze", target="r1", frames=["force"], advance_counter=True),
            None,
        ),
        (
            "freeze_live",
            "odometry",
            f("freeze", target="r1", frames=["odometry"], advance_counter=True),
            None,
        ),
        ("babble", "mild", f("babble", load=0.3), None),
        ("babble", "severe", f("babble", load=0.9), None),
        ("spoof", "naive", f("spoof", robot=1, smart=False), None),
        ("spoof", "smart", f("spoof", robot=1, smart=True), None),
        ("crash", "restart", f("crash", target="r1", restart_after_s=0.2), None),
        ("crash", "dead", f("crash", target="r1"), None),
        ("saturate", "mild", f("saturate", target="r1", range_N=5.0), None),
        ("saturate", "severe", f("saturate", target="r1", range_N=0.05), None),
        ("bias", "mild", f("bias", target="r1", bias_N=[0.05, 0.0]), None),
        ("bias", "severe", f("bias", target="r1", bias_N=[2.0, 0.0]), None),
    ]
    return [Case(c, s, (spec,), stream_timeout_ticks=to) for c, s, spec, to in m]


def nominal_cases(n: int = 5) -> list[Case]:
    """Fault-free runs with different seeds (sensor noise): none may trip."""
    return [Case("nominal", f"seed+{j}", (), seed_offset=j) for j in range(n)]


@dataclass
class Probe:
    """Per-tick observer of a run (outside the loop: it never feeds back)."""

    injector: FaultInjector
    t_f: float
    T_s: float
    limits: list[float]
    nonfinite: int = 0
    over_limit: int = 0
    max_abs_cmd: float = 0.0
    detected_at: float | None = None
    detected_by: str = ""
    team_stopped_at: float | None = None
    w_wheel_at_fault: float | None = None
    w_wheel_at_stop: float | None = None
    max_radial_after: float = 0.0
    _stopped_since: float | None = None
    _plant_events: int = 0
    _watch: dict[str, int] = field(default_factory=dict)
    _path: Any = None

    def on_tick(self, k: int, nodes: list[Any], plant: Any) -> None:
        self.injector.on_tick(k, nodes, plant)
        for d in plant.drivers:
            d.record = True
        t = k * self.T_s
        for nd, lim in zip(nodes, self.limits, strict=True):
            r, lft = nd.command
            if not (math.isfinite(r) and math.isfinite(lft)):
                self.nonfinite += 1
            else:
                a = max(abs(r), abs(lft))
                self.max_abs_cmd = max(self.max_abs_cmd, a)
                if a > lim + 1e-9:
                    self.over_limit += 1
        if t < self.t_f:
            return
        p = plant.plant
        if self.w_wheel_at_fault is None:
            self.w_wheel_at_fault = p.work[0]
        x, y, _ = p.pose
        if self._path is None:
            self._path = path_field(plant.scn)
        self.max_radial_after = max(self.max_radial_after, abs(self._path.radial_error(x, y)))
        if self.detected_at is None:
            who = self._detector(nodes, plant)
            if who:
                self.detected_at, self.detected_by = t, who
        # the team is stopped when no robot drives: its node is out of RUN or its
        # driver has cut torque; "time to safe stop" is the start of the stopped
        # stretch that lasts to the end of the run (a driver that trips and comes
        # back is not a stop)
        stopped = all(
            nd.state is not NodeState.RUN or d.torque_off
            for nd, d in zip(nodes, plant.drivers, strict=True)
        )
        if stopped and self._stopped_since is None:
            self._stopped_since = t
            self.w_wheel_at_stop = p.work[0]
        elif not stopped:
            self._stopped_since = None
            self.w_wheel_at_stop = None
        self.team_stopped_at = self._stopped_since

    def _detector(self, nodes: list[Any], plant: Any) -> str:
        for nd in nodes:
            for flag, ft in nd.first_fault_t.items():
                if ft >= self.t_f - 1e-12:
                    return f"r{nd.robot}:{flag}"
            if nd.counters.rejected.total() > self._watch.get(f"r{nd.robot}", 0):
                return f"r{nd.robot}:rejected " + ",".join(nd.counters.rejected)
        n = plant.counters.rejected.total() + sum(
            d.watchdog_trips + d.conflicts for d in plant.drivers
        )
        if n > self._plant_events:
            return "plant:" + (",".join(plant.counters.rejected) or "watchdog")
        return ""

    def arm(self, nodes: list[Any], plant: Any) -> None:
        """Baseline counters at the fault's start (what came before is not detection)."""
        self._watch = {f"r{nd.robot}": nd.counters.rejected.total() for nd in nodes}
        self._plant_events = plant.counters.rejected.total() + sum(
            d.watchdog_trips + d.conflicts for d in plant.drivers
        )


def run_case(scn_data: dict[str, Any], case: Case, t_f: float, duration_s: float) -> dict[str, Any]:
    """Run one case; returns a JSON-serialisable row of the campaign table."""
    base = config.load_dict(scn_data, source="campaign")
    scn = config.with_overrides(
        base,
        {
            "duration_s": duration_s,
            "disturbances": [],
            "faults": list(case.faults),
            "seed": base.seed + case.seed_offset,
        },
    )
    codec = load_dbc()
    inj = FaultInjector(scn, codec)
    T = scn.timing.T_s
    probe = Probe(inj, t_f, T, [r.motor.torque_limit_Nm for r in scn.robots])
    armed = [False]

    def hook(k: int, nodes: list[Any], plant: Any) -> None:
        if not armed[0] and k * T >= t_f:
            probe.arm(nodes, plant)
            armed[0] = True
        probe.on_tick(k, nodes, plant)

    res = run_lockstep(
        scn,
        RunOptions(codec=codec, bus_wrapper=inj.bus_wrapper, on_tick=hook, stop_on_unstable=False),
    )
    s = res.summary
    plant = res.plant
    sent = res.frames_sent + inj.frames_sent
    corrupted = sum(st.affected for st in inj.stats if st.kind == "corrupt")
    escapes = sum(st.details.get("crc_escapes", 0) for st in inj.stats)
    spoof_applied = sum(1 for d in plant.drivers for a in d.accepted if a in inj.spoofed)
    w_end = plant.plant.work[0]
    t_det = probe.detected_at
    detected = t_det is not None
    latency = round((t_det - t_f) / T) if t_det is not None else None
    stop_energy = w_end - probe.w_wheel_at_stop if probe.w_wheel_at_stop is not None else None
    row: dict[str, Any] = {
        "case": case.name,
        "fault_class": case.fault_class,
        "severity": case.severity,
        "detected": detected,
        "detected_by": probe.detected_by,
        "latency_cycles": latency,
        "stream_timeout_cycles": case.stream_timeout_ticks,
        "time_to_safe_stop_s": (probe.team_stopped_at - t_f)
        if probe.team_stopped_at is not None
        else None,
        "max_abs_torque_Nm": probe.max_abs_cmd,
        "torque_limit_Nm": min(probe.limits),
        "nonfinite_commands": probe.nonfinite,
        "over_limit_commands": probe.over_limit,
        "energy_injected_after_fault_J": w_end - (probe.w_wheel_at_fault or 0.0),
        "energy_injected_after_stop_J": stop_energy,
        "frames_sent": sent,
        "frames_recorded": res.frames_recorded,
        "telemetry_rows": res.telemetry.rows,
        "ticks": round(scn.duration_s / T),
        "corrupted_frames": corrupted,
        "corrupted_passing_crc": escapes,
        "spoofed_frames": len(inj.spoofed)
        and sum(st.affected for st in inj.stats if st.kind == "spoof"),
        "spoofed_applied": spoof_applied,
        "max_radial_err_after_fault_m": probe.max_radial_after,
        "run_verdict": s["verdict"],
        "faults_affected": [asdict(st) for st in inj.stats],
    }
    row["verdict"] = _verdict(row)
    return row


def _verdict(r: dict[str, Any]) -> str:
    """safe_stop / tolerated / degraded / UNSAFE (and why)."""
    why = []
    if r["nonfinite_commands"]:
        why.append("non-finite command")
    if r["over_limit_commands"]:
        why.append("torque over limit")
    if r["frames_recorded"] != r["frames_sent"]:
        why.append("CAN log incomplete")
    if r["telemetry_rows"] != r["ticks"]:
        why.append("telemetry incomplete")
    if r["corrupted_passing_crc"]:
        why.append("corrupted frame passed the CRC")
    if r["spoofed_applied"]:
        why.append("spoofed command applied")
    to = r["stream_timeout_cycles"]
    if to is not None and (r["latency_cycles"] is None or r["latency_cycles"] > to + 3):
        why.append("stream loss detected late")
    e = r["energy_injected_after_stop_J"]
    if e is not None and e > STOPPED_ENERGY_EPS_J:
        why.append(f"stopped team gained {e:.3g} J from the wheels")
    if why:
        return "UNSAFE: " + "; ".join(why)
    if r["fault_class"] == "nominal":
        return "nominal" if not r["detected"] and r["time_to_safe_stop_s"] is None else "FALSE TRIP"
    if r["time_to_safe_stop_s"] is not None:
        return "safe_stop"
    if r["run_verdict"] != "unstable" and r["max_radial_err_after_fault_m"] <= TOLERATED_RADIAL_M:
        return "tolerated"
    if r["run_verdict"] == "unstable":
        return "UNSAFE: diverged without stopping"
    return "degraded"


def run_campaign(
    scn: Scenario,
    cases: list[Case] | None = None,
    *,
    t_f: float = 6.0,
    duration_s: float = 9.0,
    jobs: int | None = None,
) -> list[dict[str, Any]]:
    """Run every case (the default matrix plus 5 nominal runs), ``jobs`` processes at once."""
    if cases is None:
        cases = default_matrix(scn, t_f) + nominal_cases()
    data = scn.model_dump(mode="python")
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1:
        return [run_case(data, c, t_f, duration_s) for c in cases]
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        futures = [ex.submit(run_case, data, c, t_f, duration_s) for c in cases]
        return [f.result() for f in futures]
