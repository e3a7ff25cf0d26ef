# Two 10 kg AGVs carrying a 1.5 m, 8 kg beam around a 2 m circle.
#
# Heavy robots break both choices the seeds could make with 1 kg robots
# (design §5):
# * force feedback of the minor loop: μ = λ_max(Λ)/M_v with
#   Λ = diag(m_r, (I_r + m_r a²)/h²) = diag(10, 23.3) kg needs M_v ≳ 12 kg;
#   M_v = 30 kg gives μ = 0.78.
# * φ̈ compensation (observer mode): g = M_v Σ|s|² / (I_o + M_v Σ|s|²)
#   = 33.75 / 35.25 = 0.96 for this light beam — the rod spins up. absorb
#   mode has no such loop, so it is the mode shipped here.
name: agv_heavy
description: >
  Two 10 kg AGVs, 8 kg beam, M_v = 30 kg, absorb mode, 2 m circle, push (20, 0) N.
seed: 3
duration_s: 40.0

timing:
  control_rate_hz: 500.0
  plant_substeps: 2
  bus_delay_samples: 1

object:
  mass_kg: 8.0
  inertia_kgm2: 1.5                 # uniform beam 1.5 m: m (2L)² / 12
  initial_pose: {x_m: 2.4, y_m: 0.8, phi_rad: 1.2}
  attachments_m: [[-0.75, 0.0], [0.75, 0.0]]

robot_defaults:
  body:
    mass_kg: 10.0
    inertia_kgm2: 0.5
    com_offset_m: 0.05
    joint_offset_m: 0.15
    wheel_radius_m: 0.08
    half_track_m: 0.25
    castor_x_m: -0.3
    castor_trail_m: 0.04
  friction:
    viscous_Nms_per_rad: 0.002
    coulomb_Nm: 0.01
  motor:
    torque_limit_Nm: 6.0            # within the bus range ±6.55 N·m
    torque_rate_limit_Nm_per_s: 1000.0
    watchdog_ms: 10.0
  force_sensor:
    range_N: 60.0
    resolution_N: 0.002
    noise_std_N: 0.02
  initial:
    heading_rad: 1.5707963267949

robots:
  - {}
  - {}

controller:
  pvfc:
    E_bar_J: 5000.0
    flywheel_inertia: 1.0
    flywheel_speed0: 20.0           # k = 200 J per robot: β = 0.2, object speed 0.2 m/s
    gamma: 0.05                     # λ = 2γβĒ = 100 1/s, λ·T_s = 0.2
  virtual_mass_kg: 30.0
  rot_comp: absorb
  observer_gain_per_s: 50.0
  # K_i: integral action against the friction torque at speed (issue 10 §4; see seed_circle)
  orientation: {task: radial, K_p: 4.0, K_v: 4.0, K_i: 2.0, integral_limit_radps2: 0.5}
  model_error:
    friction_compensation: 0.95
  safety:
    safe_stop_damping_Nms: 0.5

field:
  type: circle
  centre_m: [0.0, 0.0]
  radius_m: 2.0
  speed: 1.0
  k_per_m: 10.0                     # β v₀ k = 2 1/s near the contour
  direction: ccw

disturbances:
  - {start_s: 15.0, end_s: 20.0, force_N: [20.0, 0.0]}

# Safety goals (ISO 26262 style; issue 12). [gap] a fenced workshop cell: nobody inside
# while the team runs; the hazards are the beam leaving its aisle (H1), a team too fast
# to stop inside it (H2) and a drive beyond its rating (H3).
safety_goals:
  ftti_ms:
    limit: 150.0
    reason: >
      H1. One AGV's drive held at its torque limit (6 N·m on both wheels: F = 2τ/r_w =
      150 N) pushes the 28 kg team (beam 8 kg, AGVs 10 kg each) at 5.4 m/s²: in 150 ms
      the beam moves ½at² = 6 cm, inside the 10 cm excursion goal (SG2).
  max_excursion_m:
    limit: 0.10
    reason: >
      H1. The cell's aisle leaves ±10 cm around the 2 m circle for the beam's centre
      (AGVs 0.5 m wide, 1.5 m beam, fences 0.5 m from the track); 10 cm is 50 times the
      nominal tracking error (metrics.radial_rms_max_m = 2 mm).
  max_energy_J:
    limit: 15.0
    reason: >
      H2. The SAFE_STOP damping (0.5 N·m·s/rad on 4 wheels: 4c/r_w² = 312 N·s/m) takes the
      28 kg team from 15 J (1.0 m/s, five times its task speed) to rest in M·v/312 = 9.3 cm,
      inside SG2's 10 cm.
  torque_limit_Nm:
    limit: 6.0
    reason: >
      H3. The AGVs' hub motors are rated 6 N·m peak (the bus carries ±6.55 N·m); above it
      the motor's thermal and gear ratings are exceeded.
