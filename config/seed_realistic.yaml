# The seeds' task on robots as built, not as designed (issue 10 §5).
#
# seed_circle's robots, rod, circle and push, with what a real rig has and the seeds'
# simulation had not: each robot's firmware believes it starts 1 cm and 1° away from
# where it stands, its model of masses, inertias and friction is 10 % off, and an
# absolute pose sensor (overhead camera / UWB: 30 Hz, 30 ms latency, σ = 5 mm and 0.5°)
# is fused with the odometry (EKF, the delayed fix corrects the state at its capture
# time). 120 s: 19 laps' worth of 6.3 m circles at 0.1 m/s is 12 m of travel.
#
# The as-built calibration errors of the plant (wheel radii and half-track off by up to
# 1 %, h by 1 mm) and the force sensor bias of 0.1 N are issue 10 part A's keys; they are
# added here when both parts are merged.
extends: seed_circle.yaml
name: seed_realistic
description: >
  The seeds' task with start-pose belief errors (1 cm, 1°), 10 % model errors and an
  absolute pose sensor fused with the odometry; 120 s, judged on the true contour error.
duration_s: 120.0

robot_defaults:
  pose_sensor:
    rate_hz: 30.0
    latency_ms: 30.0
    noise_std_m: 0.005
    noise_std_rad: 0.0087266      # 0.5°
    dropout_probability: 0.02     # an occasional occluded frame

robots:
  # where each firmware believes it starts, relative to the truth: 1 cm and 1° in
  # different directions, so the two robots' object estimates start 2 cm / 2° apart
  - start_belief: {dx_m: 0.01, dy_m: 0.0, dheading_rad: 0.0174533}
  - start_belief: {dx_m: 0.0, dy_m: -0.01, dheading_rad: -0.0174533}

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
  localization:
    wheel_noise_m_sqrt: 0.01
    initial_position_std_m: 0.02  # the belief error (1 cm) at 2σ
    initial_heading_std_rad: 0.035 # 1° at 2σ
    gate_chi2: 21.1
    history_s: 0.3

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
