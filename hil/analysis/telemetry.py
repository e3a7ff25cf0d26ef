"""Telemetry table of a run: truth from the plant, each robot's own view, commands.

One row per recorded tick; columns are named with units. Written as CSV
(header line, then numbers) so any tool reads it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

OBJECT_COLUMNS = (
    "t_s",
    "x_o_m",
    "y_o_m",
    "phi_rad",
    "vx_o_mps",
    "vy_o_mps",
    "omega_o_radps",
    "radial_err_m",
    "speed_mps",
    "phi_d_rad",
    "E_aug_J",
    "W_ext_J",
    "KE_plant_J",
    "Fe_x_N",
    "Fe_y_N",
    "W_slip_J",  # energy the tyres dissipated slipping (0 on the rolling plant)
)

ROBOT_COLUMNS = (
    "x_m",
    "y_m",
    "theta_rad",
    "castor_rad",
    "est_x_o_m",
    "est_y_o_m",
    "est_phi_rad",
    "lam_x_N",
    "lam_y_N",
    "est_lam_x_N",
    "est_lam_y_N",
    "tau_r_Nm",
    "tau_l_Nm",
    "qF_dot",
    "k_J",
    "state",
    # true slip speeds (plant): rim speed − hub ground speed per wheel, axle sideways
    "slip_r_mps",
    "slip_l_mps",
    "slip_lat_mps",
    # issue 10: the robot's own pose estimate (odometry, fused with its pose sensor)
    "est_x_m",
    "est_y_m",
    "est_theta_rad",
)


def columns(n_robots: int) -> list[str]:
    """All column names for ``n_robots`` robots (robot columns prefixed ``r{i}_``)."""
    return list(OBJECT_COLUMNS) + [f"r{i + 1}_{c}" for i in range(n_robots) for c in ROBOT_COLUMNS]


class Telemetry:
    """Preallocated table; rows appended per recorded tick."""

    def __init__(self, n_robots: int, capacity: int) -> None:
        self.names = columns(n_robots)
        self.index = {n: j for j, n in enumerate(self.names)}
        self.n_robots = n_robots
        self.data = np.full((max(capacity, 1), len(self.names)), math.nan)
        self.rows = 0

    def append(self, row: Sequence[float]) -> None:
        if self.rows == self.data.shape[0]:
            self.data = np.vstack([self.data, np.full_like(self.data, math.nan)])
        self.data[self.rows, : len(row)] = row
        self.rows += 1

    @property
    def table(self) -> NDArray[np.float64]:
        return self.data[: self.rows]

    def col(self, name: str) -> NDArray[np.float64]:
        return self.table[:, self.index[name]]

    def robot_col(self, i: int, name: str) -> NDArray[np.float64]:
        """Column ``name`` of robot ``i`` (1-based)."""
        return self.col(f"r{i}_{name}")

    def write_csv(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(
            path, self.table, delimiter=",", header=",".join(self.names), comments="", fmt="%.9g"
        )

    @classmethod
    def read_csv(cls, path: Path) -> Telemetry:
        with path.open(encoding="utf-8") as f:
            names = f.readline().strip().split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        first = ROBOT_COLUMNS[0]
        n = sum(1 for c in names if re.fullmatch(rf"r\d+_{first}", c))
        tel = cls(n, data.shape[0])
        if tel.names != names:
            raise ValueError(f"{path}: unexpected telemetry columns")
        tel.data[: data.shape[0]] = data
        tel.rows = data.shape[0]
        return tel
