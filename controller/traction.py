"""Traction-aware wheel-torque limits (issue 10 §5, ``slippery``).

A wheel can pass to the floor at most ``μ N`` of force. A command beyond ``μ N r`` (plus
what the wheel's own bearing friction eats) does not push the robot harder: it spins the
wheel up on its small inertia (rim accelerations of ~100 m/s² for the seeds' lab robot),
the encoders then count spin instead of travel, and a force-fed minor loop chases its own
wheel spin. Real drive firmware caps the torque each wheel may apply at what the floor is
believed to transmit (traction control); this module computes that cap from the firmware's
own model — never from the plant's truth.

With ``|τ − τ_fric(Ω)| ≤ η μ̂ N̂ r`` and ``η μ̂ N̂ ≤ μ N`` a wheel's own torque cannot
accelerate its slip: the floor's friction, which opposes the slip and reaches ``μ N`` as
the wheel slides, is larger than the drive torque once ``|s|`` exceeds the creep of
``η μ̂ N̂``, so a slipping wheel re-grips. A wheel dragged by the ground (a push the team
cannot hold) still slides; that is the floor's business, not the drive's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.robot_model import RobotModel


def wheel_normal_load(
    model: RobotModel,
    object_share_kg: float,
    castor_x: float,
    gravity: float,
) -> float:
    """Static normal load (N) on each drive wheel of a robot, as its firmware models it.

    The robot stands on its two wheels (at the axle) and a castor ``castor_x`` (m) ahead
    (> 0) or behind (< 0); it carries its own weight at ``a`` (``model.com_offset``) and
    ``object_share_kg`` of the object at the joint ``h``. The moment balance about the axle
    gives the castor's share; the wheels carry the rest, half each.

    Raises
    ------
    ValueError
        When the load centre is not between the axle and the castor (the robot would tip).
    """
    m = model.mass
    total = m + object_share_kg
    x_load = (m * model.com_offset + object_share_kg * model.joint_offset) / total
    ratio = 0.0 if x_load == 0.0 else (x_load / castor_x if castor_x != 0.0 else math.inf)
    if not 0.0 <= ratio < 1.0:
        raise ValueError(
            f"castor at {castor_x} m and load centre at {x_load:.4g} m: the robot would tip"
        )
    w = total * gravity
    return 0.5 * w * (1.0 - ratio)


@dataclass(frozen=True, slots=True)
class TractionLimit:
    """The torque band each wheel may apply: ``τ_fric(Ω) ± torque`` (N·m).

    Attributes
    ----------
    torque : float
        ``η μ̂ N̂ r``: the largest torque beyond the wheel's friction the floor is believed
        to take (N·m).
    """

    torque: float

    def __post_init__(self) -> None:
        if not self.torque > 0.0:
            raise ValueError(f"TractionLimit.torque = {self.torque} N·m must be > 0")

    @classmethod
    def from_floor(
        cls,
        model: RobotModel,
        object_share_kg: float,
        castor_x: float,
        friction_coefficient: float,
        margin: float,
        gravity: float,
    ) -> TractionLimit:
        """``η μ̂ N̂ r`` from the firmware's model of its robot and the floor it believes."""
        n = wheel_normal_load(model, object_share_kg, castor_x, gravity)
        return cls(margin * friction_coefficient * n * model.wheel_radius)

    def clamp(self, tau: float, friction: float) -> tuple[float, bool]:
        """``tau`` (N·m) within ``friction ± torque``; and whether it had to be clamped."""
        lo, hi = friction - self.torque, friction + self.torque
        if tau > hi:
            return hi, True
        if tau < lo:
            return lo, True
        return tau, False
