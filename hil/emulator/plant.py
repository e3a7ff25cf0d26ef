"""Physics of N differential-drive robots carrying one rigid planar object.

Minimal coordinates (design §3): generalized speeds ``u = (ẋ_o, ẏ_o, φ̇)``;
configuration ``(x_o, y_o, φ, θ_1..θ_N)`` plus wheel and castor angles as
outputs. Every robot's joint stays on its attachment point by construction,
so no constraint drift is possible::

    (M_o + Σ A_iᵀ H_i A_i) u̇ = Σ A_iᵀ (B_i τ_i − f_i − H_i Ȧ_i u) + Q_e

with ``A_i = J_i⁻¹ Γ_i``, ``Γ_i = [I₂ | S r_i]``. The joint force follows from
robot i's own equation, ``λ_i = J_i⁻ᵀ (B_i τ_i − f_i − H_i ζ̇_i)``.

On a floor of finite friction :class:`SlipPlant` replaces the rolling constraints
by tyre forces: the heading rates and the wheels' spin speeds become free, the joints
stay exact. Its contact is stiff below the slip speed v_s, so it sub-divides its RK4
step until h·λ ≤ 1 for a proven bound λ on the contact's rates (its docstring gives the
bound and the step counts at the shipped rates); the rolling plant needs no more than
the scenario's ``plant_substeps``.

This module is the emulator's ground truth. It shares no code with
``controller/`` on purpose: a modelling mistake in one must not be mirrored
by the other. Scalar Python on small tuples is used because N ≤ 8 and numpy's
per-call overhead dominates at this size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from math import cos, sin, tanh
from typing import NamedTuple


@dataclass(frozen=True, slots=True)
class RobotBody:
    """True physical parameters of one robot (SI units).

    ``com_offset`` a and ``joint_offset`` h are measured forward from the
    axle centre; the castor swivel sits at ``castor_x`` (negative: behind the
    axle) with trail ``castor_trail`` (> 0). ``wheel_radius`` is the right
    wheel's radius and ``wheel_radius_left`` the left one's (``None``: the same).
    ``wheel_inertia`` J_w (kg·m²) is each wheel's spin inertia about its axle,
    the gearbox-reflected motor rotor included; ``mass`` and ``inertia`` already
    hold the wheels' translation and yaw. ``friction`` acts between wheel and
    chassis (bearings, gearbox), as a function of the wheel's spin speed.
    """

    mass: float
    inertia: float
    com_offset: float
    joint_offset: float
    wheel_radius: float
    half_track: float
    viscous_friction: float = 0.0
    coulomb_friction: float = 0.0
    coulomb_smoothing: float = 0.05
    castor_x: float = -0.1
    castor_trail: float = 0.02
    wheel_radius_left: float | None = None
    wheel_inertia: float = 0.0

    @property
    def radii(self) -> tuple[float, float]:
        """True (right, left) wheel radii (m); ``wheel_radius`` is the right wheel's."""
        left = self.wheel_radius if self.wheel_radius_left is None else self.wheel_radius_left
        return self.wheel_radius, left


@dataclass(frozen=True, slots=True)
class ObjectBody:
    """The carried object: mass (kg), inertia about its centre (kg·m²)."""

    mass: float
    inertia: float


@dataclass(frozen=True, slots=True)
class Floor:
    """The ground under the wheels (SI units).

    ``mu`` is the Coulomb friction coefficient of tyre on floor. ``slip_speed``
    v_s (m/s) regularises Coulomb's law: the friction force on a wheel slipping
    at speed |s| is μN·|s|/√(|s|² + v_s²), i.e. a viscous slip damper of
    μN/v_s (N·s/m) below v_s, 71 % of μN at v_s and μN when sliding fast.
    """

    mu: float
    slip_speed: float = 0.01
    gravity: float = 9.81


@dataclass(frozen=True, slots=True)
class Joint:
    """Per-robot quantities at one instant (world frame unless stated).

    ``slip_r``, ``slip_l`` (m/s) are the wheels' longitudinal slip speeds, rim
    speed r·Ω minus the ground speed of the wheel's hub (> 0 when a driven wheel
    spins faster than the robot moves), and ``slip_lat`` the axle's lateral slip
    speed (to the robot's left); exactly 0 on the rolling plant.
    """

    v: float
    omega: float
    lam_x: float
    lam_y: float
    slip_r: float = 0.0
    slip_l: float = 0.0
    slip_lat: float = 0.0

    @property
    def slip_speed(self) -> float:
        """The larger of the two wheels' slip speeds |s| (m/s)."""
        lat2 = self.slip_lat * self.slip_lat
        return math.sqrt(max(self.slip_r * self.slip_r, self.slip_l * self.slip_l) + lat2)


def _rolling_wheel_inertia(r: RobotBody) -> tuple[float, float, float]:
    """½ J_w (ω_R² + ω_L²) as ½ ζᵀ H_w ζ with ω_R = (v + bω)/r_R, ω_L = (v − bω)/r_L."""
    rr, rl = r.radii
    j, b = r.wheel_inertia, r.half_track
    pr, pl = j / (rr * rr), j / (rl * rl)
    return pr + pl, b * (pr - pl), b * b * (pr + pl)


