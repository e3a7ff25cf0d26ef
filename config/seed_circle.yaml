# The seeds' simulation (Suh & Lee 2005, Table 1) as a HIL scenario.
#
# Values from Table 1 are marked [T1]. Every other value closes a gap of
# the seeds (design §5) by a documented choice, marked [gap].
name: seed_circle
description: >
  Two small lab robots carry a 0.4 m rod around a 1 m circle (CCW) with
  decentralized PVFC; a (10, 0) N push on the rod from 15 s to 20 s.
seed: 1
duration_s: 40.0

timing:
  # [gap] control rate. PVFC's rate is λ = 2γβĒ; a ZOH loop with one sample
  # of bus delay is unstable once λ·T_s ≳ 1. 500 Hz keeps the 2-robot bus at
  # ≈ 45 % worst-case load on 1 Mbit/s (issue 6: ≤ 60 %); 1 kHz would need ≈ 90 %.
  control_rate_hz: 500.0
  # [gap] RK4 of the plant at 2 × the control rate (1 kHz): the fastest
  # open-loop dynamics (castor, friction smoothing) have time constants ≥ 10 ms.
  plant_substeps: 2
  # One sample of transport delay, as on a real CAN loop: the command
  # computed from the sensors of tick k is applied from tick k+1.
  bus_delay_samples: 1

object:
  # [gap] rod plus payload 2 kg. Chosen so that the φ̈-compensation loop of
  # observer mode has gain g = M_v Σ|s|² / (I_o + M_v Σ|s|²) = 0.75, inside the
  # region found stable (design §5: 0.75 and 0.82 stable, 0.98 diverged).
  mass_kg: 2.0
  # [gap] uniform rod of length 2L = 0.4 m: I_o = m (2L)² / 12.
  inertia_kgm2: 0.0266666666667
  initial_pose:
    # [T1] lists both robots at (1, 1): a typo; we read it as the object centre.
    x_m: 1.0
    y_m: 1.0
    # [T1] φ = −1.7 in the seeds' clockwise convention = +1.7 rad counter-clockwise.
    phi_rad: 1.7
  # [T1] L = 0.2 m: s_1 = (−L, 0), s_2 = (L, 0).
  attachments_m: [[-0.2, 0.0], [0.2, 0.0]]

robot_defaults:
  body:
    # [gap] a small lab robot (≈ 1 kg, 16 cm wide). With M_v = 1 the minor
    # loop's delayed force feedback has μ = λ_max(Λ)/M_v = 1.0 (< 2, design §5).
    mass_kg: 1.0
    inertia_kgm2: 0.005          # about the centre of mass
    com_offset_m: 0.02           # centre of mass 2 cm ahead of the axle
    joint_offset_m: 0.10         # h: joint 10 cm ahead of the axle
    wheel_radius_m: 0.03
    half_track_m: 0.08
    castor_x_m: -0.08            # castor swivel 8 cm behind the axle
    castor_trail_m: 0.015
  friction:
    # [gap] small geared wheel motors. The controller compensates 95 % of it
    # (controller.model_error.friction_compensation), so the augmented energy
    # decays slowly, as in the seeds' Fig. 9. The uncompensated viscous part
    # drags the outer robot more than the inner one: a torque on the rod that
    # the seeds' orientation PD (K_p = 4 on I_o = 0.027 kg·m²) turns into a
    # steady φ error of ≈ 0.2 rad per mN·m; at these values ≈ 0.005 rad.
    viscous_Nms_per_rad: 0.0005
    coulomb_Nm: 0.002
    coulomb_smoothing_rad_s: 0.05
  motor:
    torque_limit_Nm: 0.5         # ≈ 17 N per wheel at r_w = 3 cm
    torque_rate_limit_Nm_per_s: 100.0
    watchdog_ms: 10.0            # torque off after 5 ticks without a valid command
  wheel_encoder:
    counts_per_rev: 327680       # 4096-line quadrature (×4) on the motor, 20:1 gearbox
  joint_encoder:
    # 20-bit absolute encoder. φ̇ comes from differencing ψ; a 16-bit encoder
    # makes ≈ 10 mm/s of velocity noise at 500 Hz, which PVFC turns into energy drift.
    counts_per_rev: 1048576
  force_sensor:
    range_N: 50.0
    resolution_N: 0.002          # the bus resolution (dbc: ForceX scale)
    noise_std_N: 0.01
  initial:
    heading_rad: 1.5707963267949  # [T1] θ_1 = θ_2 = π/2
    castor_rad: 0.0               # [T1] β_i = 0

robots:
  - {}
  - {}

