"""Metrics and verdict of a run (issue 2's criteria), from the telemetry table.

* radial error of the object centre: RMS over the steady window before the
  first disturbance, and again ``recovery_s`` after the last one ends;
* object speed against ``β v₀`` with ``β = sqrt(Σk_i / ΣĒ_i)`` from the
  controllers' own energies over the same window;
* orientation error ``|φ − φ_d|`` (RMS) in steady state;
* energy: drift of the total augmented energy, and its change against the
  external work ``∫ F_eᵀ ẋ_o dt``;
* the verdict of the online instability monitor (:mod:`hil.analysis.monitor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from config import Scenario
from controller import OrientationTask
from controller.estimation import wrap
from controller.fields import PathField
from dbc import STOPPED_STATES, NodeState
from firmware_model import params
from firmware_model.reports import json_safe
from hil.analysis.telemetry import Telemetry


def orientation_task(scn: Scenario, path: PathField | None = None) -> OrientationTask:
    """The scenario's orientation task as the controllers run it (its ``target`` is φ_d)."""
    return params.orientation_task(scn, path)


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
    if scn.controller.law == "tracking":  # the clock sets the speed, not an energy
        beta = params.tracking_params(scn).speed / v0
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