class _RobotConstants(NamedTuple):
    """One robot's constants in the hot path (unpacked positionally there, named elsewhere)."""

    mass: float  # m_r (kg)
    m22: float  # I_r + m_r a², yaw inertia about the axle centre (kg·m²)
    ma: float  # m_r a (kg·m)
    h: float  # joint offset (m)
    rw: float  # wheel radius (m)
    b: float  # half-track (m)
    cv: float  # viscous wheel friction (N·m·s/rad)
    cc: float  # Coulomb wheel friction (N·m)
    eps: float  # Coulomb smoothing speed (rad/s)
    castor_x: float  # castor swivel position (m)
    trail: float  # castor trail (m)
    sx: float  # attachment point, object frame (m)
    sy: float
    rr: float  # right wheel radius (m)
    rl: float  # left wheel radius (m)
    jw: float  # wheel spin inertia J_w (kg·m²)
    hw11: float  # wheels' spin inertia reflected to ζ = (v, ω) when rolling (kg, kg·m, kg·m²)
    hw12: float
    hw22: float


#: Per robot (cos θ, sin θ, r_x, r_y, v, ω): heading, attachment vector (world), speeds.
_Kinematics = tuple[float, float, float, float, float, float]


class _Evaluation(NamedTuple):
    """One evaluation of the equations of motion and what it was evaluated at."""

    y: Sequence[float]
    tau: Sequence[tuple[float, float]]
    tau_values: tuple[tuple[float, float], ...]
    Qe: tuple[float, float, float]
    dy: list[float]

    def matches(
        self, y: Sequence[float], tau: Sequence[tuple[float, float]], Qe: tuple[float, float, float]
    ) -> bool:
        """Same state object, same torque list (unchanged) and same external force."""
        return self.y is y and self.tau is tau and self.Qe == Qe and self.tau_values == tuple(tau)