controller:
  pvfc:
    E_bar_J: 5000.0              # [T1] Ē_i
    flywheel_inertia: 1.0        # [T1] M_fw,i
    flywheel_speed0: 10.0        # [T1] ẋ_fw,i(0): k = 50 J per robot, β = 0.1
    # [T1 says γ = 1] λ = 2γβĒ = 1000 1/s: unstable at 500 Hz and at 1 kHz with one
    # sample of delay (see seed_gamma1.yaml). γ = 0.1 gives λ = 100 1/s,
    # λ·T_s = 0.2: five times inside the delayed-loop bound.
    gamma: 0.1
  virtual_mass_kg: 1.0           # [design §5, seeds] M_v = 1
  rot_comp: observer             # [seeds] φ̈ from the observer
  observer_gain_per_s: 50.0      # [seeds] observer pole −50
  load_share: [0.5, 0.5]         # [seeds] ρ_i = 0.5
  torque_share: [0.5, 0.5]       # rod: σ_i = ½
  orientation:
    task: radial                 # [seeds] φ_d = atan2(y_o, x_o)
    K_p: 4.0                     # [T1]
    K_v: 4.0                     # [T1]
    # [issue 10] integral action: the seeds' PD leaves a steady φ error that grows with
    # speed (0.005 / 0.014 / 0.021 rad at 0.1 / 0.2 / 0.3 m/s: the outer robot's
    # uncompensated friction is a torque on the rod). K_i = 2 1/s³ puts the closed loop
    # s³ + 4s² + 4s + 2 at −2.84 and −0.58 ± 0.61j (settles in ≈ 7 s); the gain check
    # models it (gain margin 18 dB: too little gain destabilises a PID too).
    K_i: 2.0
    integral_limit_radps2: 0.5   # anti-windup clamp: ≈ 8× what 0.3 m/s needs
  internal_force:
    F_d_N: 0.0                   # [seeds] F_d = 0
    k_f: 0.0
  model_error:
    friction_compensation: 0.95
  safety:
    hold_cycles: 3
    fault_latching: true
    safe_stop_damping_Nms: 0.01

field:
  type: circle
  centre_m: [0.0, 0.0]
  radius_m: 1.0                  # [seeds] circle of radius 1 m about the origin
  speed: 1.0                     # unit-speed field: the object moves at β·1 m/s
  # [gap] k: near the contour the radial error decays at β·v₀·k = 2 1/s; from
  # (1, 1) the contour is reached at ≈ 6 s, well before the 15 s push.
  k_per_m: 20.0
  direction: ccw

disturbances:
  - start_s: 15.0                # [seeds] (10, 0) N from 15 s to 20 s
    end_s: 20.0
    force_N: [10.0, 0.0]

# Safety goals (ISO 26262 style; issue 12). Each limit carries its unit in its key
# and its reason: the hazard it comes from, with numbers. [gap] the seeds have no
# hazard analysis; the lab (lane, gear motors, bumpers) is this project's choice.
# `pvfc-hil check-safety` derives every fault path's worst-case detection + reaction
# time and compares it with the FTTI; `pvfc-hil campaign` judges every fault run
# against all four. The hazards of this team: the rod is rigid, so a robot that
# stops, coasts or drives a stale command while its partner drives drags the rod
# off its path (H1); a team too fast to stop inside its lane (H2); a drive beyond its
# rating breaks its gear (H3).
safety_goals:
  ftti_ms:
    limit: 100.0
    reason: >
      H1. Worst credible fault: one robot's drive keeps a held or stale command at the
      torque limit (SG4, 0.5 N·m on both wheels: F = 2τ/r_w = 33 N) on the 4 kg team
      (rod 2 kg, robots 1 kg each): a = 8.3 m/s², so in 100 ms the object moves
      ½at² = 4.2 cm, inside the 5 cm excursion goal (SG2).
  max_excursion_m:
    limit: 0.05
    reason: >
      H1. The lab marks a lane of ±5 cm around the 1 m circle for the rod's centre, so that
      the two 16 cm wide robots stay on a 0.5 m wide track clear of the lab's fixtures; 5 cm
      is 25 times the nominal tracking error (metrics.radial_rms_max_m = 2 mm).
  max_energy_J:
    limit: 0.5
    reason: >
      H2. Once the drives are safe, the SAFE_STOP damping (c = 0.01 N·m·s/rad on 4 wheels:
      4c/r_w² = 44 N·s/m) must bring the team to rest inside the excursion goal: from 0.5 J
      (the 4 kg team at 0.5 m/s, five times its task speed) that takes M·v/44 = 4.5 cm,
      inside SG2's 5 cm.
  torque_limit_Nm:
    limit: 0.5
    reason: >
      H3. The gear motors' rated peak output torque is 0.5 N·m (≈ 17 N per wheel at
      r_w = 3 cm); above it the plastic gearbox strips. The drives clamp at it
      (motor.torque_limit_Nm) and the firmware's limiter never commands more.
