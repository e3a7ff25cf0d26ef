# The seeds' γ = 1 as published, at 1 kHz with one sample of bus delay.
#
# PVFC's rate is λ = 2γβĒ = 2 · 1 · 0.1 · 5000 = 1000 1/s, so λ·T_s = 1 at
# 1 kHz: on the delayed-loop stability bound (and past it once the velocity
# estimate's half-sample lag counts). This scenario exists to show that:
# `pvfc-hil run seed_gamma1` ends with the verdict "unstable" (not a crash),
# and `pvfc-hil check-gains seed_gamma1` flags the PVFC loop (CI expects it to).
# With the firmware's passivity guard (`--guard rotation`, controller.guard) the
# same gains are passive and converge; check-gains then checks the guarded loop.
#
# Safety goals: seed_circle's (same robots, lane and task). The sampled PVFC loop is
# unstable here, not the fault paths: check-safety passes at 1 kHz, check-gains fails.
extends: seed_circle.yaml
name: seed_gamma1
description: >
  The seeds' scenario with their γ = 1 at 1 kHz and one sample of delay: diverges.
duration_s: 5.0
timing:
  control_rate_hz: 1000.0
  plant_substeps: 1
controller:
  pvfc:
    gamma: 1.0
disturbances: []