class CooperativePlant:
    """N robots rigidly holding one object at free joints.

    State vector ``y`` (list of floats)::

        [x_o, y_o, φ, ẋ_o, ẏ_o, φ̇,  θ_1..θ_N,  ϑR_1..ϑR_N,  ϑL_1..ϑL_N,  βc_1..βc_N,
         W_wheel, W_fric, W_ext]

    ϑR/ϑL are wheel angles (rad), βc castor swivel angles (rad, relative to
    the heading); the last three integrate the work of wheel torques, of
    friction and of the external force (J), so the energy balance can be
    checked to integrator accuracy.

    Parameters
    ----------
    obj : ObjectBody
        The object.
    robots : sequence of RobotBody
        One per robot, N ≥ 1.
    attachments : sequence of (float, float)
        s_i in the object frame (m), one per robot.
    pose : (float, float, float)
        Initial object pose (x_o, y_o, φ) (m, m, rad).
    headings : sequence of float
        Initial robot headings θ_i (rad).
    castors : sequence of float, optional
        Initial castor angles (rad), default 0.
    """

    def __init__(
        self,
        obj: ObjectBody,
        robots: Sequence[RobotBody],
        attachments: Sequence[tuple[float, float]],
        pose: tuple[float, float, float],
        headings: Sequence[float],
        castors: Sequence[float] | None = None,
    ) -> None:
        n = len(robots)
        if n < 1:
            raise ValueError("the plant needs at least one robot")
        if len(attachments) != n or len(headings) != n:
            raise ValueError(
                f"{n} robots need {n} attachment points and headings, "
                f"got {len(attachments)} and {len(headings)}"
            )
        self.obj = obj
        self.robots = tuple(robots)
        self.n = n
        self.attachments = tuple((float(a), float(b)) for a, b in attachments)
        castors = list(castors) if castors is not None else [0.0] * n
        #: the state vector; a tuple, so that the first-stage cache below can trust identity
        #: (assign a new one to change the state, e.g. ``plant.y = (*plant.y[:3], ...)``)
        self.y: tuple[float, ...] = tuple(
            [float(pose[0]), float(pose[1]), float(pose[2]), 0.0, 0.0, 0.0]
            + [float(t) for t in headings]
            + [0.0] * (2 * n)
            + [float(c) for c in castors]
            + [0.0, 0.0, 0.0]
        )
        self.t = 0.0
        #: the last joints() evaluation, reused as the next step's first RK4 stage
        self._k1: _Evaluation | None = None
        self._substeps_used: int | None = None
        # per-robot constants used in the hot path
        self._k = [
            _RobotConstants(
                r.mass,
                r.inertia + r.mass * r.com_offset**2,
                r.mass * r.com_offset,
                r.joint_offset,
                r.wheel_radius,
                r.half_track,
                r.viscous_friction,
                r.coulomb_friction,
                r.coulomb_smoothing,
                r.castor_x,
                r.castor_trail,
                sx,
                sy,
                *r.radii,
                r.wheel_inertia,
                *_rolling_wheel_inertia(r),
            )
            for r, (sx, sy) in zip(self.robots, self.attachments, strict=True)
        ]

    # ------------------------------------------------------------------ core
    def _dynamics(
        self,
        y: Sequence[float],
        tau: Sequence[tuple[float, float]],
        Qe: tuple[float, float, float],
        want_forces: bool = False,
    ) -> tuple[list[float], list[Joint]]:
        # Hot path (9 calls per control tick): the mass matrix and right-hand side live in
        # locals and the 3×3 solve (Cramer) is inlined; every floating-point operation is
        # the one of the list-based formulation it replaced, in the same order, so results
        # are bit-identical to it.
        n = self.n
        ux, uy, uw = y[3], y[4], y[5]
        m = self.obj.mass
        m00, m01, m02, m11, m12, m22 = m, 0.0, 0.0, m, 0.0, self.obj.inertia
        r0, r1, r2 = Qe
        dth = []
        dwr = []
        dwl = []
        dbc = []
        p_wheel = 0.0
        p_fric = 0.0
        per: list[tuple[float, ...]] = []
        w2 = uw * uw
        nc = 6 + 3 * n
        for i, (c, s, rx, ry, v, w) in enumerate(self._kinematics(y)):
            (
                mr,
                m22_i,
                ma,
                h,
                rw,
                b,
                cv,
                cc,
                eps,
                xc,
                trail,
                _sx,
                _sy,
                rr,
                rl,
                jw,
                hw11,
                hw12,
                hw22,
            ) = self._k[i]
            # rows of A_i = J⁻¹ Γ_i
            a0, a1, a2 = c, s, -c * ry + s * rx
            b0, b1, b2 = -s / h, c / h, (s * ry + c * rx) / h
            # Ȧ_i u = −J⁻¹J̇ζ − φ̇² J⁻¹ r
            adv = h * w * w - w2 * (c * rx + s * ry)
            adw = -w * v / h - w2 * (-s * rx + c * ry) / h
            wr = (v + b * w) / rr
            wl = (v - b * w) / rl
            tr, tl = tau[i]
            fr = cv * wr
            fl = cv * wl
            if cc:
                fr += cc * tanh(wr / eps)
                fl += cc * tanh(wl / eps)
            # generalized force on ζ: B(τ − τ_fric) − f_cor
            if rr == rl:
                g1 = (tr + tl - fr - fl) / rw + ma * w * w
                g2 = b * (tr - tl - fr + fl) / rw - ma * v * w
            else:  # as built: B = [[1/r_R, 1/r_L], [b/r_R, −b/r_L]]
                nr = (tr - fr) / rr
                nl = (tl - fl) / rl
                g1 = nr + nl + ma * w * w
                g2 = b * (nr - nl) - ma * v * w
            if jw:
                # H + H_w: the wheels' spin inertia seen by ζ (constant, so no new Coriolis term)
                h11 = mr + hw11
                h22 = m22_i + hw22
                q1 = g1 - h11 * adv - hw12 * adw
                q2 = g2 - hw12 * adv - h22 * adw
                r0 += a0 * q1 + b0 * q2
                r1 += a1 * q1 + b1 * q2
                r2 += a2 * q1 + b2 * q2
                m00 += h11 * a0 * a0 + 2.0 * hw12 * a0 * b0 + h22 * b0 * b0
                m01 += h11 * a0 * a1 + hw12 * (a0 * b1 + b0 * a1) + h22 * b0 * b1
                m02 += h11 * a0 * a2 + hw12 * (a0 * b2 + b0 * a2) + h22 * b0 * b2
                m11 += h11 * a1 * a1 + 2.0 * hw12 * a1 * b1 + h22 * b1 * b1
                m12 += h11 * a1 * a2 + hw12 * (a1 * b2 + b1 * a2) + h22 * b1 * b2
                m22 += h11 * a2 * a2 + 2.0 * hw12 * a2 * b2 + h22 * b2 * b2
            else:
                q1 = g1 - mr * adv
                q2 = g2 - m22_i * adw
                r0 += a0 * q1 + b0 * q2
                r1 += a1 * q1 + b1 * q2
                r2 += a2 * q1 + b2 * q2
                m00 += mr * a0 * a0 + m22_i * b0 * b0
                m01 += mr * a0 * a1 + m22_i * b0 * b1
                m02 += mr * a0 * a2 + m22_i * b0 * b2
                m11 += mr * a1 * a1 + m22_i * b1 * b1
                m12 += mr * a1 * a2 + m22_i * b1 * b2
                m22 += mr * a2 * a2 + m22_i * b2 * b2
            dth.append(w)
            dwr.append(wr)
            dwl.append(wl)
            bc = y[nc + i]
            dbc.append((-v * sin(bc) + w * xc * cos(bc)) / trail - w)
            p_wheel += wr * tr + wl * tl
            p_fric += wr * fr + wl * fl
            if want_forces:
                h11, h12, h22 = (mr + hw11, hw12, m22_i + hw22) if jw else (mr, 0.0, m22_i)
                per.append((c, s, h, v, w, a0, a1, a2, b0, b1, b2, adv, adw, g1, g2, h11, h12, h22))
        # Cramer on the symmetric positive definite [[m00 m01 m02] [m01 m11 m12] [m02 m12 m22]]
        co0 = m11 * m22 - m12 * m12
        co1 = m12 * m02 - m01 * m22
        co2 = m01 * m12 - m11 * m02
        inv = 1.0 / (m00 * co0 + m01 * co1 + m02 * co2)
        du0 = (co0 * r0 + (m02 * m12 - m01 * m22) * r1 + (m01 * m12 - m02 * m11) * r2) * inv
        du1 = (co1 * r0 + (m00 * m22 - m02 * m02) * r1 + (m02 * m01 - m00 * m12) * r2) * inv
        du2 = (co2 * r0 + (m01 * m02 - m00 * m12) * r1 + (m00 * m11 - m01 * m01) * r2) * inv
        p_ext = Qe[0] * ux + Qe[1] * uy + Qe[2] * uw
        dy = [ux, uy, uw, du0, du1, du2, *dth, *dwr, *dwl, *dbc, p_wheel, p_fric, p_ext]
        joints: list[Joint] = []
        if want_forces:
            for c, s, h, v, w, a0, a1, a2, b0, b1, b2, adv, adw, g1, g2, h11, h12, h22 in per:
                vd = a0 * du0 + a1 * du1 + a2 * du2 + adv
                wd = b0 * du0 + b1 * du1 + b2 * du2 + adw
                if h12:
                    q1 = g1 - h11 * vd - h12 * wd
                    q2 = g2 - h12 * vd - h22 * wd
                else:
                    q1 = g1 - h11 * vd
                    q2 = g2 - h22 * wd
                joints.append(Joint(v, w, c * q1 - s * q2 / h, s * q1 + c * q2 / h))
            # the first RK4 stage of the next step evaluates exactly this (same state,
            # torques and external force): keep it
            self._k1 = _Evaluation(y, tau, tuple(tau), Qe, dy)
        return dy, joints

    # ------------------------------------------------------------- stepping
    def step(
        self,
        dt: float,
        tau: Sequence[tuple[float, float]],
        Qe: tuple[float, float, float] = (0.0, 0.0, 0.0),
        substeps: int = 1,
    ) -> None:
        """Advance by ``dt`` (s) with wheel torques held constant (ZOH).

        Fixed-step classical RK4 with ``substeps`` steps of ``dt/substeps``.
        ``tau[i] = (τ_R, τ_L)`` (N·m), ``Qe = (F_x, F_y, M_z)`` on the object
        at its centre (N, N, N·m).
        """
        self._substeps_used = substeps
        h = dt / substeps
        hh = 0.5 * h  # (0.5 * h) * b, as the plain form evaluates 0.5 * h * b
        h6 = h / 6.0
        f = self._dynamics
        y: Sequence[float] = self.y
        cached = self._k1
        self._k1 = None
        for step in range(substeps):
            if step == 0 and cached is not None and cached.matches(y, tau, Qe):
                k1 = cached.dy  # joints() already evaluated this stage
            else:
                k1 = f(y, tau, Qe)[0]
            k2 = f([a + hh * b for a, b in zip(y, k1, strict=False)], tau, Qe)[0]
            k3 = f([a + hh * b for a, b in zip(y, k2, strict=False)], tau, Qe)[0]
            k4 = f([a + h * b for a, b in zip(y, k3, strict=False)], tau, Qe)[0]
            y = [
                a + h6 * (p + 2.0 * q + 2.0 * r + s)
                for a, p, q, r, s in zip(y, k1, k2, k3, k4, strict=False)
            ]
        self.y = tuple(y)
        self.t += dt

    def joints(
        self,
        tau: Sequence[tuple[float, float]],
        Qe: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> list[Joint]:
        """Robot speeds and joint forces λ_i (world, on the object) under ``tau`` now."""
        return self._dynamics(self.y, tau, Qe, want_forces=True)[1]

    def accelerations(
        self,
        tau: Sequence[tuple[float, float]],
        Qe: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> tuple[float, float, float]:
        """``u̇`` under ``tau`` now."""
        dy = self._dynamics(self.y, tau, Qe)[0]
        return dy[3], dy[4], dy[5]

    # ------------------------------------------------------------ read-outs
    @property
    def pose(self) -> tuple[float, float, float]:
        """Object pose (x_o, y_o, φ)."""
        return self.y[0], self.y[1], self.y[2]

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Object generalized speeds (ẋ_o, ẏ_o, φ̇)."""
        return self.y[3], self.y[4], self.y[5]

    def heading(self, i: int) -> float:
        """θ_i (rad)."""
        return self.y[6 + i]

    def wheel_angles(self, i: int) -> tuple[float, float]:
        """(ϑ_R, ϑ_L) of robot i (rad, accumulated)."""
        n = self.n
        return self.y[6 + n + i], self.y[6 + 2 * n + i]

    def castor(self, i: int) -> float:
        """Castor swivel angle of robot i relative to its heading (rad)."""
        return self.y[6 + 3 * self.n + i]

    def joint_point(self, i: int) -> tuple[float, float]:
        """p_i = x_o + R(φ) s_i (m)."""
        x, y, phi = self.pose
        sx, sy = self.attachments[i]
        c, s = math.cos(phi), math.sin(phi)
        return x + c * sx - s * sy, y + s * sx + c * sy

    def robot_pose(self, i: int) -> tuple[float, float, float]:
        """Axle centre and heading (x_i, y_i, θ_i): P_i = p_i − h f(θ_i)."""
        px, py = self.joint_point(i)
        th = self.heading(i)
        h = self.robots[i].joint_offset
        return px - h * math.cos(th), py - h * math.sin(th), th

    def joint_angle(self, i: int) -> float:
        """ψ_i = φ − θ_i (rad, unwrapped difference)."""
        return self.y[2] - self.heading(i)

    def kinetic_energy(self) -> float:
        """Physical kinetic energy ``½ uᵀ (M_o + Σ AᵀHA) u`` (J)."""
        u = self.velocity
        m = self.obj.mass
        e = 0.5 * (m * (u[0] ** 2 + u[1] ** 2) + self.obj.inertia * u[2] ** 2)
        for k, (*_, v, w) in zip(self._k, self._kinematics(self.y), strict=True):
            e += 0.5 * (k.mass * v * v + k.m22 * w * w)
            if k.jw:
                e += 0.5 * (k.hw11 * v * v + 2.0 * k.hw12 * v * w + k.hw22 * w * w)
        return e

    def _kinematics(
        self, y: Sequence[float]
    ) -> list[tuple[float, float, float, float, float, float]]:
        """Per robot ``(cos θ, sin θ, r_x, r_y, v, ω)`` at state ``y``: the one place the
        robots' speeds follow from the object's (ζ_i = A_i u, no forces)."""
        ux, uy, uw = y[3], y[4], y[5]
        cphi, sphi = cos(y[2]), sin(y[2])
        out = []
        for i, k in enumerate(self._k):
            sx, sy, h = k.sx, k.sy, k.h
            th = y[6 + i]
            c, s = cos(th), sin(th)
            rx = cphi * sx - sphi * sy
            ry = sphi * sx + cphi * sy
            pdx = ux - uw * ry
            pdy = uy + uw * rx
            out.append((c, s, rx, ry, c * pdx + s * pdy, (-s * pdx + c * pdy) / h))
        return out

    @property
    def work(self) -> tuple[float, float, float]:
        """Integrated work (J): wheel torques, friction (dissipated), external force."""
        return self.y[-3], self.y[-2], self.y[-1]

    @property
    def slip_loss(self) -> float:
        """Energy dissipated by the tyres slipping on the floor (J): none when rolling."""
        return 0.0

    @property
    def substeps_used(self) -> int | None:
        """RK4 steps per ``step`` call of the last step (None before the first)."""
        return self._substeps_used


# ------------------------------------------------------------------ slip
#: RK4's stability interval on the negative real axis ends at h·λ = 2.785; the slip plant
#: sub-divides a step until h·λ_max ≤ this (λ_max: the bound of ``SlipPlant.rate_bound``).
#: At 1.0 the stiff slip mode is resolved, not merely kept stable: its decay per RK4 step
#: is 0.375 against e⁻¹ = 0.368. Measured on the seeds' robots over 0.5 s: the energy
#: balance closes to 6e-10 (sliding, μ = 0.2) and 7e-8 (rolling, μ = 0.8) of the work
#: exchanged, falling as h⁴ (0.5: 1e-10 and 5e-9, at about twice the cost).
H_LAMBDA_MAX = 1.0


def normal_loads(
    body: RobotBody, object_mass: float, n_robots: int, gravity: float
) -> tuple[float, float]:
    """Static normal loads (N) on each drive wheel and on the castor of one robot.

    The robot stands on three points: the drive wheels at (0, ±b) and the castor at
    (castor_x, 0) in its frame. It carries its own weight at (a, 0) and an equal share
    m_o g / N of the object's weight at the joint (h, 0) — the object's centre of mass
    is the attachment points' centroid (config validation), so equal shares balance its
    moments (for N = 2 and non-collinear N = 3 the only solution; for N ≥ 4 the
    minimum-norm one). The moment balance about the axle gives the castor's load.
    Every centre of mass and the joint are taken at floor height: no load transfer
    under acceleration (the bodies' heights are not part of the model).

    Raises
    ------
    ValueError
        If the load centre does not lie between the axle and the castor: the robot
        would tip over (a castor load < 0) or lift its wheels (a wheel load ≤ 0).
    """
    share = object_mass / n_robots
    total = body.mass + share
    x_load = (body.mass * body.com_offset + share * body.joint_offset) / total
    xc = body.castor_x
    ratio = 0.0 if x_load == 0.0 else (x_load / xc if xc != 0.0 else math.inf)
    if not 0.0 <= ratio < 1.0:
        raise ValueError(
            f"castor_x = {xc} m: the load centre (robot and its share of the object) is "
            f"{x_load:.4g} m from the axle, so the castor must sit on the same side beyond "
            "it or the robot tips over"
        )
    w = total * gravity
    n_castor = w * ratio
    return 0.5 * (w - n_castor), n_castor


class _SlipConstants(NamedTuple):
    """One robot's constants in the slip plant's hot path."""

    mass: float  # m_r (kg)
    inertia: float  # I_r about the centre of mass (kg·m²)
    d: float  # h − a: joint to centre of mass, along the heading (m)
    h: float  # joint offset (m)
    b: float  # half-track (m)
    rr: float  # wheel radii (m)
    rl: float
    jw: float  # wheel spin inertia (kg·m²)
    cv: float  # viscous wheel friction (N·m·s/rad)
    cc: float  # Coulomb wheel friction (N·m)
    eps: float  # Coulomb smoothing speed (rad/s)
    castor_x: float  # castor swivel position (m)
    trail: float  # castor trail (m)
    sx: float  # attachment point, object frame (m)
    sy: float
    mu_n: float  # μ N_wheel: the largest friction force of one wheel (N)
    vs2: float  # v_s² (m²/s²)


class SlipPlant(CooperativePlant):
    """The cooperative plant on a floor of finite friction: wheels that slip.

    Every robot's chassis keeps its pin at the object's attachment point (holonomic,
    exact by construction as in :class:`CooperativePlant`), but its heading rate and
    its two wheels' spin speeds are free: generalized speeds
    ``ν = (ẋ_o, ẏ_o, φ̇, ω_1..ω_N, Ω_R1..Ω_RN, Ω_L1..Ω_LN)`` (3 + 3N). The ground acts
    on each drive wheel at its contact point through a regularised Coulomb law on the
    contact point's slip velocity s (longitudinal and lateral together, a friction
    circle)::

        F = −μ N s / √(|s|² + v_s²)        s_R,L = (v ± b ω − r_R,L Ω_R,L,  v_lat)

    with the static normal load N of :func:`normal_loads`. Kane's equations in ν give
    an arrowhead mass matrix (object 3×3, one scalar per heading rate, J_w per wheel):
    the heading rates are eliminated by a Schur complement and the object's 3×3 solved
    by Cramer's rule. The castor is massless and frictionless in its swivel: it carries
    its load and no horizontal force. The joint force follows from the robot's own
    Newton equation, λ_i = F_tyres,i − m_r C̈_i; wheel encoders read the wheels' spin
    (ϑ̇ = Ω), not the ground speed.

    Energy: ``ΔE = W_wheel − W_fric − W_slip + W_ext`` with W_slip = −∫ Σ F·s dt ≥ 0,
    integrated in the state (``slip_loss``).

    Stiffness and step size. Below v_s the law is a damper μN/v_s on the slip
    velocities; the fastest mode it creates is a wheel's spin relative to the ground,
    rate ≈ (μN/v_s)(r²/J_w + 1/m_r + b²/I_r). :attr:`rate_bound` bounds every rate of
    the linearised contact and bearing friction (N·s/m times the largest eigenvalue of
    a free robot's inverse inertia at its contact points — attaching the object only
    raises the inertia — plus (c_v + c_c/ε)/J_w), and :meth:`step` sub-divides until
    h·λ ≤ :data:`H_LAMBDA_MAX`. For the seeds' lab robot (1 kg, r = 3 cm, J_w = 1e-4
    kg·m²) carrying a 2 kg rod, each wheel has N = 4.9 N with a castor ahead at 0.12 m
    (``slippery``); at 500 Hz: μ = 0.2, v_s = 0.01 m/s: bound 1.5e3 1/s, 4 RK4 steps per
    2 ms period (seed_circle's 2 suffice for the rolling plant, whose fastest mode has a
    time constant ≥ 10 ms); μ = 0.6: 3.8e3 1/s, 8 steps; μ = 1: 6.1e3 1/s, 13 steps;
    v_s = 2 mm/s multiplies each by 4.7. The regime is linear-stiff only near s = 0;
    sliding fast, the law's slope falls as v_s²/|s|³ and the step is far inside the bound.

    Parameters
    ----------
    obj, robots, attachments, pose, headings, castors
        As :class:`CooperativePlant`; every robot needs ``wheel_inertia > 0``.
    floor : Floor
        Friction coefficient, slip speed, gravity.
    """

    def __init__(
        self,
        obj: ObjectBody,
        robots: Sequence[RobotBody],
        attachments: Sequence[tuple[float, float]],
        pose: tuple[float, float, float],
        headings: Sequence[float],
        floor: Floor,
        castors: Sequence[float] | None = None,
    ) -> None:
        super().__init__(obj, robots, attachments, pose, headings, castors)
        if not (floor.mu > 0.0 and floor.slip_speed > 0.0 and floor.gravity > 0.0):
            raise ValueError(f"floor {floor}: mu, slip_speed and gravity must be > 0")
        n = self.n
        self.floor = floor
        self.loads: list[tuple[float, float]] = []
        sk = []
        bound = 0.0
        for i, (r, (sx, sy)) in enumerate(zip(self.robots, self.attachments, strict=True)):
            if not r.wheel_inertia > 0.0:
                raise ValueError(
                    f"robot {i + 1}: wheel_inertia = {r.wheel_inertia} kg·m² must be > 0 on a "
                    "floor with slip (each wheel's spin is then a degree of freedom)"
                )
            n_w, n_c = normal_loads(r, obj.mass, n, floor.gravity)
            self.loads.append((n_w, n_c))
            rr, rl = r.radii
            sk.append(
                _SlipConstants(
                    r.mass,
                    r.inertia,
                    r.joint_offset - r.com_offset,
                    r.joint_offset,
                    r.half_track,
                    rr,
                    rl,
                    r.wheel_inertia,
                    r.viscous_friction,
                    r.coulomb_friction,
                    r.coulomb_smoothing,
                    r.castor_x,
                    r.castor_trail,
                    sx,
                    sy,
                    floor.mu * n_w,
                    floor.slip_speed**2,
                )
            )
            bound = max(bound, _rate_bound(r, floor.mu * n_w / floor.slip_speed))
        self._sk = sk
        #: bound on the contact's and bearings' fastest rate (1/s), see the class docstring
        self.rate_bound = bound
        self._io, self._iwr, self._iwl = 6 + 4 * n, 6 + 5 * n, 6 + 6 * n
        # [..., βc] + ω (N), Ω_R (N), Ω_L (N), then W_wheel, W_fric, W_ext, W_slip
        self.y = (*self.y[: 6 + 4 * n], *([0.0] * (3 * n)), 0.0, 0.0, 0.0, 0.0)

    def min_substeps(self, dt: float) -> int:
        """RK4 steps needed over ``dt`` (s) so that h·λ ≤ :data:`H_LAMBDA_MAX`."""
        return max(1, math.ceil(dt * self.rate_bound / H_LAMBDA_MAX - 1e-9))

    def step(
        self,
        dt: float,
        tau: Sequence[tuple[float, float]],
        Qe: tuple[float, float, float] = (0.0, 0.0, 0.0),
        substeps: int = 1,
    ) -> None:
        """As :meth:`CooperativePlant.step`, with at least :meth:`min_substeps` steps."""
        super().step(dt, tau, Qe, max(substeps, self.min_substeps(dt)))

    # ------------------------------------------------------------------ core
    def _dynamics(
        self,
        y: Sequence[float],
        tau: Sequence[tuple[float, float]],
        Qe: tuple[float, float, float],
        want_forces: bool = False,
    ) -> tuple[list[float], list[Joint]]:
        ux, uy, uw = y[3], y[4], y[5]
        cphi, sphi = cos(y[2]), sin(y[2])
        m = self.obj.mass
        m00, m01, m02, m11, m12, m22 = m, 0.0, 0.0, m, 0.0, self.obj.inertia
        r0, r1, r2 = Qe
        w2 = uw * uw
        n = self.n
        io, iwr, iwl, nc = self._io, self._iwr, self._iwl, 6 + 3 * n
        dth: list[float] = []
        dwr: list[float] = []
        dwl: list[float] = []
        dbc: list[float] = []
        dwr_dot: list[float] = []
        dwl_dot: list[float] = []
        rows: list[tuple[float, ...]] = []
        p_wheel = p_fric = p_slip = 0.0
        for i, k in enumerate(self._sk):
            mr, ir, d, h, b, rr, rl, jw, cv, cc, eps, xc, trail, sx, sy, mu_n, vs2 = k
            th = y[6 + i]
            c, s = cos(th), sin(th)
            rx = cphi * sx - sphi * sy
            ry = sphi * sx + cphi * sy
            pdx = ux - uw * ry  # ṗ_i, the joint point's velocity
            pdy = uy + uw * rx
            v = c * pdx + s * pdy  # forward speed of the axle centre
            om = y[io + i]
            wr = y[iwr + i]
            wl = y[iwl + i]
            lat = -s * pdx + c * pdy - h * om  # lateral speed of the axle centre
            sr = v + b * om - rr * wr  # contact-point slip velocities (robot frame)
            sl = v - b * om - rl * wl
            lat2 = lat * lat
            kr = -mu_n / math.sqrt(sr * sr + lat2 + vs2)
            kl = -mu_n / math.sqrt(sl * sl + lat2 + vs2)
            fxr = kr * sr  # tyre forces on the robot (robot frame)
            fxl = kl * sl
            fy = (kr + kl) * lat
            p_slip -= fxr * sr + fxl * sl + fy * lat
            tr, tl = tau[i]
            fr = cv * wr
            fl = cv * wl
            if cc:
                fr += cc * tanh(wr / eps)
                fl += cc * tanh(wl / eps)
            dwr_dot.append((tr - fr - rr * fxr) / jw)
            dwl_dot.append((tl - fl - rl * fxl) / jw)
            p_wheel += wr * tr + wl * tl
            p_fric += wr * fr + wl * fl
            fxb = fxr + fxl
            fx_w = c * fxb - s * fy  # total tyre force, world frame
            fy_w = s * fxb + c * fy
            # velocity-product part of the centre of mass's acceleration: −φ̇² r + d ω² f
            dw2 = d * om * om
            cx = -w2 * rx + dw2 * c
            cy = -w2 * ry + dw2 * s
            gx = fx_w - mr * cx
            gy = fy_w - mr * cy
            md = mr * d
            # heading-rate row: Q_ω + m d n·c, its coupling m_i = −m d Γᵀn and its inertia
            r_om = b * (fxr - fxl) - h * fy - md * w2 * (c * ry - s * rx)
            c0, c1, c2 = md * s, -md * c, -md * (s * ry + c * rx)
            inv_mu = 1.0 / (md * d + ir)
            m00 += mr - c0 * c0 * inv_mu
            m01 -= c0 * c1 * inv_mu
            m02 += -mr * ry - c0 * c2 * inv_mu
            m11 += mr - c1 * c1 * inv_mu
            m12 += mr * rx - c1 * c2 * inv_mu
            m22 += mr * (rx * rx + ry * ry) - c2 * c2 * inv_mu
            r0 += gx - c0 * r_om * inv_mu
            r1 += gy - c1 * r_om * inv_mu
            r2 += -ry * gx + rx * gy - c2 * r_om * inv_mu
            dth.append(om)
            dwr.append(wr)
            dwl.append(wl)
            bc = y[nc + i]
            dbc.append((-v * sin(bc) + (lat + om * xc) * cos(bc)) / trail - om)
            rows.append(
                (c, s, rx, ry, c0, c1, c2, inv_mu, r_om, fx_w, fy_w, cx, cy, v, om, sr, sl, lat)
            )
        co0 = m11 * m22 - m12 * m12
        co1 = m12 * m02 - m01 * m22
        co2 = m01 * m12 - m11 * m02
        inv = 1.0 / (m00 * co0 + m01 * co1 + m02 * co2)
        du0 = (co0 * r0 + (m02 * m12 - m01 * m22) * r1 + (m01 * m12 - m02 * m11) * r2) * inv
        du1 = (co1 * r0 + (m00 * m22 - m02 * m02) * r1 + (m02 * m01 - m00 * m12) * r2) * inv
        du2 = (co2 * r0 + (m01 * m02 - m00 * m12) * r1 + (m00 * m11 - m01 * m01) * r2) * inv
        dom = [(row[8] - row[4] * du0 - row[5] * du1 - row[6] * du2) * row[7] for row in rows]
        p_ext = Qe[0] * ux + Qe[1] * uy + Qe[2] * uw
        dy = [ux, uy, uw, du0, du1, du2, *dth, *dwr, *dwl, *dbc, *dom, *dwr_dot, *dwl_dot]
        dy += [p_wheel, p_fric, p_ext, p_slip]
        joints: list[Joint] = []
        if want_forces:
            for k, row, omd in zip(self._sk, rows, dom, strict=True):
                c, s, rx, ry, _c0, _c1, _c2, _im, _ro, fx_w, fy_w, cx, cy, v, om, sr, sl, lat = row
                mr, d = k.mass, k.d
                ax = du0 - ry * du2 + d * omd * s + cx  # C̈_i = Γu̇ − d ω̇ n + c_i
                ay = du1 + rx * du2 - d * omd * c + cy
                joints.append(Joint(v, om, fx_w - mr * ax, fy_w - mr * ay, -sr, -sl, lat))
            self._k1 = _Evaluation(y, tau, tuple(tau), Qe, dy)
        return dy, joints

    # ------------------------------------------------------------ read-outs
    def kinetic_energy(self) -> float:
        """``½ νᵀ M ν``: object, chassis (at their centres of mass) and wheel spin (J)."""
        y = self.y
        ux, uy, uw = y[3], y[4], y[5]
        e = 0.5 * (self.obj.mass * (ux * ux + uy * uy) + self.obj.inertia * uw * uw)
        cphi, sphi = cos(y[2]), sin(y[2])
        for i, k in enumerate(self._sk):
            th = y[6 + i]
            c, s = cos(th), sin(th)
            rx = cphi * k.sx - sphi * k.sy
            ry = sphi * k.sx + cphi * k.sy
            om = y[self._io + i]
            vx = ux - uw * ry + k.d * om * s  # Ċ = ṗ − d ω n
            vy = uy + uw * rx - k.d * om * c
            wr, wl = y[self._iwr + i], y[self._iwl + i]
            e += 0.5 * (k.mass * (vx * vx + vy * vy) + k.inertia * om * om)
            e += 0.5 * k.jw * (wr * wr + wl * wl)
        return e

    def wheel_speeds(self, i: int) -> tuple[float, float]:
        """(Ω_R, Ω_L) of robot i: the wheels' spin (rad/s)."""
        return self.y[self._iwr + i], self.y[self._iwl + i]

    def heading_rate(self, i: int) -> float:
        """ω_i (rad/s)."""
        return self.y[self._io + i]

    @property
    def work(self) -> tuple[float, float, float]:
        """Integrated work (J): wheel torques, friction (dissipated), external force."""
        return self.y[-4], self.y[-3], self.y[-2]

    @property
    def slip_loss(self) -> float:
        """Energy dissipated by the tyres slipping on the floor (J), ≥ 0."""
        return self.y[-1]


def _rate_bound(r: RobotBody, c_slip: float) -> float:
    """Largest rate (1/s) of a free robot's linearised slip and bearing damping.

    ``c_slip`` = μN/v_s (N·s/m) is the slip law's largest slope. The contact directions
    (each wheel longitudinal, and lateral) map the free robot's speeds (Ċ_x, Ċ_y, ω, Ω_R,
    Ω_L) through G; the rate is at most c_slip · λ_max(G M⁻¹ Gᵀ) plus the bearings'
    (c_v + c_c/ε)/J_w (λ_max of a sum ≤ the sum of λ_max).
    """
    import numpy as np  # construction only

    rr, rl = r.radii
    a, b = r.com_offset, r.half_track
    G = np.array(
        [
            [1.0, 0.0, b, -rr, 0.0],
            [0.0, 1.0, -a, 0.0, 0.0],
            [1.0, 0.0, -b, 0.0, -rl],
            [0.0, 1.0, -a, 0.0, 0.0],
        ]
    )
    m_inv = np.diag(
        [1 / r.mass, 1 / r.mass, 1 / r.inertia, 1 / r.wheel_inertia, 1 / r.wheel_inertia]
    )
    contact = float(np.linalg.eigvalsh(G @ m_inv @ G.T)[-1])
    bearing = (r.viscous_friction + r.coulomb_friction / r.coulomb_smoothing) / r.wheel_inertia
    return c_slip * contact + bearing
