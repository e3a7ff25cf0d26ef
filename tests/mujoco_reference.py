"""An MJCF model of a scenario's robots, wheels, castors and object, for MuJoCo (tests only).

The model is built from the same dataclasses the plant is (``RobotBody``, ``ObjectBody``,
``Floor``), but MuJoCo solves a different mechanical problem: 3D rigid bodies, a ball
joint between each robot and the object, wheels as spheres on hinges with the wheel
spin inertia as the hinge's armature, a frictionless sphere as the castor, and
Coulomb contact (elliptic cone; the noslip solver removes the soft contact's creep)
with the floor (condim 1 on the floor and the castor, 3 on the wheels: a contact takes
the larger of its two geoms'), whose normal forces MuJoCo finds itself from the 3D statics.

Geometry, as the plant assumes it:

* each robot's body frame sits at its joint point on the floor (z = 0), x along its
  heading; the chassis's centre of mass at (a − h, 0, 0), at floor height, as the plant's
  static normal loads assume (no load transfer);
* the object is a free body at floor height whose weight reaches the robots only through
  the ball joints; its roll and pitch hinges carry a little damping (a rod on two ball
  joints can roll about its own axis without resistance: a neutral mode);
* the wheels' translational mass is part of the chassis (the plant's ``mass``); the wheel
  bodies themselves are near massless, their spin inertia is the hinge armature J_w.

Wheel torques and the bearings' friction (viscous and smoothed Coulomb, as in the plant)
are applied as the motors' control each step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from hil.emulator.plant import Floor, ObjectBody, RobotBody

#: the castor sphere's radius (m): a small ball castor
CASTOR_RADIUS = 0.01
#: contact stiffness: time constant (s) and damping ratio of MuJoCo's soft normal contact.
#: MuJoCo's default 0.02 s lets a wheel sink ≈ 1 mm under 5 N, which shortens its rolling
#: radius by 3 %; 2 ms (≥ 2 time steps) sinks it ≈ 10 µm
SOLREF = "0.002 1"
#: near-massless wheel bodies (kg, kg·m²): MuJoCo needs a positive mass for a body
#: with a joint; 1e-6 kg against robots of ≥ 0.5 kg
TINY_MASS, TINY_INERTIA = 1e-6, 1e-9


def mjcf(
    obj: ObjectBody,
    robots: Sequence[RobotBody],
    attachments: Sequence[tuple[float, float]],
    pose: tuple[float, float, float],
    headings: Sequence[float],
    floor: Floor,
    timestep: float,
) -> str:
    """The MJCF text of the system in its initial configuration."""
    x, y, phi = pose
    bodies = []
    tiny = TINY_INERTIA
    for i, (r, (sx, sy), th) in enumerate(zip(robots, attachments, headings, strict=True)):
        rr, rl = r.radii
        h, a, b = r.joint_offset, r.com_offset, r.half_track
        psi = th - phi  # robot heading relative to the object
        # pitch/roll inertia of the chassis: a plate, only to make the 3D body proper
        ixx = iyy = max(r.inertia, 1e-4)
        wheels = []
        for side, radius, y_w in (("r", rr, -b), ("l", rl, b)):
            wheels.append(
                f"""
        <body name="r{i}_{side}" pos="{-h} {y_w} {radius}">
          <joint name="r{i}_{side}" type="hinge" axis="0 1 0" armature="{r.wheel_inertia}"/>
          <inertial pos="0 0 0" mass="{TINY_MASS}" diaginertia="{tiny} {tiny} {tiny}"/>
          <geom type="sphere" size="{radius}" condim="3" friction="{floor.mu} 0 0"
                contype="1" conaffinity="0" solref="{SOLREF}"/>
        </body>"""
            )
        bodies.append(
            f"""
      <body name="r{i}" pos="{sx} {sy} 0" euler="0 0 {psi}">
        <joint name="r{i}_ball" type="ball" pos="0 0 0"/>
        <inertial pos="{a - h} 0 0" mass="{r.mass}" diaginertia="{ixx} {iyy} {r.inertia}"/>
        <geom name="r{i}_castor" type="sphere" size="{CASTOR_RADIUS}"
              pos="{r.castor_x - h} 0 {CASTOR_RADIUS}" condim="1" contype="1" conaffinity="0"
              mass="0" solref="{SOLREF}"/>{"".join(wheels)}
      </body>"""
        )
    i_roll = 0.1 * obj.inertia  # a rod is thin about its own axis
    motors = "".join(
        f'\n    <motor name="m{i}_{s}" joint="r{i}_{s}" gear="1"/>'
        for i in range(len(robots))
        for s in ("r", "l")
    )
    return f"""<mujoco model="pvfc-hil reference">
  <compiler angle="radian"/>
  <option timestep="{timestep}" gravity="0 0 {-floor.gravity}" cone="elliptic"
          noslip_iterations="20" integrator="implicitfast"/>
  <worldbody>
    <geom name="floor" type="plane" size="50 50 0.1" friction="{floor.mu} 0 0" condim="1"
          contype="0" conaffinity="1"/>
    <body name="object" pos="{x} {y} 0" euler="0 0 {phi}">
      <joint name="ox" type="slide" axis="1 0 0"/>
      <joint name="oy" type="slide" axis="0 1 0"/>
      <joint name="oz" type="slide" axis="0 0 1"/>
      <joint name="ophi" type="hinge" axis="0 0 1"/>
      <joint name="oroll" type="hinge" axis="1 0 0" damping="0.05"/>
      <joint name="opitch" type="hinge" axis="0 1 0" damping="0.05"/>
      <inertial pos="0 0 0" mass="{obj.mass}" diaginertia="{i_roll} {obj.inertia} {obj.inertia}"/>
      {"".join(bodies)}
    </body>
  </worldbody>
  <actuator>{motors}
  </actuator>
