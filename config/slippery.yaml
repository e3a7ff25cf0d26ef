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
#
# The seeds' push (10 N for 5 s) cannot be come through on this floor by any firmware:
# the castors take no horizontal force, so the floor opposes at most 3.9 N and the 4 kg
# team (robots and rod) accelerates at ≥ (10 − 3.9) / 4 = 1.5 m/s² for 5 s: ≥ 7.6 m/s and
# ≥ 19 m during the push, 30 m more to stop. Measured: the seeds' firmware chatters its
# wheel torques and is judged unstable at 15.4 s (the wheels spin up to 13 m/s under
# 0.29 N·m, 10 × what the floor takes); with traction control (below) the wheels stay
# with the ground and the team is carried past the monitor's 5 m/s at 18.1 s, as physics
# demands (≥ 5 m/s by 18.4 s at the latest). So the push here is the seeds' 10 N as a
# 0.2 s shove (an impulse of 2 N·s; the team ≥ 0.3 m/s faster, ≈ 8 cm carried): the
# wheels slide, and the team must come through it.
extends: seed_circle.yaml
name: slippery
description: >
  seed_circle on a floor with μ = 0.2 and traction control: the wheels slip, and slide
  under a 10 N shove; judged on coming through it.

disturbances:
  - start_s: 15.0                # the seeds' (10, 0) N, for 0.2 s instead of 5 s (above)
    end_s: 15.2
    force_N: [10.0, 0.0]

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
  traction:
    # The firmware caps each wheel's torque at what the floor takes (traction control):
    # |τ − τ_fric(Ω̂)| ≤ η μ̂ N̂ r = 0.8 · 0.2 · 4.9 N · 0.03 m = 0.024 N·m, from its own
    # model of the robot (the motor's own limit, 0.5 N·m, is 17 × the floor's 0.029 N·m).
    # A wheel then cannot spin itself up: the floor's friction beyond the creep exceeds
    # the drive torque, so a slipping wheel re-grips.
    friction_coefficient: 0.2
    margin: 0.8

field:
  # A softer pull toward the contour than seed_circle's k = 20 1/m, because λ is now
  # small: PVFC's check treats the field as constant, which needs the field's own rate
  # along the motion, ν = β v₀ √(κ² + k²), well below λ (check-gains' `path` row, 25 %).
  # With k = 20, ν = 2.0 1/s is 67 % of λ = 3 1/s (the object lags its field and the
  # approach has not settled by the push); k = 5 gives ν = 0.51 1/s (17 %), as
  # seed_realistic. The contour then pulls in at β v₀ k = 0.5 1/s: from (1, 1), 0.41 m
  # off, the firmware's estimate is within 2 mm of it after ≈ 11 s, before the push.
  k_per_m: 5.0

metrics:
  # What is judged. Wheel encoders count wheel spin, so what the floor does without the
  # wheels turning is invisible to dead reckoning: the start transient's creep (the
  # robots turn 80° in place, their wheels creeping at 3-4 mm/s) leaves each firmware's
  # heading 0.015 rad off (16 mm of true contour error at 1 m, measured before the push),
  # and the shove slides the chassis sideways and turns it by 0.09 rad that no wheel
  # counted (63 mm after it). Each firmware keeps its own estimate within 2-5 mm (RMS) of
  # the contour (they disagree by 19 mm); the truth is judged against these bounds of dead
  # reckoning on this floor, and the team must come through: never unstable, no robot
  # stopped. PVFC's rate λ = 3 1/s (the traction-fitted γ) leaves
  # the uncompensated friction a 2.5 % speed lag, judged at 4 %.
  radial_rms_max_m: 0.08
  speed_tol: 0.04
  require_no_stop: true
  # The instability monitor and the odometry gate are seed_circle's (passivity at 5 % of
  # the start energy, 15 m/s² of unexplained rim acceleration): with traction control no
  # wheel spins up, so neither needs the allowances it had before (10× and 200 m/s²).
