"""Metrics and verdict of a run (issue 2's criteria), from the telemetry table.

* radial error of the object centre: RMS over the steady window before the
  first disturbance, and again ``recovery_s`` after the last one ends;
* object speed against ``β v₀`` with ``β = sqrt(Σk_i / ΣĒ_i)`` from the
  controllers' own energies over the same window;
* orientation error ``|φ − φ_d|`` (RMS) in steady state;
* energy: drift of the total augmented energy, and its change against the
  external work ``∫ F_eᵀ ẋ_o dt``;
* the verdict of the online instability monitor (:mod:`hil.analysis.monitor`);
* on a floor, wheel slip: per robot the share of time a wheel slides (slip speed
  above the floor's ``slip_speed_mps``, where friction is past 71 % of μN) and the
  largest slip speed, over the run, the steady window before the push and the push.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from config import Scenario
from controller import OrientationTask
from controller.estimation import wrap
from dbc import STOPPED_STATES, NodeState
from firmware_model.reports import json_safe
from hil.analysis.telemetry import Telemetry


def orientation_task(scn: Scenario) -> OrientationTask:
    """The scenario's orientation task as the controllers run it (its ``target`` is φ_d)."""
    o = scn.controller.orientation
    c = scn.field.centre_m
    return OrientationTask(K_p=o.K_p, K_v=o.K_v, mode=o.task, phi=o.phi_rad, cx=c[0], cy=c[1])


@dataclass(frozen=True)
class Windows:
    before: tuple[float, float]
    after: tuple[float, float] | None
    dist_start: float | None
    dist_end: float | None


def windows(scn: Scenario, t_end: float) -> Windows:
    m = scn.metrics
    if scn.disturbances:
        d0 = min(d.start_s for d in scn.disturbances)
        d1 = max(d.end_s for d in scn.disturbances)
        before = (max(0.0, d0 - m.steady_window_s), d0)
        a0 = d1 + m.recovery_s
        after = (a0, min(a0 + m.steady_window_s, t_end)) if a0 < t_end else None
        return Windows(before, after, d0, d1)
    return Windows((max(0.0, t_end - m.steady_window_s), t_end), None, None, None)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def summarize(
    scn: Scenario,
    tel: Telemetry,
    unstable_reason: str | None,
    unstable_at: float | None,
) -> dict[str, Any]:
    """Metrics and verdict of one run (JSON-serialisable)."""
    m = scn.metrics
    t = tel.col("t_s")
    t_end = float(t[-1]) + scn.timing.T_s if t.size else 0.0
    w = windows(scn, t_end)
    er = tel.col("radial_err_m")
    speed = tel.col("speed_mps")
    n = tel.n_robots
    k_sum = np.sum([tel.robot_col(i + 1, "k_J") for i in range(n)], axis=0)
    ebar_sum = n * scn.controller.pvfc.E_bar_J
    v0 = scn.field.speed
    phi_err = wrap(tel.col("phi_rad") - tel.col("phi_d_rad"))

    def sel(win: tuple[float, float]) -> np.ndarray:
        return (t >= win[0]) & (t < win[1])

    out: dict[str, Any] = {"scenario": scn.name, "duration_s": t_end, "ticks": int(t.size)}
    b = sel(w.before)
    beta = float(np.sqrt(np.mean(k_sum[b]) / ebar_sum)) if b.any() else math.nan
    mean_speed = float(np.mean(speed[b])) if b.any() else math.nan
    out["window_before_s"] = list(w.before)
    out["radial_rms_before_m"] = _rms(er[b])
    out["beta"] = beta
    out["speed_mean_mps"] = mean_speed
    out["speed_expected_mps"] = beta * v0
    out["speed_rel_error"] = abs(mean_speed - beta * v0) / (beta * v0) if beta > 0 else math.nan
    out["phi_rms_before_rad"] = _rms(phi_err[b])
    if w.after is not None:
        a = sel(w.after)
        out["window_after_s"] = list(w.after)
        out["radial_rms_after_m"] = _rms(er[a])
        out["phi_rms_after_rad"] = _rms(phi_err[a])
        after_end = t >= (w.dist_end or 0.0)
        bad = np.nonzero(after_end & (np.abs(er) > m.radial_rms_max_m))[0]
        out["recovery_time_s"] = (
            0.0 if bad.size == 0 else float(t[bad[-1]] + scn.timing.T_s - (w.dist_end or 0.0))
        )
    e = tel.col("E_aug_J")
    wext = tel.col("W_ext_J")
    if e.size:
        out["E_aug_start_J"] = float(e[0])
        out["E_aug_end_J"] = float(e[-1])
        out["E_aug_change_J"] = float(e[-1] - e[0])
        out["W_ext_J"] = float(wext[-1])
        out["E_aug_drift_rel"] = float((e[-1] - e[0]) / e[0]) if e[0] else math.nan
        out["energy_balance_rel_error"] = (
            float((e[-1] - e[0] - wext[-1]) / abs(wext[-1])) if abs(wext[-1]) > 1e-9 else None
        )
    for i in range(n):
        tr = tel.robot_col(i + 1, "tau_r_Nm")
        tl = tel.robot_col(i + 1, "tau_l_Nm")
        out[f"r{i + 1}_max_abs_torque_Nm"] = (
            float(np.max(np.abs(np.r_[tr, tl]))) if tr.size else 0.0
        )

    if scn.floor is not None:
        out["slip"] = slip_metrics(scn, tel, w)

    checks: dict[str, bool] = {
        "radial_rms_before": out["radial_rms_before_m"] <= m.radial_rms_max_m,
        "speed": out["speed_rel_error"] <= m.speed_tol,
        "phi_rms": out["phi_rms_before_rad"] <= m.phi_rms_max_rad,
    }
    if w.after is not None:
        checks["radial_rms_after"] = out["radial_rms_after_m"] <= m.radial_rms_max_m
    out["checks"] = checks
    stop = _safety_stop(tel)
    if stop is not None:
        out["safety_stop"] = stop
    if unstable_reason is not None:
        out["verdict"] = "unstable"
        out["unstable_reason"] = unstable_reason
        out["unstable_at_s"] = unstable_at
    elif all(checks.values()):
        out["verdict"] = "converged"  # (a stop after the judged windows is reported, not judged)
    elif stop is not None:
        out["verdict"] = "stopped"  # the criteria failed because the firmware stopped a robot
    else:
        out["verdict"] = "not_converged"
    return json_safe(out)