</mujoco>"""


@dataclass
class Sample:
    """What both simulations report at one instant."""

    pose: tuple[float, float, float]  # object (x, y, φ)
    headings: list[float]
    axles: list[tuple[float, float]]  # each robot's axle centre (m)
    slips: list[tuple[float, float]]  # per robot (longitudinal R, L): r Ω − hub speed (m/s)


class MujocoReference:
    """The MuJoCo side of a comparison: same bodies, same torques."""

    def __init__(
        self,
        obj: ObjectBody,
        robots: Sequence[RobotBody],
        attachments: Sequence[tuple[float, float]],
        pose: tuple[float, float, float],
        headings: Sequence[float],
        floor: Floor,
        timestep: float = 2e-4,
    ) -> None:
        self.robots = list(robots)
        self.xml = mjcf(obj, robots, attachments, pose, headings, floor, timestep)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._wheel_dof = [
            [
                m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"r{i}_{s}")]
                for s in "rl"
            ]
            for i in range(len(robots))
        ]
        self._wheel_body = [
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"r{i}_{s}") for s in "rl"]
            for i in range(len(robots))
        ]
        self._robot_body = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"r{i}") for i in range(len(robots))
        ]
        self._obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        self._ophi = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ophi")]
        self._phi0 = pose[2]  # the hinge's zero is the body's initial yaw
        self.t = 0.0

    def settle(self, seconds: float) -> None:
        """Let the soft contacts take the weight (no torque), then zero every speed."""
        for _ in range(round(seconds / self.model.opt.timestep)):
            self.data.ctrl[:] = 0.0
            mujoco.mj_step(self.model, self.data)
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def step(self, dt: float, tau: Sequence[tuple[float, float]]) -> None:
        """Advance ``dt`` (s) with wheel torques ``tau`` held, bearing friction applied."""
        n = round(dt / self.model.opt.timestep)
        d = self.data
        for _ in range(n):
            for i, r in enumerate(self.robots):
                for j in range(2):
                    w = d.qvel[self._wheel_dof[i][j]]
                    fric = r.viscous_friction * w
                    if r.coulomb_friction:
                        fric += r.coulomb_friction * math.tanh(w / r.coulomb_smoothing)
                    d.ctrl[2 * i + j] = tau[i][j] - fric
            mujoco.mj_step(self.model, d)
        self.t += n * self.model.opt.timestep

    def sample(self) -> Sample:
        d = self.data
        xo = d.xpos[self._obj_body]
        pose = (float(xo[0]), float(xo[1]), self._phi0 + float(d.qpos[self._ophi]))
        headings, slips, axles = [], [], []
        vel = np.zeros(6)
        for i, r in enumerate(self.robots):
            R = d.xmat[self._robot_body[i]].reshape(3, 3)
            f = R[:, 0]
            headings.append(math.atan2(f[1], f[0]))
            joint = d.xpos[self._robot_body[i]]
            axles.append(
                (float(joint[0] - r.joint_offset * f[0]), float(joint[1] - r.joint_offset * f[1]))
            )
            pair = []
            for j, radius in enumerate(r.radii):
                mujoco.mj_objectVelocity(
                    self.model, d, mujoco.mjtObj.mjOBJ_BODY, self._wheel_body[i][j], vel, 0
                )
                hub = float(vel[3:5] @ f[:2])
                pair.append(radius * float(d.qvel[self._wheel_dof[i][j]]) - hub)
            slips.append((pair[0], pair[1]))
        return Sample(pose, headings, axles, slips)

    def penetration(self) -> float:
        """The deepest contact's penetration (m)."""
        return max((-self.data.contact[k].dist for k in range(self.data.ncon)), default=0.0)

    def normal_forces(self) -> dict[str, float]:
        """Normal force of every contact, by geom name (N)."""
        out: dict[str, float] = {}
        f6 = np.zeros(6)
        for k in range(self.data.ncon):
            c = self.data.contact[k]
            mujoco.mj_contactForce(self.model, self.data, k, f6)
            g = c.geom2 if c.geom1 == 0 else c.geom1
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            body = mujoco.mj_id2name(
                self.model, mujoco.mjtObj.mjOBJ_BODY, self.model.geom_bodyid[g]
            )
            out[name if "castor" in name else str(body)] = out.get(name, 0.0) + float(f6[0])
        return out
