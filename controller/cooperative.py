"""The decentralized cooperative law of robot i (design §4, steps 1–8).

Robot i reads only its own sensors; the task (field, object model, its own
attachment point, shares) comes from configuration. Per tick::

    snapshot → odometry/estimation → φ̈ observer → PVFC on (M_v + ρ_i m) ẍ_o
             → orientation torque pair → internal force → rotational
             compensation → minor loop (virtual point mass M_v) → wheel torques

The wheel torques returned here are *unsaturated*; limits belong to the
firmware (``firmware_model``), which never sends a command it did not limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple, Protocol

from controller.estimation import Estimate, Odometry, SensorSnapshot, object_estimate, wrap
from controller.fields import PathField, heading_rate
from controller.observer import AccelerationObserver
from controller.pvfc import FlywheelPVFC
from controller.robot_model import RobotModel


class RotComp(StrEnum):
    """Rotational compensation mode (design §4 step 4)."""

    OBSERVER = "observer"  # the seeds: feed φ̈̂ forward through the observer
    ABSORB = "absorb"  # let the virtual end masses join the object's rotation


@dataclass(frozen=True, slots=True)
class ObjectModel:
    """What robot i knows of the object (configuration, not communication).

    Attributes
    ----------
    mass : float
        m (kg).
    inertia : float
        I_o about the centre of mass (kg·m²).
    sx, sy : float
        Robot i's attachment point s_i in the object frame (m).
    sum_s2 : float
        ``Σ_j |s_j|²`` over all attachment points (m²), for ``I_eff`` and the
        gain check; part of the task definition.
    """

    mass: float
    inertia: float
    sx: float
    sy: float
    sum_s2: float


@dataclass(frozen=True, slots=True)
class OrientationTask:
    """Orientation PD (design §4 step 6).

    ``mode = "radial"`` keeps the object's x-axis along ``x_o − c``
    (the seeds' task, ``c`` the field centre); ``"constant"`` holds ``phi``;
    ``"tangent"`` keeps it along the tangent of ``path`` at the object's
    closest point, in the direction of travel, plus ``phi`` (an offset).
    """

    K_p: float
    K_v: float
    mode: str = "radial"
    phi: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    path: PathField | None = None

    def __post_init__(self) -> None:
        if self.mode == "tangent" and self.path is None:
            raise ValueError("OrientationTask: mode 'tangent' needs the path")

    def target(self, x_o: float, y_o: float) -> float:
        """φ_d (rad) with the object centre at (x_o, y_o) (m): the task's definition,
        used by the law and by the analysis that judges it."""
        if self.mode == "radial":
            return math.atan2(y_o - self.cy, x_o - self.cx)
        if self.mode == "tangent":
            assert self.path is not None
            f = self.path.foot(x_o, y_o, False)
            return math.atan2(f.ty, f.tx) + self.phi
        return self.phi

    def target_rate(self, x_o: float, y_o: float, vx: float, vy: float) -> float:
        """φ̇_d (rad/s) when the object centre moves at (vx, vy) (m/s) from (x_o, y_o).

        ``radial``: the bearing rate ``(Δx v_y − Δy v_x)/|Δ|²`` (0 at the centre);
        ``tangent``: the rate at which the closest point's tangent turns,
        ``κ t̂ᵀv/(1 − κe)``; ``constant``: 0.
        """
        if self.mode == "radial":
            dx, dy = x_o - self.cx, y_o - self.cy
            rho2 = dx * dx + dy * dy
            return (dx * vy - dy * vx) / rho2 if rho2 > 1e-12 else 0.0
        if self.mode == "tangent":
            assert self.path is not None
            return heading_rate(self.path.foot(x_o, y_o, False), vx, vy)
        return 0.0


class Port(NamedTuple):
    """The translational law's output of one tick (design §4 step 5).

    ``(v_ax, v_ay)`` is the force on robot i's virtual plant (N); ``energy`` its
    energy ``k_i`` (J); the desired object velocity is ``beta · (Vx, Vy)`` (m/s).
    """

    v_ax: float
    v_ay: float
    energy: float
    beta: float
    Vx: float
    Vy: float


class PortGuard(Protocol):
    """Something the firmware puts around the PVFC port (``firmware_model.passivity``).

    Called once per tick after the law, with the estimate it used, the flywheel speed
    before the tick and the law's ``(v_ax, v_ay, q̇_F)``; returns what to use instead.
    """

    def step(
        self, est: Estimate, qF0: float, v_ax: float, v_ay: float, qF1: float
    ) -> tuple[float, float, float]: ...

    def reset(self) -> None: ...


@dataclass(frozen=True, slots=True)
class CooperativeParams:
    """Everything robot i's controller needs (SI units).

    Attributes
    ----------
    robot : RobotModel
        The controller's model of its own robot.
    obj : ObjectModel
        Object model and this robot's attachment point.
    field : PathField
        Desired velocity field of the object centre (``controller.fields``, ``controller.paths``).
    E_bar, M_F, gamma : float
        PVFC field energy (J), flywheel inertia, gain γ.
    qF_dot0 : float
        Initial flywheel speed (sets the energy, hence β).
    M_v : float
        Virtual point mass of the joint (kg).
    rho, sigma : float
        Load share ρ_i and torque share σ_i.
    rot_comp : RotComp
        ``observer`` or ``absorb``.
    K_ob : float
        φ̈ observer gain (1/s).
    T_s : float
        Control period (s).
    orientation : OrientationTask
        Orientation task and gains.
    F_d, k_f : float
        Desired internal force (N) and its feedback gain (−).
    """

    robot: RobotModel
    obj: ObjectModel
    field: PathField
    E_bar: float
    M_F: float
    gamma: float
    qF_dot0: float
    M_v: float
    rho: float
    sigma: float
    rot_comp: RotComp
    K_ob: float
    T_s: float
    orientation: OrientationTask
    F_d: float = 0.0
    k_f: float = 0.0

    @property
    def plant_mass(self) -> float:
        """``M_v + ρ_i m``: the virtual plant robot i runs PVFC on (kg)."""
        return self.M_v + self.rho * self.obj.mass

    @property
    def rot_inertia(self) -> float:
        """``I_o`` (observer) or ``I_eff = I_o + M_v Σ|s_j|²`` (absorb) (kg·m²)."""
        if self.rot_comp is RotComp.ABSORB:
            return self.obj.inertia + self.M_v * self.obj.sum_s2
        return self.obj.inertia


class StepResult(NamedTuple):
    """Output of one control tick (SI units).

    ``tau_right``/``tau_left`` are unsaturated wheel torques (N·m).
    """

    tau_right: float
    tau_left: float
    est: Estimate
    v_ax: float
    v_ay: float
    qF_dot: float
    energy: float
    phi_d: float
    phi_ddot_hat: float


class RobotController:
    """Decentralized PVFC controller of one robot.

    Parameters
    ----------
    params : CooperativeParams
        Controller parameters.
    x0, y0, theta0 : float
        Initial pose of the robot's axle centre (m, m, rad): the odometry
        origin, known from the task set-up.
    guard : PortGuard, optional
        The firmware's passivity guard around the PVFC port (None: the law as sampled).
    """

    def __init__(
        self,
        params: CooperativeParams,
        x0: float,
        y0: float,
        theta0: float,
        guard: PortGuard | None = None,
    ) -> None:
        self.params = params
        self.guard = guard
        self.pvfc = FlywheelPVFC(
            M=params.plant_mass, M_F=params.M_F, E_bar=params.E_bar, gamma=params.gamma
        )
        self._pose0 = (x0, y0, theta0)
        self.odometry = Odometry(params.robot, x0, y0, theta0)
        self.observer = AccelerationObserver(params.K_ob, params.T_s)
        self.qF_dot = params.qF_dot0
        self._first = True
        s = params.obj
        self._r2 = s.sx * s.sx + s.sy * s.sy
        if not self._r2 > 0.0:
            raise ValueError(
                "attachment point s_i = (0, 0) m: the orientation pair needs |s_i| > 0"
            )

    def reset(self) -> None:
        """Back to the initial state (a firmware restart)."""
        x0, y0, th0 = self._pose0
        self.odometry = Odometry(self.params.robot, x0, y0, th0)
        self.observer = AccelerationObserver(self.params.K_ob, self.params.T_s)
        self.qF_dot = self.params.qF_dot0
        self._first = True
        if self.guard is not None:
            self.guard.reset()

    def energy(self, xdot: float, ydot: float) -> float:
        """Augmented kinetic energy ``k_i`` at object velocity (ẋ, ẏ) (J)."""
        return self.pvfc.energy(xdot, ydot, self.qF_dot)

    def energy_at(self, xdot: float, ydot: float, qF_dot: float) -> float:
        """``k_i`` at object velocity (ẋ, ẏ) (m/s) and flywheel speed ``qF_dot`` (J)."""
        return self.pvfc.energy(xdot, ydot, qF_dot)

    def estimate(self, snap: SensorSnapshot) -> Estimate:
        """Update odometry with ``snap`` and return the object estimate (step 1)."""
        self.odometry.update(snap.odo_t, snap.wheel_right, snap.wheel_left, snap.joint_angle)
        o = self.params.obj
        return object_estimate(self.odometry, snap.t, o.sx, o.sy, snap.force_x, snap.force_y)

    def _translation(self, t: float, est: Estimate) -> Port:
        """Step 5: PVFC on robot i's share of the object, with its own flywheel.

        ``t`` (s) is unused here (PVFC has no clock); the tracking baseline's reference
        is indexed by it.
        """
        p = self.params
        xd, yd = est.xdot_o, est.ydot_o
        qF0 = self.qF_dot
        Vx, Vy, Vdx, Vdy = p.field.derivative_along(est.x_o, est.y_o, xd, yd)
        vax, vay, tauF = self.pvfc.torque(xd, yd, self.qF_dot, Vx, Vy, Vdx, Vdy)
        k = self.pvfc.energy(xd, yd, self.qF_dot)
        self.qF_dot += tauF * p.T_s / p.M_F
        if self.guard is not None:  # the firmware's passivity guard around the port
            vax, vay, self.qF_dot = self.guard.step(est, qF0, vax, vay, self.qF_dot)
        return Port(vax, vay, k, math.sqrt(max(k, 0.0) / p.E_bar), Vx, Vy)

    def step(self, snap: SensorSnapshot) -> StepResult:
        """One control tick: sensors in, unsaturated wheel torques out."""
        p = self.params
        m = p.robot
        est = self.estimate(snap)

        # step 2: φ̈ observer (its state runs in both modes, so a mode switch is bumpless)
        if self._first:
            self.observer.reset(est.phi_dot)
            self._first = False
        phi_dd = self.observer.update(est.phi_dot)

        # step 5: the translational law on robot i's share of the object
        vax, vay, k, beta, Vx, Vy = self._translation(snap.t, est)

        # step 6: orientation as an internal torque pair
        o = p.orientation
        phi_d = o.target(est.x_o, est.y_o)
        if o.mode == "radial":
            dx, dy = est.x_o - o.cx, est.y_o - o.cy
            rho2 = dx * dx + dy * dy
            # φ̇_d along the desired motion β V (seeds eq. 69); φ̈_d = 0 (exact on the contour)
            phi_d_dot = beta * (dx * Vy - dy * Vx) / rho2 if rho2 > 1e-12 else 0.0
        elif o.mode == "tangent":  # the tangent's turn rate along β V; φ̈_d = 0
            phi_d_dot = o.target_rate(est.x_o, est.y_o, beta * Vx, beta * Vy)
        else:
            phi_d_dot = 0.0
        a_phi = o.K_v * (phi_d_dot - est.phi_dot) + o.K_p * wrap(phi_d - est.phi)
        cphi, sphi = math.cos(est.phi), math.sin(est.phi)
        rx = cphi * p.obj.sx - sphi * p.obj.sy
        ry = sphi * p.obj.sx + cphi * p.obj.sy
        g_phi = p.sigma * p.rot_inertia * a_phi / self._r2
        vphx, vphy = -g_phi * ry, g_phi * rx  # (σ I a_φ / |r|²) S r

        # step 7: internal force along r̂ (beyond the share that accelerates the object)
        inv_r = 1.0 / math.sqrt(self._r2)
        ux, uy = rx * inv_r, ry * inv_r
        lx, ly = est.lambda_x, est.lambda_y
        if p.k_f:
            acc_share = p.rho * p.obj.mass / p.plant_mass
            F_int = ux * (lx - acc_share * vax) + uy * (ly - acc_share * vay)
        else:
            F_int = p.F_d
        f_I = p.F_d + p.k_f * (p.F_d - F_int)

        # step 8 → 4: v_i' then rotational compensation
        vx = vax + vphx + f_I * ux
        vy = vay + vphy + f_I * uy
        w2 = est.phi_dot * est.phi_dot
        if p.rot_comp is RotComp.OBSERVER:
            vx += p.M_v * (-phi_dd * ry - w2 * rx)
            vy += p.M_v * (phi_dd * rx - w2 * ry)
        else:
            vx -= p.M_v * w2 * rx
            vy -= p.M_v * w2 * ry

        # step 3: minor loop — the joint becomes a point mass M_v pushed by v − λ
        h = m.joint_offset
        c, s = math.cos(est.theta), math.sin(est.theta)
        v, w = est.v, est.omega
        qx = (vx - lx) / p.M_v - (w * v * -s - h * w * w * c)  # p̈ − J̇ζ, J̇ζ = ωv n − hω² f
        qy = (vy - ly) / p.M_v - (w * v * c - h * w * w * s)
        vdot = c * qx + s * qy  # ζ̇_des = J⁻¹(p̈ − J̇ζ)
        wdot = (-s * qx + c * qy) / h
        m11, m22 = m.H
        f1, f2 = m.bias_force(v, w)
        F = m11 * vdot + f1 + (c * lx + s * ly)  # + Jᵀλ
        T = m22 * wdot + f2 + h * (-s * lx + c * ly)
        tau_r, tau_l = m.wheel_torques(F, T)
        if m.viscous_friction or m.coulomb_friction:
            w_r, w_l = m.wheel_speeds(v, w)
            tau_r += m.friction_torque(w_r)
            tau_l += m.friction_torque(w_l)
        return StepResult(
            tau_right=tau_r,
            tau_left=tau_l,
            est=est,
            v_ax=vax,
            v_ay=vay,
            qF_dot=self.qF_dot,
            energy=k,
            phi_d=phi_d,
            phi_ddot_hat=phi_dd,
        )
