# The seeds' task on imperfect robots, without absolute localisation (issue 10 §5):
# seed_realistic less the pose sensor. Each robot dead-reckons from a start pose it
# believes 1 cm and 1° off the truth, with a model 10 % off; the robots' object estimates
# drift apart and they carry the rod by their own, inconsistent, beliefs.
#
# Judged: never unstable; the drift rate of the contour error (mm per metre travelled) is
# measured and reported (summary.json: contour_drift_mm_per_m), as the seeds describe.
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
