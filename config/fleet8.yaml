# Eight lab robots around one round plate, on four CAN buses at 500 Hz.
#
# The seeds' robots, task and push (seed_circle), with N = 8 and the default shares
# ρ_i = σ_i = 1/8 (they sum to 1). Attachment points every 45° on a circle of 0.35 m
# (their centroid is the plate's centre of mass, as design §4 requires).
#
# Why this plate: eight robots in observer mode feed the plate's angular
# acceleration back with loop gain g = M_v Σ|s_i|² / (I_o + M_v Σ|s_i|²)
# (design §5); Σ|s_i|² = 8 · 0.35² = 0.98 m², so with M_v = 1 kg the plate needs
# I_o ≳ 0.36 kg·m² to keep g at the 0.73 of triangle3 (seed_circle: 0.75), inside
# the stable region and under check-gains' margin (90 % of g_max ≈ 0.93 at 500 Hz).
# A uniform disc of radius 0.35 m and 6 kg: I_o = m R² / 2 = 0.3675 kg·m², g = 0.727.
# Its translation share per robot is M_v + ρ m = 1.75 kg, far below Ē = 5000 J.
#
# Why four buses: at 500 Hz one 1 Mbit/s bus carries two robots within 60 %
# worst case (`pvfc-hil busload`: 45 %; three would need 64 %); eight robots
# need four buses. Adjacent robots share a bus.
extends: seed_circle.yaml
name: fleet8
description: >
  Eight robots carry a 6 kg round plate (0.35 m) around the seeds' circle with the
  seeds' push, at 500 Hz on four 1 Mbit/s buses (two robots each).
seed: 8
object:
  mass_kg: 6.0
  inertia_kgm2: 0.3675              # uniform disc: m R² / 2, R = 0.35 m
  initial_pose: {x_m: 1.0, y_m: 1.0, phi_rad: 1.7}
  attachments_m:
    - [0.35, 0.0]
    - [0.2474873734152916, 0.2474873734152916]
    - [0.0, 0.35]
    - [-0.2474873734152916, 0.2474873734152916]
    - [-0.35, 0.0]
    - [-0.2474873734152916, -0.2474873734152916]
    - [0.0, -0.35]
    - [0.2474873734152916, -0.2474873734152916]
robots: [{}, {}, {}, {}, {}, {}, {}, {}]
controller:
  load_share: null                  # ρ_i = 1/8
  torque_share: null                # σ_i = 1/8
buses:
  - {name: a, robots: [1, 2]}
  - {name: b, robots: [3, 4]}
  - {name: c, robots: [5, 6]}
  - {name: d, robots: [7, 8]}
