# The seeds' task on imperfect robots, without absolute localisation (issue 10 §5):
# seed_realistic less the pose sensor. Each robot dead-reckons from a start pose it
# believes 1 cm and 1° off the truth, with a model 10 % off; the robots' object estimates
# drift apart and they carry the rod by their own, inconsistent, beliefs.
#
# Judged: never unstable; the drift rate of the contour error (mm per metre travelled) is
# measured and reported (summary.json: contour_drift_mm_per_m), as the seeds describe.
#
# Measured (120 s, 11.0 m travelled, with seed_realistic's robots as built on μ = 0.6):
# converged, no stop; true contour RMS per 20 s window 8.7 / 24.1 / 11.8 / 7.7 / 22.9 mm
# (17 mm after the approach), its drift 0.61 mm per metre; the robots' object estimates
# drift from the truth at 10 mm per metre and disagree by 150 mm RMS (243 mm peak): robot
# 1's wheels differ by 0.2 % and its half-track is 1 % off, so its heading error grows to
# 0.13 rad RMS, while robot 2's stays at 0.013 rad. The rod's internal force stays at
# 0.054 N RMS: absorb mode and k = 5 keep the disagreement from becoming a fight.
extends: seed_realistic.yaml
name: seed_dead_reckoning
description: >
  seed_realistic without the pose sensor: dead reckoning from an imprecise start pose with
  a 10 % model error; judged on stability, the contour error's drift is reported.
robot_defaults:
  pose_sensor: null
metrics:
  # dead reckoning cannot meet seed_realistic's 10 mm: the contour and disagreement
  # criteria are off (reported, not judged); the seeds' windows are judged at 5 cm and
  # 0.1 rad — what a 1 cm / 1° start error allows — and stability always
  contour_rms_max_m: null
  disagreement_max_m: null
  radial_rms_max_m: 0.05
  phi_rms_max_rad: 0.1
