"""Emulated devices of one robot: motor driver, encoders, force sensor.

They turn the plant's true state into what real hardware would put on
the bus (counts, quantised and noisy forces, saturation) and turn received
commands into wheel torques the way a motor driver would (limit, watchdog,
zero-order hold with the bus's transport delay).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


class MotorDriver:
    """Torque-mode motor driver of one robot's two wheels.

    Parameters
    ----------
    torque_limit : float
        The driver's own current limit as torque (N·m); commands beyond it
        are clamped (the controller should never send them).
    watchdog_ticks : int
        Control ticks without a valid command after which torque is cut
        (the ``watchdog_ms`` of the config, rounded up to ticks).
    delay_ticks : int
        Transport delay: a command received during tick k is applied from
        tick ``k + delay_ticks`` (1 = one sample, as on a real CAN loop).
    """

    __slots__ = (
        "_queue",
        "accepted",
        "compromised",
        "conflicts",
        "current",
        "delay",
        "enabled",
        "last_valid_tick",
        "limit",
        "record",
        "torque_off",
        "valid_commands",
        "watchdog_ticks",
        "watchdog_trips",
    )

    def __init__(self, torque_limit: float, watchdog_ticks: int, delay_ticks: int) -> None:
        self.limit = torque_limit
        self.watchdog_ticks = watchdog_ticks
        self.delay = delay_ticks
        self._queue: deque[tuple[int, tuple[float, float]]] = deque()
        self.current = (0.0, 0.0)
        self.enabled = True
        self.last_valid_tick: int | None = None
        self.torque_off = True
        self.valid_commands = 0
        self.watchdog_trips = 0
        self.compromised = False  # a second command source was seen: torque off, latched
        self.conflicts = 0
        self.record = False  # keep every applied command's payload (fault campaigns)
        self.accepted: list[bytes] = []

    def conflict(self, tick: int) -> None:
        """A second source on the command id: drop this tick's command, latch torque off."""
        self.conflicts += 1
        self.compromised = True
        while self._queue and self._queue[-1][0] == tick + self.delay:
            self._queue.pop()
            if self.record and self.accepted:
                self.accepted.pop()

    def command(self, tick: int, mode: int, right: float, left: float, raw: bytes = b"") -> None:
        """A command frame that passed E2E arrived during ``tick``."""
        lim = self.limit
        if mode == 0 or not (math.isfinite(right) and math.isfinite(left)):
            cmd = (0.0, 0.0)
        else:
            cmd = (max(-lim, min(lim, right)), max(-lim, min(lim, left)))
        self._queue.append((tick + self.delay, cmd))
        self.last_valid_tick = tick
        self.valid_commands += 1
        if self.record:
            self.accepted.append(raw)

    def torque(self, tick: int) -> tuple[float, float]:
        """Wheel torques (τ_R, τ_L) held over ``[t_tick, t_tick+1)`` (N·m)."""
        q = self._queue
        while q and q[0][0] <= tick:
            self.current = q.popleft()[1]
            self.torque_off = False
        last = self.last_valid_tick
        if (
            not self.enabled
            or self.compromised
            or last is None
            or tick - last > self.watchdog_ticks
        ):
            if not self.torque_off and last is not None:
                self.watchdog_trips += 1
            self.torque_off = True
            q.clear()
            self.current = (0.0, 0.0)
        return self.current


@dataclass(frozen=True, slots=True)
class WheelEncoder:
    """Incremental wheel encoder: a counter of ``counts_per_rev`` per wheel turn.

    The counter wraps at ``modulo`` (the bus signal width) and starts at an
    arbitrary ``offset``, as a real counter register does.
    """

    counts_per_rev: int
    modulo: int
    offset: int = 0

    def counts(self, angle: float) -> int:
        return (math.floor(angle * self.counts_per_rev / TWO_PI) + self.offset) % self.modulo


@dataclass(frozen=True, slots=True)
class JointEncoder:
    """Absolute joint encoder: ψ in [0, 2π) as ``counts_per_rev`` steps.

    ``zero`` (rad) is its zero error as mounted: it reads ψ + zero.
    """

    counts_per_rev: int
    zero: float = 0.0

    def counts(self, psi: float) -> int:
        if self.zero:
            psi = psi + self.zero
        c = math.floor((psi % TWO_PI) * self.counts_per_rev / TWO_PI)
        return c % self.counts_per_rev


@dataclass(frozen=True, slots=True)
class ForceCalibration:
    """How a force sensor as built differs from a perfect one (none by default).

    Reading = (1 + scale_error) · R(−misalignment) · F + bias + rate · t + walk(t):
    the sensor's axes are turned by ``misalignment`` (rad, CCW) against the robot's,
    its gain is off by ``scale_error``, its zero by ``bias`` (N) plus a linear drift
    ``rate`` (N/s) and a random walk of ``walk_sigma`` (N/√s, each axis).
    """

    bias: tuple[float, float] = (0.0, 0.0)
    scale_error: float = 0.0
    misalignment: float = 0.0
    rate: tuple[float, float] = (0.0, 0.0)
    walk_sigma: float = 0.0

    @property
    def perfect(self) -> bool:
        return self == ForceCalibration()


