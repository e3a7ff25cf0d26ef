"""What each robot's drives did, tick by tick, from the plant's truth (not what a controller says).

:class:`DriveProbe` is fed by the plant's per-tick hook (``RunOptions.on_tick`` in
process, ``PlantOptions.on_tick`` for the plant daemon) right after tick k's sensor
frames: the wheel torques the emulated motor drivers hold over ``[t_k, t_k+1)``, the
wheel speeds at ``t_k``, whether each driver has cut torque, and the integrated wheel
work of the whole team. :class:`DriveTrace` is the table (``drives.csv``) and answers the
question a safety requirement asks: *when did this robot stop driving, for good?*

A wheel **drives** in a tick when its torque pushes along its motion: ``τ·ω > 0`` while
``|ω|`` is at least one encoder count per control period (:func:`speed_resolution`).
Below that speed no controller can know the wheel's direction from its encoder, so a
damper's torque there may have either sign without the drive pushing anything. A robot
is *stopped* at the start of the final stretch of ticks in which neither wheel drives
(a driver with torque off holds zero torque, which never drives).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from config import Scenario
from hil.emulator.node import PlantNode

#: Per-robot columns of ``drives.csv`` (prefixed ``r{i}_``).
ROBOT_COLUMNS = ("tau_r_Nm", "tau_l_Nm", "omega_r_radps", "omega_l_radps", "torque_off")
#: Leading columns: time and the team's integrated wheel work.
TEAM_COLUMNS = ("t_s", "W_wheel_J")


def columns(n_robots: int) -> list[str]:
    """Column names of a drive table for ``n_robots`` robots."""
    return list(TEAM_COLUMNS) + [f"r{i + 1}_{c}" for i in range(n_robots) for c in ROBOT_COLUMNS]


def speed_resolution(scn: Scenario, robot: int) -> float:
    """One wheel-encoder count per control period (rad/s): below it a wheel's direction is unknown.

    Parameters
    ----------
    scn : Scenario
    robot : int
        1-based.
    """
    cpr = scn.robots[robot - 1].wheel_encoder.counts_per_rev
    return 2.0 * math.pi / cpr / scn.timing.T_s


class DriveProbe:
    """Per-tick recorder of every robot's drives (plant truth).

    Parameters
    ----------
    scn : Scenario
        The run's scenario (robot geometry for the wheel speeds).
    """

    def __init__(self, scn: Scenario) -> None:
        self.scn = scn
        self.n = scn.n_robots
        self.T_s = scn.timing.T_s
        self._geom = [(r.body.half_track_m, 1.0 / r.body.wheel_radius_m) for r in scn.robots]
        self._rows: list[tuple[float, ...]] = []
        self.driver_stats: list[dict[str, int]] = [{} for _ in range(self.n)]
        self._plant: PlantNode | None = None

    @property
    def rows(self) -> int:
        return len(self._rows)

    def on_tick(self, k: int, plant: PlantNode) -> None:
        """Record tick ``k`` (call after the plant node's ``begin_tick(k)``)."""
        self._plant = plant
        row: list[float] = [k * self.T_s, plant.plant.work[0]]
        joints = plant.joints
        drivers = plant.drivers
        for i, (b, inv_r) in enumerate(self._geom):
            tau_r, tau_l = plant.tau[i]
            if joints:
                j = joints[i]
                v, bw = j.v, b * j.omega
                row += (tau_r, tau_l, (v + bw) * inv_r, (v - bw) * inv_r)
            else:
                row += (tau_r, tau_l, math.nan, math.nan)
            row.append(1.0 if drivers[i].torque_off else 0.0)
        self._rows.append(tuple(row))

    def finish(self) -> None:
        """Keep the motor drivers' counters of the run (call once it is over)."""
        if self._plant is None:
            return
        for i, d in enumerate(self._plant.drivers):
            self.driver_stats[i] = {
                "watchdog_trips": d.watchdog_trips,
                "command_conflicts": d.conflicts,
                "valid_commands": d.valid_commands,
            }

    def trace(self) -> DriveTrace:
        """The table recorded so far."""
        width = len(columns(self.n))
        table = np.array(self._rows, dtype=np.float64).reshape(-1, width)
        return DriveTrace(self.scn, table)

    def write_csv(self, path: Path) -> None:
        """``drives.csv``: header line, then one row per tick."""
        self.trace().write_csv(path)


class DriveTrace:
    """The drive table of one run (``drives.csv``): one row per tick.

    Parameters
    ----------
    scn : Scenario
        The run's scenario.
    table : ndarray, shape (ticks, 2 + 5 N)
        :func:`columns` order.
    """

    def __init__(self, scn: Scenario, table: NDArray[np.float64]) -> None:
        self.scn = scn
        self.n = scn.n_robots
        self.names = columns(self.n)
        if table.ndim != 2 or table.shape[1] != len(self.names):
            raise ValueError(f"drive table: expected {len(self.names)} columns")
        self.table = table
        self.index = {c: j for j, c in enumerate(self.names)}

    @classmethod
    def read_csv(cls, scn: Scenario, path: Path) -> DriveTrace:
        """Read a ``drives.csv`` written for ``scn``."""
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        if data.size == 0:
            data = np.zeros((0, len(columns(scn.n_robots))))
        return cls(scn, data)

    def write_csv(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(
            path, self.table, delimiter=",", header=",".join(self.names), comments="", fmt="%.17g"
        )

    @property
    def ticks(self) -> int:
        return int(self.table.shape[0])

    @property
    def t(self) -> NDArray[np.float64]:
        """Tick times (s), shape (ticks,)."""
        return self.table[:, 0]

    def col(self, robot: int, name: str) -> NDArray[np.float64]:
        """Column ``name`` (:data:`ROBOT_COLUMNS`) of robot ``robot`` (1-based)."""
        return self.table[:, self.index[f"r{robot}_{name}"]]

    def wheel_power(self, robot: int) -> NDArray[np.float64]:
        """Power into each wheel at each tick, shape (ticks, 2) (W): τ·ω, right then left."""
        tr, tl = self.col(robot, "tau_r_Nm"), self.col(robot, "tau_l_Nm")
        wr, wl = self.col(robot, "omega_r_radps"), self.col(robot, "omega_l_radps")
        return np.stack([tr * wr, tl * wl], axis=1)

    def driving(self, robot: int) -> NDArray[np.bool_]:
        """Per tick, whether a wheel of robot ``robot`` pushes along its motion (module doc)."""
        q = speed_resolution(self.scn, robot)
        p = self.wheel_power(robot)
        wr, wl = self.col(robot, "omega_r_radps"), self.col(robot, "omega_l_radps")
        moving = np.stack([np.abs(wr) >= q, np.abs(wl) >= q], axis=1)
        return np.asarray(np.any((p > 0.0) & moving, axis=1))

    def stopped_at(self, robot: int, after_s: float = 0.0) -> float | None:
        """Start of the final stretch, at or after ``after_s``, in which the robot never drives.

        ``None`` when it still drives in the run's last tick (or the run ended before
        ``after_s``).
        """
        t = self.t
        if not t.size or t[-1] < after_s - 1e-12:
            return None
        drv = self.driving(robot)
        hit = np.nonzero(drv)[0]
        if hit.size and hit[-1] == t.size - 1:
            return None
        start = float(t[hit[-1] + 1]) if hit.size else float(t[0])
        return max(start, after_s)

    def last_driving(self, robot: int, after_s: float = 0.0) -> dict[str, Any] | None:
        """The last tick at or after ``after_s`` in which the robot drove: time, wheel powers."""
        drv = self.driving(robot) & (self.t >= after_s - 1e-12)
        hit = np.nonzero(drv)[0]
        if not hit.size:
            return None
        j = int(hit[-1])
        p = self.wheel_power(robot)[j]
        return {
            "t_s": float(self.t[j]),
            "power_W": (float(p[0]), float(p[1])),
            "torque_Nm": (
                float(self.col(robot, "tau_r_Nm")[j]),
                float(self.col(robot, "tau_l_Nm")[j]),
            ),
        }

    def wheel_work_after(self, t_s: float) -> float:
        """Work of every wheel torque of the team from ``t_s`` to the end (J, plant truth)."""
        t = self.t
        if not t.size:
            return 0.0
        w = self.table[:, 1]
        j = int(np.searchsorted(t, t_s - 1e-12))
        if j >= t.size:
            return 0.0
        return float(w[-1] - w[j])
