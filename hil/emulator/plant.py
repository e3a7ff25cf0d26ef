"""Physics of N differential-drive robots carrying one rigid planar object.

Minimal coordinates (design §3): generalized speeds ``u = (ẋ_o, ẏ_o, φ̇)``;
configuration ``(x_o, y_o, φ, θ_1..θ_N)`` plus wheel and castor angles as
outputs. Every robot's joint stays on its attachment point by construction,
so no constraint drift is possible::

    (M_o + Σ A_iᵀ H_i A_i) u̇ = Σ A_iᵀ (B_i τ_i − f_i − H_i Ȧ_i u) + Q_e

with ``A_i = J_i⁻¹ Γ_i``, ``Γ_i = [I₂ | S r_i]``. The joint force follows from
robot i's own equation, ``λ_i = J_i⁻ᵀ (B_i τ_i − f_i − H_i ζ̇_i)``.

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
    axle) with trail ``castor_trail`` (> 0).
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


@dataclass(frozen=True, slots=True)
class ObjectBody:
    """The carried object: mass (kg), inertia about its centre (kg·m²)."""

    mass: float
    inertia: float


@dataclass(frozen=True, slots=True)
class Joint:
    """Per-robot quantities at one instant (world frame unless stated)."""

    v: float
    omega: float
    lam_x: float
    lam_y: float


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
            mr, m22_i, ma, h, rw, b, cv, cc, eps, xc, trail, _sx, _sy = self._k[i]
            # rows of A_i = J⁻¹ Γ_i
            a0, a1, a2 = c, s, -c * ry + s * rx
            b0, b1, b2 = -s / h, c / h, (s * ry + c * rx) / h
            # Ȧ_i u = −J⁻¹J̇ζ − φ̇² J⁻¹ r
            adv = h * w * w - w2 * (c * rx + s * ry)
            adw = -w * v / h - w2 * (-s * rx + c * ry) / h
            wr = (v + b * w) / rw
            wl = (v - b * w) / rw
            tr, tl = tau[i]
            fr = cv * wr
            fl = cv * wl
            if cc:
                fr += cc * tanh(wr / eps)
                fl += cc * tanh(wl / eps)
            # generalized force on ζ: B(τ − τ_fric) − f_cor
            g1 = (tr + tl - fr - fl) / rw + ma * w * w
            g2 = b * (tr - tl - fr + fl) / rw - ma * v * w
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
                per.append((c, s, h, v, w, a0, a1, a2, b0, b1, b2, adv, adw, g1, g2, mr, m22_i))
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
            for c, s, h, v, w, a0, a1, a2, b0, b1, b2, adv, adw, g1, g2, mr, m22_i in per:
                vd = a0 * du0 + a1 * du1 + a2 * du2 + adv
                wd = b0 * du0 + b1 * du1 + b2 * du2 + adw
                q1 = g1 - mr * vd
                q2 = g2 - m22_i * wd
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