class ForceSensor:
    """2-axis force sensor at the joint, robot frame.

    Reading = the as-built transfer of the truth (:class:`ForceCalibration`) + bias
    + N(0, σ²) noise from a seeded generator, then clipped to ±range (flagging
    saturation) and quantised to the resolution. ``bias`` is the fault injector's
    (a step it sets and clears); the calibration's bias and drift are the sensor's own.
    The random walk draws from its own generator, so the noise stream is the same
    with and without it.
    """

    __slots__ = (
        "_buf",
        "_i",
        "_t_walk",
        "_walk",
        "_walk_rng",
        "bias",
        "cal",
        "range",
        "resolution",
        "rng",
        "sigma",
    )

    _BLOCK = 4096

    def __init__(
        self,
        range_N: float,
        resolution_N: float,
        noise_std_N: float,
        seed: int,
        calibration: ForceCalibration | None = None,
    ) -> None:
        self.range = range_N
        self.resolution = resolution_N
        self.sigma = noise_std_N
        self.rng = np.random.default_rng(seed)
        self.bias = (0.0, 0.0)
        self._buf = np.zeros(0)
        self._i = 0
        self.cal = calibration if calibration is not None else ForceCalibration()
        self._walk_rng = np.random.default_rng((seed, 0x5EED))
        self._walk = (0.0, 0.0)
        self._t_walk: float | None = None

    def drift(self, t: float) -> tuple[float, float]:
        """The calibration's zero at time ``t`` (s): bias + rate·t + the random walk (N).

        The walk advances by N(0, σ² Δt) per axis from the previous call's time; calls
        must come in non-decreasing ``t``.
        """
        cal = self.cal
        if cal.walk_sigma:
            last = self._t_walk
            if last is not None and t > last:
                std = cal.walk_sigma * math.sqrt(t - last)
                dx, dy = self._walk_rng.standard_normal(2) * std
                self._walk = (self._walk[0] + float(dx), self._walk[1] + float(dy))
            self._t_walk = t if last is None else max(t, last)
        return (
            cal.bias[0] + cal.rate[0] * t + self._walk[0],
            cal.bias[1] + cal.rate[1] * t + self._walk[1],
        )

    def _noise(self) -> tuple[float, float]:
        if self.sigma == 0.0:
            return 0.0, 0.0
        if self._i + 2 > self._buf.size:
            self._buf = self.rng.standard_normal(self._BLOCK) * self.sigma
            self._i = 0
        i = self._i
        self._i = i + 2
        return float(self._buf[i]), float(self._buf[i + 1])

    def read(self, fx: float, fy: float, t: float = 0.0) -> tuple[float, float, bool, bool]:
        """(F_x, F_y, saturated_x, saturated_y) for the true robot-frame force (N) at ``t`` (s)."""
        cal = self.cal
        if not cal.perfect:
            ca, sa = math.cos(cal.misalignment), math.sin(cal.misalignment)
            g = 1.0 + cal.scale_error
            bx, by = self.drift(t)
            fx, fy = g * (ca * fx + sa * fy) + bx, g * (-sa * fx + ca * fy) + by
        nx, ny = self._noise()
        x = fx + self.bias[0] + nx
        y = fy + self.bias[1] + ny
        r = self.range
        sx, sy = abs(x) > r, abs(y) > r
        x = max(-r, min(r, x))
        y = max(-r, min(r, y))
        q = self.resolution
        return round(x / q) * q, round(y / q) * q, sx, sy


class PoseSensor:
    """Absolute pose sensor of one robot (overhead camera, UWB, lidar localisation).

    Captures the true axle-centre pose every ``every_ticks`` control ticks and delivers it
    ``latency_ticks`` later — a capture at tick ``k − L`` goes out at tick ``k``, so frames
    leave on the ticks that are multiples of ``every_ticks`` and each carries its age. The
    world stands still before the run (the plant starts at rest), so a capture due before
    tick 0 is the pose of tick 0. Reading = truth + N(0, σ²) per axis from a seeded
    generator; a dropout (probability ``dropout``) yields no fix and no frame.

    Parameters
    ----------
    every_ticks : int
        Ticks between captures (≥ 1).
    latency_ticks : int
        Capture → transmit latency (ticks, ≥ 0).
    T_s : float
        Control period (s).
    sigma_xy, sigma_heading : float
        Noise standard deviations (m, rad).
    dropout : float
        Probability that a capture yields no fix.
    seed : int
        Seed of the noise and dropout generator.
    """

    __slots__ = ("T_s", "_hist", "dropout", "dropped", "every", "latency", "rng", "sent", "sigma")

    def __init__(
        self,
        every_ticks: int,
        latency_ticks: int,
        T_s: float,
        sigma_xy: float,
        sigma_heading: float,
        dropout: float,
        seed: int,
    ) -> None:
        if every_ticks < 1 or latency_ticks < 0:
            raise ValueError(
                f"pose sensor every_ticks = {every_ticks} (>= 1), "
                f"latency_ticks = {latency_ticks} (>= 0)"
            )
        self.every = every_ticks
        self.latency = latency_ticks
        self.T_s = T_s
        self.sigma = (sigma_xy, sigma_xy, sigma_heading)
        self.dropout = dropout
        self.rng = np.random.default_rng(seed)
        self._hist: deque[tuple[float, float, float]] = deque(maxlen=latency_ticks + 1)
        self.sent = 0
        self.dropped = 0

    @property
    def age_s(self) -> float:
        """Capture → transmit latency (s), what the frame's AgeMs carries."""
        return self.latency * self.T_s

    def sample(
        self, tick: int, pose: tuple[float, float, float]
    ) -> tuple[float, float, float] | None:
        """Record the true pose of ``tick``; the fix ``(x, y, θ)`` to send now, or ``None``.

        Call once per tick, in tick order.
        """
        self._hist.append(pose)
        if tick % self.every:
            return None
        # every capture draws the same numbers, so dropouts do not shift the noise stream
        u = float(self.rng.random())
        n = self.rng.standard_normal(3)
        if u < self.dropout:
            self.dropped += 1
            return None
        x, y, th = self._hist[0]  # the pose latency ticks ago (or of tick 0)
        sx, sy, sh = self.sigma
        self.sent += 1
        return x + sx * float(n[0]), y + sy * float(n[1]), th + sh * float(n[2])
