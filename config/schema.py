"""Schema of a scenario file (YAML), validated with pydantic.

Every number carries its unit in its key. Unknown keys, wrong types and
out-of-range values are errors; cross-field rules (counts that must match
N, shares that must sum to 1, Ē large enough for the field) are checked in
``model_validator``s so their messages name the offending key.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from config.faults import Fault

#: Relative tolerance for "sums to 1" and "centroid at the centre of mass".
SUM_TOL = 1e-6


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def _f(lo: float | None = None, hi: float | None = None, *, gt: bool = False, **kw: object):
    """A float field with an allowed range (inclusive unless ``gt``)."""
    args: dict[str, object] = {}
    if lo is not None:
        args["gt" if gt else "ge"] = lo
    if hi is not None:
        args["le"] = hi
    args.update(kw)
    return Field(**args)  # type: ignore[call-overload]


# 2-vectors are YAML lists ``[a, b]``; each entry is range-checked
_Pair = Field(min_length=2, max_length=2)
Vec2m = Annotated[list[Annotated[float, Field(ge=-1e3, le=1e3)]], _Pair]  # positions (m)
Vec2s = Annotated[list[Annotated[float, Field(ge=-50.0, le=50.0)]], _Pair]  # attachments (m)
Vec2N = Annotated[list[Annotated[float, Field(ge=-1e5, le=1e5)]], _Pair]  # forces (N)


# ---------------------------------------------------------------- timing
class Timing(_Model):
    control_rate_hz: Annotated[float, _f(10.0, 10000.0)] = 500.0
    plant_substeps: Annotated[int, Field(ge=1, le=64)] = 2
    bus_delay_samples: Annotated[int, Field(ge=0, le=8)] = 1

    @property
    def T_s(self) -> float:
        return 1.0 / self.control_rate_hz


# ---------------------------------------------------------------- object
class Pose(_Model):
    x_m: Annotated[float, _f(-1e3, 1e3)]
    y_m: Annotated[float, _f(-1e3, 1e3)]
    phi_rad: Annotated[float, _f(-100.0, 100.0)]


class ObjectCfg(_Model):
    mass_kg: Annotated[float, _f(0.0, 10000.0, gt=True)]
    inertia_kgm2: Annotated[float, _f(0.0, 1e5, gt=True)]
    initial_pose: Pose
    attachments_m: Annotated[
        list[Vec2s],
        Field(min_length=2, max_length=8),
    ]

    @model_validator(mode="after")
    def _centroid(self) -> ObjectCfg:
        n = len(self.attachments_m)
        cx = sum(a[0] for a in self.attachments_m) / n
        cy = sum(a[1] for a in self.attachments_m) / n
        scale = max(math.hypot(*a) for a in self.attachments_m)
        if scale == 0.0:
            raise ValueError("attachments_m: all attachment points are (0, 0); need |s_i| > 0")
        for i, a in enumerate(self.attachments_m):
            if math.hypot(*a) == 0.0:
                raise ValueError(f"attachments_m[{i}] = {list(a)}: |s_i| must be > 0 m")
        if math.hypot(cx, cy) > SUM_TOL * scale:
            raise ValueError(
                f"attachments_m: centroid ({cx:.6g}, {cy:.6g}) m must be the object's centre "
                f"of mass (0, 0) within {SUM_TOL * scale:.3g} m "
                "(design §4 step 4 assumes Σ s_i = 0)"
            )
        return self


# ---------------------------------------------------------------- robots
class Body(_Model):
    mass_kg: Annotated[float, _f(0.0, 1000.0, gt=True)]
    inertia_kgm2: Annotated[float, _f(0.0, 1000.0, gt=True)]
    com_offset_m: Annotated[float, _f(-2.0, 2.0)] = 0.0
    joint_offset_m: Annotated[float, _f(-2.0, 2.0)]
    wheel_radius_m: Annotated[float, _f(0.0, 1.0, gt=True)]
    half_track_m: Annotated[float, _f(0.0, 2.0, gt=True)]
    castor_x_m: Annotated[float, _f(-2.0, 2.0)] = -0.1
    castor_trail_m: Annotated[float, _f(0.0, 0.5, gt=True)] = 0.02

    @model_validator(mode="after")
    def _h(self) -> Body:
        if abs(self.joint_offset_m) < 1e-3:
            raise ValueError(
                f"joint_offset_m = {self.joint_offset_m}: |h| must be >= 0.001 m "
                "(det J = h; the joint point must not sit on the axle)"
            )
        return self


class Friction(_Model):
    viscous_Nms_per_rad: Annotated[float, _f(0.0, 100.0)] = 0.0
    coulomb_Nm: Annotated[float, _f(0.0, 100.0)] = 0.0
    coulomb_smoothing_rad_s: Annotated[float, _f(1e-4, 10.0)] = 0.05


class Motor(_Model):
    torque_limit_Nm: Annotated[float, _f(0.0, 1000.0, gt=True)]
    torque_rate_limit_Nm_per_s: Annotated[float, _f(0.0, 1e6, gt=True)] = 1000.0
    watchdog_ms: Annotated[float, _f(0.1, 10000.0)] = 10.0


class WheelEncoder(_Model):
    counts_per_rev: Annotated[int, Field(ge=16, le=1 << 24)] = 327680


class JointEncoder(_Model):
    counts_per_rev: Annotated[int, Field(ge=16, le=1 << 20)] = 1 << 20


class ForceSensor(_Model):
    range_N: Annotated[float, _f(0.0, 1e4, gt=True)] = 50.0
    resolution_N: Annotated[float, _f(0.0, 10.0, gt=True)] = 0.002
    noise_std_N: Annotated[float, _f(0.0, 100.0)] = 0.0


class RobotInitial(_Model):
    heading_rad: Annotated[float, _f(-100.0, 100.0)] = 0.0
    castor_rad: Annotated[float, _f(-math.pi, math.pi)] = 0.0


class Robot(_Model):
    body: Body
    friction: Friction = Friction()
    motor: Motor
    wheel_encoder: WheelEncoder = WheelEncoder()
    joint_encoder: JointEncoder = JointEncoder()
    force_sensor: ForceSensor = ForceSensor()
    initial: RobotInitial = RobotInitial()


# ------------------------------------------------------------ controller
class PVFCCfg(_Model):
    E_bar_J: Annotated[float, _f(0.0, 1e7, gt=True)]
    flywheel_inertia: Annotated[float, _f(0.0, 1e4, gt=True)] = 1.0
    flywheel_speed0: Annotated[float, _f(0.0, 1e4, gt=True)]
    gamma: Annotated[float, _f(0.0, 100.0, gt=True)]


class OrientationCfg(_Model):
    """Orientation task (design §4 step 6).

    * ``radial``: the object's x-axis points away from the field's centre (the seeds);
    * ``constant``: φ_d = ``phi_rad``;
    * ``tangent``: the object's x-axis along the path's tangent at its closest point,
      in the direction of travel, plus ``phi_rad`` (an offset: π carries it backwards).
    """

    task: Literal["radial", "constant", "tangent"] = "radial"
    phi_rad: Annotated[float, _f(-100.0, 100.0)] = 0.0
    K_p: Annotated[float, _f(0.0, 1e4)] = 4.0
    K_v: Annotated[float, _f(0.0, 1e4)] = 4.0


class InternalForceCfg(_Model):
    F_d_N: Annotated[float, _f(-1e3, 1e3)] = 0.0
    k_f: Annotated[float, _f(0.0, 10.0)] = 0.0


class ModelError(_Model):
    """Scale factors between the controller's model and the plant's truth (1 = exact)."""

    robot_mass_scale: Annotated[float, _f(0.1, 10.0)] = 1.0
    robot_inertia_scale: Annotated[float, _f(0.1, 10.0)] = 1.0
    object_mass_scale: Annotated[float, _f(0.1, 10.0)] = 1.0
    object_inertia_scale: Annotated[float, _f(0.1, 10.0)] = 1.0
    friction_compensation: Annotated[float, _f(0.0, 2.0)] = 1.0


class SafetyCfg(_Model):
    """Input checks and reactions of the controller node (issue 5).

    * ``hold_cycles``: a stream value may be held this many DBC cycles
      (a late or rejected frame); one more and the node stops.
    * ``fault_latching``: FAULT stays until a supervisor RESET.
    * ``safe_stop_damping_Nms``: SAFE_STOP wheel torque τ = −c ω (only dissipates).
    * ``odometry_gate_mps2``: a wheel-rim speed implied by a new odometry frame
      that misses the robot model's prediction (from the commanded torques and
      the measured joint force) by more than this unexplained acceleration
      times one control period is implausible — a frozen
      or jumping encoder — and rejected like a bad CRC. 15 m/s² is 0.03 m/s in
      one 2 ms period: far above model error, far below a robot stopping dead.
    * ``stuck_frames``: this many bit-identical force readings in a row, from
      a sensor whose noise exceeds its resolution, is a stuck sensor.
    """

    hold_cycles: Annotated[int, Field(ge=0, le=100)] = 3
    fault_latching: bool = True
    safe_stop_damping_Nms: Annotated[float, _f(0.0, 100.0)] = 0.05
    odometry_gate_mps2: Annotated[float, _f(0.0, 1e5, gt=True)] = 15.0
    stuck_frames: Annotated[int, Field(ge=2, le=10000)] = 8


class GuardCfg(_Model):
    """The firmware's passivity guard around the PVFC port (issue 16).

    * ``off``: the law exactly as sampled (today's behaviour, byte for byte);
    * ``rotation``: the energy-consistent discretisation — per sample the augmented
      velocity is rotated exactly (the coupling's continuous flow over one period, so
      ``½q̇_aᵀM_a q̇_a`` is unchanged), from the velocity predicted at the instant the
      command will act (the configured bus delay and the commands still in flight);
    * ``tdpa``: a time-domain passivity observer and controller (Ryu & Hannaford): the
      energy the sampled port generates is observed from the work of the commanded force
      on the measured displacement and dissipated by a variable damper.
    """

    mode: Literal["off", "rotation", "tdpa"] = "off"
    #: rotation: the largest change of the object's velocity per sample the convergence
    #: rotation may make (m/s² × T_s); it bounds the rotation angle per sample to
    #: a_max·T_s·√M/|p|. Unset: half of what the robot's wheels can give its share
    #: (2 τ_max / r_w / (M_v + ρ m) / 2; the seeds' robots: 8.3 m/s²), so the guard never
    #: asks for a force the torque limits would cut, and still holds the seeds' 10 N push.
    max_accel_mps2: Annotated[float, _f(0.0, 1e3, gt=True)] | None = None
    #: rotation: the velocity the rotation starts from blends the measurement with the model's
    #: prediction from the guard's own commands, v̂ = p + L (measured − p); 1 = the measurement
    #: alone. 0.5 halves how much sensor noise a high-gain loop passes on (the seeds' γ = 1 at
    #: 1 kHz turns the 20-bit joint encoder's ±6 mrad/s of φ̇ into torque chatter) for an
    #: observer pole at 0.5 per sample; with exact models it does not move the loop's poles.
    velocity_gain: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.5
    #: tdpa: the damper's largest gain as a fraction of the deadbeat gain M/T_s (a damper
    #: of M/T_s stops the virtual plant in one sample; more would reverse it)
    max_damping_frac: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.5


class TrackingCfg(_Model):
    """The time-indexed trajectory-tracking baseline (``controller.law: tracking``).

    The object's reference runs along the path at ``speed_mps``, starting at the foot of
    the initial position (the initial offset blends out over ``join_s``, the speed ramps
    up over ``ramp_s``). Each robot tracks its attachment point's reference with PD plus
    feed-forward on its share ``M_v + ρ_i m``. Unset gains put the error poles at PVFC's
    two rates: the velocity loop ``λ = 2γβĒ`` and the contour loop ``β v₀ k``
    (``K_d = λ + βv₀k``, ``K_p = λ·βv₀k``); unset speed is PVFC's own ``β v₀``.
    """

    speed_mps: Annotated[float, _f(0.0, 100.0, gt=True)] | None = None
    K_p_per_s2: Annotated[float, _f(0.0, 1e7, gt=True)] | None = None
    K_d_per_s: Annotated[float, _f(0.0, 1e5, gt=True)] | None = None
    ramp_s: Annotated[float, _f(0.0, 1e4)] = 1.0
    join_s: Annotated[float, _f(0.0, 1e4)] = 6.0


class ControllerCfg(_Model):
    #: the translational law: PVFC (the project's) or the tracking baseline
    law: Literal["pvfc", "tracking"] = "pvfc"
    pvfc: PVFCCfg
    virtual_mass_kg: Annotated[float, _f(0.0, 1e4, gt=True)]
    rot_comp: Literal["observer", "absorb"]
    observer_gain_per_s: Annotated[float, _f(0.0, 1e5, gt=True)] = 50.0
    load_share: list[Annotated[float, _f(0.0, 1.0)]] | None = None
    torque_share: list[Annotated[float, _f(0.0, 1.0)]] | None = None
    orientation: OrientationCfg = OrientationCfg()
    internal_force: InternalForceCfg = InternalForceCfg()
    model_error: ModelError = ModelError()
    safety: SafetyCfg = SafetyCfg()
    guard: GuardCfg = GuardCfg()
    tracking: TrackingCfg = TrackingCfg()


# ----------------------------------------------------------------- field
Vec2pos = Annotated[list[Annotated[float, Field(gt=0.0, le=1e3)]], _Pair]  # sizes (m)


class CircleFieldCfg(_Model):
    type: Literal["circle"]
    centre_m: Vec2m = [0.0, 0.0]
    radius_m: Annotated[float, _f(0.0, 1e3, gt=True)]
    speed: Annotated[float, _f(0.0, 100.0, gt=True)] = 1.0
    k_per_m: Annotated[float, _f(0.0, 1e4)]
    direction: Literal["ccw", "cw"] = "ccw"


class EllipseFieldCfg(_Model):
    type: Literal["ellipse"]
    centre_m: Vec2m = [0.0, 0.0]
    semi_axes_m: Vec2pos  # [a, b] along the ellipse's own x- and y-axes
    rotation_rad: Annotated[float, _f(-100.0, 100.0)] = 0.0
    speed: Annotated[float, _f(0.0, 100.0, gt=True)] = 1.0
    k_per_m: Annotated[float, _f(0.0, 1e4)]
    direction: Literal["ccw", "cw"] = "ccw"


class RoundedRectangleFieldCfg(_Model):
    type: Literal["rounded_rectangle"]
    centre_m: Vec2m = [0.0, 0.0]
    size_m: Vec2pos  # [width, height] outside the arcs
    corner_radius_m: Annotated[float, _f(0.0, 500.0, gt=True)]
    rotation_rad: Annotated[float, _f(-100.0, 100.0)] = 0.0
    speed: Annotated[float, _f(0.0, 100.0, gt=True)] = 1.0
    k_per_m: Annotated[float, _f(0.0, 1e4)]
    direction: Literal["ccw", "cw"] = "ccw"

    @model_validator(mode="after")
    def _corner(self) -> RoundedRectangleFieldCfg:
        rmax = 0.5 * min(self.size_m)
        if self.corner_radius_m > rmax:
            raise ValueError(
                f"corner_radius_m = {self.corner_radius_m} is out of range: allowed (0, {rmax:g}]"
                " (half the smaller side of size_m)"
            )
        return self


class SplineFieldCfg(_Model):
    """A closed C² cubic spline through the waypoints (in order, the first not repeated).

    Whether it crosses itself is checked where the field is built (``firmware_model``).
    """

    type: Literal["spline"]
    waypoints_m: Annotated[list[Vec2m], Field(min_length=3, max_length=64)]
    speed: Annotated[float, _f(0.0, 100.0, gt=True)] = 1.0
    k_per_m: Annotated[float, _f(0.0, 1e4)]
    direction: Literal["ccw", "cw"] = "ccw"

    @model_validator(mode="after")
    def _gaps(self) -> SplineFieldCfg:
        w = self.waypoints_m
        for i in range(len(w)):
            a, b = w[i], w[(i + 1) % len(w)]
            gap = math.hypot(b[0] - a[0], b[1] - a[1])
            if gap < 1e-3:
                raise ValueError(
                    f"waypoints_m[{i}] = {list(a)} and waypoints_m[{(i + 1) % len(w)}] = "
                    f"{list(b)} are {gap:.3g} m apart: consecutive waypoints must be >= 1 mm "
                    "apart (the loop closes by itself: do not repeat the first)"
                )
        return self


class LineFieldCfg(_Model):
    """A straight line from ``start_m`` through ``goal_m`` (point-to-point transport)."""

    type: Literal["line"]
    start_m: Vec2m
    goal_m: Vec2m
    speed: Annotated[float, _f(0.0, 100.0, gt=True)] = 1.0
    k_per_m: Annotated[float, _f(0.0, 1e4)]

    @model_validator(mode="after")
    def _apart(self) -> LineFieldCfg:
        d = math.hypot(self.goal_m[0] - self.start_m[0], self.goal_m[1] - self.start_m[1])
        if d < 1e-3:
            raise ValueError(
                f"goal_m = {self.goal_m} must be >= 1 mm from start_m = {self.start_m}"
            )
        return self


FieldCfg = Annotated[
    CircleFieldCfg | EllipseFieldCfg | RoundedRectangleFieldCfg | SplineFieldCfg | LineFieldCfg,
    Field(discriminator="type"),
]


# ----------------------------------------------------------- disturbance
class Disturbance(_Model):
    start_s: Annotated[float, _f(0.0, 1e6)]
    end_s: Annotated[float, _f(0.0, 1e6)]
    force_N: Vec2N = [0.0, 0.0]
    torque_Nm: Annotated[float, _f(-1e5, 1e5)] = 0.0

    @model_validator(mode="after")
    def _window(self) -> Disturbance:
        if not self.end_s > self.start_s:
            raise ValueError(f"end_s = {self.end_s} must be > start_s = {self.start_s}")
        return self


# --------------------------------------------------------------- metrics
class MetricsCfg(_Model):
    """Windows and thresholds of the verdict (design: issue 2 criteria)."""

    steady_window_s: Annotated[float, _f(0.1, 1e4)] = 5.0
    recovery_s: Annotated[float, _f(0.0, 1e4)] = 5.0
    radial_rms_max_m: Annotated[float, _f(0.0, 10.0, gt=True)] = 0.002
    speed_tol: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.02
    phi_rms_max_rad: Annotated[float, _f(0.0, 10.0, gt=True)] = 0.01
    #: a window of torque commands whose tick-to-tick RMS change exceeds this
    #: fraction of the largest step the limits allow is a sampled-loop
    #: instability (a limit cycle under the torque limits)
    unstable_dtau_frac: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.25
    unstable_window_s: Annotated[float, _f(0.01, 100.0)] = 0.5
    #: augmented energy above start + external work by this fraction: not passive
    unstable_energy_frac: Annotated[float, _f(0.0, 10.0, gt=True)] = 0.05
    #: object spin rates above this are a diverged orientation loop (the seeds'
    #: task turns the object at β v₀ / R ≈ 0.1 rad/s; transients stay < 1 rad/s)
    unstable_spin_radps: Annotated[float, _f(0.0, 1e3, gt=True)] = 2.0


# ------------------------------------------------------------ gain check
class GainCheckCfg(_Model):
    """Margins ``pvfc-hil check-gains`` requires of the sampled loops (design §5).

    A loop that is stable but closer to its limit than this is "below margin".
    """

    #: orientation loop: gain margin (dB), phase margin (deg), delay margin (ms);
    #: 10 ms covers the 3 held cycles of ``safety.hold_cycles`` at 500 Hz and jitter
    min_gain_margin_db: Annotated[float, _f(0.0, 60.0)] = 6.0
    min_phase_margin_deg: Annotated[float, _f(0.0, 90.0)] = 30.0
    min_delay_margin_ms: Annotated[float, _f(0.0, 1e4)] = 10.0
    #: PVFC: λ·T_s at most this fraction of its limit for the configured delay
    max_pvfc_frac: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.5
    #: force feedback of the minor loop: μ at most this fraction of μ_max (= 2)
    max_mu_frac: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.75
    #: φ̈ compensation (observer mode): g at most this fraction of g_max
    max_g_frac: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.9
    #: path: the field's rate along the motion on the path, β v₀ √(κ_max² + k²), at most
    #: this fraction of PVFC's rate λ (the PVFC check treats the field as constant)
    max_field_rate_frac: Annotated[float, _f(0.0, 1.0, gt=True)] = 0.25
    #: guarded PVFC (rotation): samples of delay beyond the configured one the guarded loop
    #: must tolerate (its predictor assumes the configured delay; realtime loops jitter)
    guard_delay_margin_samples: Annotated[int, Field(ge=0, le=8)] = 1


# --------------------------------------------------------------- scenario
class Scenario(_Model):
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    duration_s: Annotated[float, _f(0.0, 1e5, gt=True)]
    timing: Timing = Timing()
    object: ObjectCfg
    robots: Annotated[list[Robot], Field(min_length=2, max_length=8)]
    controller: ControllerCfg
    field: FieldCfg
    disturbances: list[Disturbance] = []
    metrics: MetricsCfg = MetricsCfg()
    gain_check: GainCheckCfg = GainCheckCfg()
    faults: list[Fault] = []

    @property
    def n_robots(self) -> int:
        return len(self.robots)

    def load_shares(self) -> list[float]:
        n = self.n_robots
        return list(self.controller.load_share or [1.0 / n] * n)

    def torque_shares(self) -> list[float]:
        n = self.n_robots
        return list(self.controller.torque_share or [1.0 / n] * n)

    @model_validator(mode="after")
    def _cross(self) -> Scenario:
        n = self.n_robots
        if len(self.object.attachments_m) != n:
            raise ValueError(
                f"object.attachments_m has {len(self.object.attachments_m)} points but "
                f"robots has {n} entries: one attachment point per robot"
            )
        for key in ("load_share", "torque_share"):
            shares = getattr(self.controller, key)
            if shares is None:
                continue
            if len(shares) != n:
                raise ValueError(f"controller.{key} has {len(shares)} entries, robots has {n}")
            total = sum(shares)
            if abs(total - 1.0) > SUM_TOL:
                raise ValueError(
                    f"controller.{key} = {shares} sums to {total:.9g}; must sum to 1 "
                    f"within {SUM_TOL}"
                )
        c = self.controller
        if c.law == "tracking" and c.guard.mode != "off":
            raise ValueError(
                f"controller.guard.mode = {c.guard.mode!r}: the passivity guard acts on PVFC's "
                "port; with controller.law = 'tracking' it must be 'off'"
            )
        if self.controller.orientation.task == "radial" and self.field.type == "line":
            raise ValueError(
                "controller.orientation.task = 'radial' needs a field with a centre "
                f"(circle, ellipse, rounded_rectangle, spline); field.type = {self.field.type!r}"
            )
        pv = self.controller.pvfc
        m_v = self.controller.virtual_mass_kg
        v0 = self.field.speed
        for i, rho in enumerate(self.load_shares()):
            e_field = 0.5 * (m_v + rho * self.object.mass_kg) * v0 * v0
            if not pv.E_bar_J > e_field:
                raise ValueError(
                    f"controller.pvfc.E_bar_J = {pv.E_bar_J} is too small for the field: robot "
                    f"{i + 1} needs E_bar_J > ½(M_v + ρ m) v0² = {e_field:.6g} J"
                )
        for j, f in enumerate(self.faults):
            robot = getattr(f, "robot", None)
            tgt = getattr(f, "target", "")
            num = robot if robot is not None else (int(tgt[1:]) if tgt.startswith("r") else 0)
            if num > n:
                raise ValueError(
                    f"faults[{j}] targets robot {num} but the scenario has robots 1..{n}"
                )
            if f.start_s >= self.duration_s:
                raise ValueError(
                    f"faults[{j}].start_s = {f.start_s} must be < duration_s = {self.duration_s}"
                )
        for j, d in enumerate(self.disturbances):
            if d.start_s >= self.duration_s:
                raise ValueError(
                    f"disturbances[{j}].start_s = {d.start_s} must be < duration_s = "
                    f"{self.duration_s}"
                )
        return self
