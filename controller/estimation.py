"""Robot-local estimation (design §4 step 1): odometry and the object state.

Only robot i's own measurements enter: wheel angles, the joint angle ψ_i and
the joint force sensor. The firmware converts raw counts into angles and
hands them over in a :class:`SensorSnapshot`.
"""

from __future__ import annotations

import math
from typing import NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray

from controller.localization import PoseFilter, PoseFix
from controller.robot_model import RobotModel

TWO_PI = 2.0 * math.pi

Angle = TypeVar("Angle", float, NDArray[np.float64])


def wrap(a: Angle) -> Angle:
    """Wrap an angle (rad, a float or an array elementwise) to [−π, π)."""
    return (a + math.pi) % TWO_PI - math.pi


class SensorSnapshot(NamedTuple):
    """Robot i's latest sensor values at control time ``t``, scaled to SI units.

    Each stream carries its own sample time: when the firmware holds a
    value (a frame was late or rejected), the sample time is older than
    ``t`` and the controller predicts forward instead of differencing.

    Attributes
    ----------
    t : float
        Control time (s).
    odo_t : float
        Sample time of the wheel and joint angles (s), ``≤ t``.
    wheel_right, wheel_left : float
        Accumulated (unwrapped) wheel angles (rad).
    joint_angle : float
        ψ_i, object angle relative to the robot heading (rad).
    force_x, force_y : float
        Force the object exerts on the robot at the joint, robot frame (N).
    poses : tuple of PoseFix
        Absolute pose fixes received since the last tick, oldest first (none without a
        pose sensor); each carries its capture time.
    """

    t: float
    odo_t: float
    wheel_right: float
    wheel_left: float
    joint_angle: float
    force_x: float
    force_y: float
    poses: tuple[PoseFix, ...] = ()


class Estimate(NamedTuple):
    """Robot i's view of itself and of the object after one update (SI units)."""

    x: float
    y: float
    theta: float
    v: float
    omega: float
    x_o: float
    y_o: float
    phi: float
    xdot_o: float
    ydot_o: float
    phi_dot: float
    lambda_x: float
    lambda_y: float


class Odometry:
    """Dead reckoning from wheel angles plus joint-angle differentiation.

    Heading is a linear function of the wheel angles (no drift from
    integration); position integrates with the mid-point heading.
    Velocities are the averages over the last sample interval. Between
    samples (a held stream) :meth:`at` predicts with those velocities.

    With a :class:`~controller.localization.PoseFilter` (``pose_filter``) the pose
    increments go through the filter (the same arithmetic) and :meth:`correct` fuses
    absolute fixes; without one it is pure dead reckoning.
    """

    __slots__ = (
        "_psi",
        "_t",
        "_wl",
        "_wr",
        "filter",
        "model",
        "omega",
        "psi",
        "psi_dot",
        "started",
        "theta",
        "v",
        "x",
        "y",
    )

    def __init__(
        self,
        model: RobotModel,
        x: float,
        y: float,
        theta: float,
        pose_filter: PoseFilter | None = None,
    ) -> None:
        self.model = model
        self.x, self.y, self.theta = x, y, theta
        self.v = self.omega = self.psi = self.psi_dot = 0.0
        self._wr = self._wl = self._psi = self._t = 0.0
        self.started = False
        self.filter = pose_filter

    def update(self, t: float, wheel_right: float, wheel_left: float, psi: float) -> None:
        """Take a sample taken at ``t`` (s); a sample not newer than the last is ignored."""
        if not self.started:
            self._wr, self._wl, self._psi, self._t = wheel_right, wheel_left, psi, t
            self.psi = psi
            self.started = True
            if self.filter is not None:
                self.filter.start(t)
            return
        dt = t - self._t
        if dt <= 0.0:
            return
        m = self.model
        d_r = wheel_right - self._wr
        d_l = wheel_left - self._wl
        self._wr, self._wl, self._t = wheel_right, wheel_left, t
        ds = 0.5 * m.wheel_radius * (d_r + d_l)
        dth = 0.5 * m.wheel_radius * (d_r - d_l) / m.half_track
        if self.filter is None:
            mid = self.theta + 0.5 * dth
            self.x += ds * math.cos(mid)
            self.y += ds * math.sin(mid)
            self.theta += dth
        else:
            r = m.wheel_radius
            self.x, self.y, self.theta = self.filter.propagate(t, ds, dth, r * d_r, r * d_l)
        inv = 1.0 / dt
        self.v = ds * inv
        self.omega = dth * inv
        self.psi_dot = wrap(psi - self._psi) * inv
        self._psi = psi
        self.psi = psi

    def correct(self, fix: PoseFix) -> bool:
        """Fuse an absolute fix (needs a pose filter); True when it was fused."""
        if self.filter is None or not self.started:
            return False
        if self.filter.correct(fix) is None:
            return False
        self.x, self.y, self.theta = self.filter.pose
        return True

    def at(self, t: float) -> tuple[float, float, float, float]:
        """Predicted ``(x, y, θ, ψ)`` at ``t`` from the last sample and its velocities."""
        dt = t - self._t
        if dt <= 0.0 or not self.started:
            return self.x, self.y, self.theta, self.psi
        dth = self.omega * dt
        mid = self.theta + 0.5 * dth
        ds = self.v * dt
        return (
            self.x + ds * math.cos(mid),
            self.y + ds * math.sin(mid),
            self.theta + dth,
            self.psi + self.psi_dot * dt,
        )


def object_estimate(
    odo: Odometry, t: float, sx: float, sy: float, force_x: float, force_y: float
) -> Estimate:
    """Object pose and velocity seen from robot i at time ``t`` (design §4 step 1).

    ``φ = θ + ψ``, ``p = P + h f(θ)``, ``x_o = p − R(φ) s_i``,
    ``ẋ_o = J ζ − φ̇ S r_i``, and ``λ = −R(θ) F`` (force on the object).
    """
    m = odo.model
    h = m.joint_offset
    x, y, theta, psi = odo.at(t)
    c, s = math.cos(theta), math.sin(theta)
    phi = theta + psi
    phi_dot = odo.omega + odo.psi_dot
    cp, sp = math.cos(phi), math.sin(phi)
    rx, ry = cp * sx - sp * sy, sp * sx + cp * sy
    px, py = x + h * c, y + h * s
    # ṗ = J ζ = v f + h ω n
    pdx = odo.v * c - h * odo.omega * s
    pdy = odo.v * s + h * odo.omega * c
    return Estimate(
        x=x,
        y=y,
        theta=theta,
        v=odo.v,
        omega=odo.omega,
        x_o=px - rx,
        y_o=py - ry,
        phi=phi,
        xdot_o=pdx + phi_dot * ry,
        ydot_o=pdy - phi_dot * rx,
        phi_dot=phi_dot,
        lambda_x=-(c * force_x - s * force_y),
        lambda_y=-(s * force_x + c * force_y),
    )
