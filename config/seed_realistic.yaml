# The seeds' task on robots as built, not as designed (issue 10 §5).
#
# seed_circle's robots, rod, circle and push, with what a real rig has and the seeds'
# simulation had not: each robot's firmware believes it starts 1 cm and 1° away from
# where it stands, its model of masses, inertias and friction is 10 % off, and an
# absolute pose sensor (overhead camera / UWB: 30 Hz, 30 ms latency, σ = 5 mm and 0.5°)
# is fused with the odometry (EKF, the delayed fix corrects the state at its capture
# time). 120 s: 19 laps' worth of 6.3 m circles at 0.1 m/s is 12 m of travel.
#
# The robots as built (the plant's truth; the firmware keeps the nominal body): wheel
# radii and half-track off by up to 1 %, h by 1 mm, the joint encoder's zero off, the force
# sensor with a 0.1 N bias, 1 % scale error, 0.01 rad misalignment and a drifting zero,
# on a floor with μ = 0.6 (the wheels creep as they transmit force).
extends: seed_circle.yaml
name: seed_realistic
description: >
  The seeds' task on robots as built (radii, half-track, h, joint zero, force sensor errors)
  on a μ = 0.6 floor, with start-pose belief errors (1 cm, 1°), 10 % model errors and an
  absolute pose sensor fused with the odometry; 120 s, judged on the true contour error.
duration_s: 120.0

floor:
  friction_coefficient: 0.6      # a sealed concrete or vinyl floor under rubber tyres
  slip_speed_mps: 0.01           # as slippery: creep below 1 cm/s, sliding beyond
  gravity_mps2: 9.81

robot_defaults:
  body:
    # what a floor needs to be physical (as slippery): wheel spin inertia, and a castor
    # that carries the load (the load centre is 6 cm ahead of the axle)
    wheel_inertia_kgm2: 1.0e-4
    castor_x_m: 0.12
  pose_sensor:
    rate_hz: 30.0
    latency_ms: 30.0
    noise_std_m: 0.005
    noise_std_rad: 0.0087266      # 0.5°
    dropout_probability: 0.02     # an occasional occluded frame

robots:
  # start_belief: where each firmware believes it starts, relative to the truth: 1 cm and
  # 1° in different directions, so the two robots' object estimates start 2 cm / 2° apart.
  # as_built: each wheel's radius up to 1 % off (mostly common to both wheels: a tyre
  # batch; 0.2 % between them, which dead reckoning turns into 1.3 mrad/s of heading
  # drift at 0.1 m/s), the half-track 1 % off, h 1 mm off, the joint encoder's zero off
  # by 0.1° / 0.06°. force_sensor: the 0.1 N bias and modest gain, axis and drift errors
  # (the bias drifts by 0.12 N over the 120 s and wanders by σ = 0.02 N).
  - start_belief: {dx_m: 0.01, dy_m: 0.0, dheading_rad: 0.0174533}
    as_built:
      wheel_radius_scale_right: 1.01
      wheel_radius_scale_left: 1.008
      half_track_scale: 1.01
      joint_offset_error_m: 0.001
      joint_encoder_zero_rad: 0.0017
    force_sensor:
      bias_N: [0.1, 0.0]
      scale_error: 0.01
      misalignment_rad: 0.01
      bias_rate_N_per_s: [0.001, -0.0005]
      bias_walk_N_per_sqrt_s: 0.002
  - start_belief: {dx_m: 0.0, dy_m: -0.01, dheading_rad: -0.0174533}
    as_built:
      wheel_radius_scale_right: 0.992
      wheel_radius_scale_left: 0.99
      half_track_scale: 0.99
      joint_offset_error_m: -0.001
      joint_encoder_zero_rad: -0.001
    force_sensor:
      bias_N: [-0.07, 0.07]
      scale_error: -0.01
      misalignment_rad: -0.01
      bias_rate_N_per_s: [-0.0005, 0.001]
      bias_walk_N_per_sqrt_s: 0.002

