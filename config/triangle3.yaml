# Three lab robots carrying a triangular plate (N = 3, σ_i = ρ_i = 1/3).
#
# Attachment points at the corners of an equilateral triangle, 0.25 m from
# the centre (their centroid is the centre of mass, as design §4 requires).
# Plate 4.5 kg: I_o = m a² / 12 with side a = 0.25·√3 m → 0.0703 kg·m²;
# observer-mode loop gain g = M_v Σ|s|² / (I_o + M_v Σ|s|²) = 0.73.
extends: seed_circle.yaml
name: triangle3
description: >
  Three robots, triangular plate, the seeds' circle task and push, at 500 Hz on two buses.
timing:
  # the seeds' 500 Hz (λ·T_s = 0.2). Three robots at 500 Hz would need 64 % of one
  # 1 Mbit/s bus worst case (`pvfc-hil busload triangle3 --one-bus`), beyond the 60 %
  # limit; on two buses the busier one carries two robots: 45 %, as seed_circle's.
  control_rate_hz: 500.0
# two CAN channels: robots 1 and 2 on `a`, robot 3 on `b` (Sync, Supervisor and
# PlantStatus on both; each robot's frames only on its own bus)
buses:
  - {name: a, robots: [1, 2]}
  - {name: b, robots: [3]}
object:
  mass_kg: 4.5
  inertia_kgm2: 0.0703125
  initial_pose: {x_m: 1.0, y_m: 1.0, phi_rad: 1.7}
  attachments_m:
    - [0.0, 0.25]
    - [-0.21650635094610965, -0.125]
    - [0.21650635094610965, -0.125]
robots:
  - {}
  - {}
  - {}
controller:
  load_share: null
  torque_share: null
# Safety goals: the lab robots and lane of seed_circle, a heavier team (plate 4.5 kg +
# three robots = 7.5 kg) with six braking wheels — the FTTI and the energy follow.
safety_goals:
  ftti_ms:
    limit: 140.0
    reason: >
      H1. One robot's drive held at the torque limit (0.5 N·m on both wheels: 33 N) pushes
      the 7.5 kg team at 4.4 m/s²: in 140 ms the object moves ½at² = 4.4 cm, inside the
      5 cm excursion goal (SG2).
  max_excursion_m:
    limit: 0.05
    reason: >
      H1. seed_circle's lane: ±5 cm around the 1 m circle for the plate's centre, so that the
      three 16 cm wide robots stay on the lab's track; 25 times the nominal tracking error.
  max_energy_J:
    limit: 0.7
    reason: >
      H2. The SAFE_STOP damping (0.01 N·m·s/rad on 6 wheels: 67 N·s/m) takes the 7.5 kg team
      from 0.7 J (0.43 m/s) to rest in M·v/67 = 4.9 cm, inside SG2's 5 cm.
  torque_limit_Nm:
    limit: 0.5
    reason: >
      H3. seed_circle's gear motors: rated peak output torque 0.5 N·m; above it the plastic
      gearbox strips.
