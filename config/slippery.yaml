# The seeds' task on a slippery floor (issue 10 §5): μ = 0.2, wheels that slip.
#
# Everything else is seed_circle's, except what a floor needs to be physical:
# wheel spin inertia, and a castor that carries the load (the seeds' robots have
# their load 6 cm ahead of the axle and the castor behind it: on a real floor
# they would tip onto their noses).
#
# Traction: each robot weighs 1 kg and carries half the 2 kg rod, 19.6 N; with the
# castor 12 cm ahead and the load centre 6 cm ahead, the castor takes half and each
# drive wheel 4.9 N, so a wheel holds at most μN = 0.98 N and the team 3.9 N. The
# seeds' (10, 0) N push is 2.5 times that: the wheels slide during the push (see
# summary.json "slip", the console table and slip.png), while cruising at 0.1 m/s
# needs a few hundredths of it.
extends: seed_circle.yaml
name: slippery
description: >
  seed_circle on a floor with μ = 0.2: the wheels slip, and slide during the push.

floor:
  friction_coefficient: 0.2      # a polished or dusty floor under hard plastic tyres
  # v_s: the contact creeps like a damper of μN/v_s ≈ 98 N·s/m below 1 cm/s and slides
  # beyond it (friction 71 % of μN at v_s). The plant sub-divides its RK4 step for
  # the stiffness this makes (docs: hil/emulator/plant.py; here 4 steps per period).
  slip_speed_mps: 0.01
  gravity_mps2: 9.81

robot_defaults:
  body:
    # [gap] the seeds give no wheel data. A 3 cm wheel (≈ 2e-5 kg·m²) and a small
    # motor's rotor through the 20:1 gearbox (≈ 2e-7 kg·m² × 400): 1e-4 kg·m².
    wheel_inertia_kgm2: 1.0e-4
    # a front castor, 12 cm ahead of the axle (beyond the joint at h = 10 cm)
    castor_x_m: 0.12

controller:
  pvfc:
    # The seeds' start transient asks for ≈ 10 m/s² (PVFC's rate λ = 2γβĒ = 100 1/s
    # brings the object to 0.1 m/s in ≈ 10 ms): 10 times what μ = 0.2 can give, so with
    # seed_circle's γ = 0.1 the wheels spin up to 8 m/s within 70 ms and the odometry
    # gate stops the team. γ = 0.003 (λ = 3 1/s) asks for ≈ 0.3 m/s² — 2 N for the
    # team against 3.9 N of traction: the approach rolls, the push slides.
    gamma: 0.003
  safety:
    # A wheel spinning up on a slippery floor is not a frozen or jumping encoder: the
    # gate's 15 m/s² (seed_circle) trips at the start transient, where a wheel that
    # loses grip accelerates its rim at (τ − μN r) r / J_w ≈ 100 m/s². 200 m/s² is
    # 0.4 m/s in one 2 ms period: still far below a counter that jumps.
    odometry_gate_mps2: 200.0

field:
  # A softer pull toward the contour than seed_circle's k = 20 1/m, because λ is now
  # small: PVFC's check treats the field as constant, which needs the field's own rate
  # along the motion, ν = β v₀ √(κ² + k²), well below λ (check-gains' `path` row, 25 %).
  # With k = 20, ν = 2.0 1/s is 67 % of λ = 3 1/s (the object lags its field and the
  # approach has not settled by the push); k = 5 gives ν = 0.51 1/s (17 %), as
  # seed_realistic. The contour then pulls in at β v₀ k = 0.5 1/s: from (1, 1), 0.41 m
  # off, it is within 2 mm after ≈ 11 s, before the push at 15 s.
  k_per_m: 5.0

metrics:
  # The monitor's passivity check evaluates each robot's augmented energy at the TRUE
  # object velocity; a robot that dead-reckons on spinning wheels is passive only with
  # respect to what it believes, so the check (5 % in seed_circle) trips at the start
  # transient's wheel spin. It stays on against real divergence, at 10× the start energy.
  unstable_energy_frac: 10.0