def slip_speeds(tel: Telemetry, robot: int) -> np.ndarray:
    """Robot ``robot``'s (1-based) slip speed per row: the larger wheel's |s| (m/s)."""
    sr = tel.robot_col(robot, "slip_r_mps")
    sl = tel.robot_col(robot, "slip_l_mps")
    lat = tel.robot_col(robot, "slip_lat_mps")
    return np.sqrt(np.maximum(sr * sr, sl * sl) + lat * lat)


def slip_metrics(scn: Scenario, tel: Telemetry, w: Windows) -> dict[str, Any]:
    """Time share of sliding and largest slip speed, per robot and for the team.

    A wheel *slides* while its slip speed exceeds the floor's ``slip_speed_mps``;
    below it the regularised contact creeps (the law's linear regime). Windows: the
    whole run, ``before`` (the steady window before the first disturbance) and
    ``push`` (first disturbance start to last end), when there is one.
    """
    assert scn.floor is not None
    thr = scn.floor.slip_speed_mps
    t = tel.col("t_s")
    spans: dict[str, np.ndarray] = {"run": np.ones(t.shape, dtype=bool)}
    if w.dist_start is not None and w.dist_end is not None:
        spans["before"] = (t >= w.before[0]) & (t < w.before[1])
        spans["push"] = (t >= w.dist_start) & (t < w.dist_end)
    speeds = np.array([slip_speeds(tel, i + 1) for i in range(tel.n_robots)]).reshape(
        tel.n_robots, t.size
    )
    team = np.max(speeds, axis=0) if speeds.size else np.zeros(0)

    def stats(x: np.ndarray) -> dict[str, float]:
        ok = x[np.isfinite(x)]
        if ok.size == 0:
            return {"time_share": math.nan, "max_mps": math.nan}
        return {"time_share": float(np.mean(ok > thr)), "max_mps": float(np.max(ok))}

    out: dict[str, Any] = {"threshold_mps": thr}
    for name, sel in spans.items():
        out[name] = stats(team[sel]) | {
            f"r{i + 1}": stats(speeds[i][sel]) for i in range(tel.n_robots)
        }
    w_slip = tel.col("W_slip_J")
    out["energy_J"] = float(w_slip[-1]) if w_slip.size else 0.0
    return out


def _safety_stop(tel: Telemetry) -> dict[str, Any] | None:
    """The first robot to leave RUN for SAFE_STOP or FAULT, and when (or ``None``)."""
    t = tel.col("t_s")
    first: dict[str, Any] | None = None
    for i in range(1, tel.n_robots + 1):
        st = tel.robot_col(i, "state")
        hit = np.nonzero(np.isin(st, [int(s) for s in STOPPED_STATES]))[0]
        if hit.size and (first is None or t[hit[0]] < first["at_s"]):
            first = {"robot": i, "state": NodeState(int(st[hit[0]])).name, "at_s": float(t[hit[0]])}
    return first