controller:
  # Orientation with the torque authority imperfect robots need. The robots' object
  # estimates disagree (dead reckoning from a start heading 1° off rotates each robot's
  # believed path about its start: centimetres apart after half a lap), and PVFC turns
  # the disagreement into opposing tangential forces at the rod's ends — a torque pair.
  # The seeds' PD on the light rod (observer mode, I_o K_p = 0.11 N·m/rad) loses to it
  # and the rod flips (seed_dead_reckoning at 0.5° or 1° with k = 20, within 10 s);
  # absorb mode (I_eff = I_o + M_v Σ|s|² = 0.107 kg·m²) with K_p = 16 has 1.7 N·m/rad.
  rot_comp: absorb
  orientation:
    K_p: 16.0
    K_v: 8.0
    K_i: 8.0                     # s³ + 8s² + 16s + 8: poles −6.5, −0.76 ± 0.82j
    integral_limit_radps2: 0.5
  model_error:
    # the firmware's model is 10 % off the plant's truth, in both directions
    robot_mass_scale: 1.1
    robot_inertia_scale: 0.9
    object_mass_scale: 1.1
    object_inertia_scale: 0.9
    friction_compensation: 0.9    # 10 % of the wheel friction uncompensated
  traction:
    # traction control (as slippery): each wheel's torque beyond its friction capped at
    # η μ̂ N̂ r = 0.8 · 0.6 · 4.9 N · 0.03 m = 0.071 N·m (the motor's limit is 0.5 N·m)
    friction_coefficient: 0.6
    margin: 0.8
  localization:
    wheel_noise_m_sqrt: 0.01
    initial_position_std_m: 0.02  # the belief error (1 cm) at 2σ
    initial_heading_std_rad: 0.035 # 1° at 2σ
    gate_chi2: 21.1
    history_s: 0.3

# No push. seed_circle's (10, 0) N from 15 s to 20 s is 85 % of what the μ = 0.6 floor can
# oppose at all (each wheel μN = 2.9 N, the team 11.8 N, the castors none): holding it needs
# every tyre force lined up against it, while the orientation pair and the field ask for
# traction too. Measured with it (20 s runs): the wheels slide through 97-100 % of the push
# (0.14-0.68 m/s), the object is turned at 2 rad/s (the monitor's spin limit) at 15.4 s with
# the traction limit at η = 0.8, and with η = 0.9 a sliding wheel trips robot 2's odometry gate
# (SAFE_STOP at 15.28 s). slippery is the scenario of a push the floor cannot hold; this one
# judges tracking on an imperfect rig.
disturbances: []

field:
  # A softer pull toward the contour than seed_circle's k = 20 1/m. Robots whose object
  # estimates disagree by Δr ask for velocities that differ by β v₀ k Δr, and PVFC turns
  # that into forces against each other through the rod. Measured on seed_dead_reckoning
  # (120 s, estimates up to 8 cm apart): k = 20 swings the rod 1.9 rad off φ_d for 20 s
  # per lap (internal force 4.9 N RMS), k = 10 still ≈ 1 rad, k = 5 keeps |φ − φ_d| ≤ 0.12
  # rad (1.8 N RMS). With the pose sensor k = 5 still tracks to < 0.5 mm; the contour is
  # reached ≈ 10 s after the start (β v₀ k = 0.5 1/s), before the judged windows.
  k_per_m: 5.0

metrics:
  # issue 10's criteria: after the approach, the true contour RMS of every 20 s window
  # (push and recovery left out) ≤ 10 mm and the last ≤ 1.5 × the first; RMS |φ − φ_d|
  # ≤ 0.02 rad; the robots' object estimates ≤ 10 mm apart (RMS); no robot stops
  approach_s: 10.0
  contour_window_s: 20.0
  contour_rms_max_m: 0.01
  contour_growth_max: 1.5
  disagreement_max_m: 0.01
  require_no_stop: true
  radial_rms_max_m: 0.01
  phi_rms_max_rad: 0.02
