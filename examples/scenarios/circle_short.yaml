# The seeds' task, shortened for worked examples that run in CI: the object starts on the
# contour (centre (1, 0), rod radial) instead of 0.41 m off it, so a run of a few seconds
# is already in steady state; no push. Criteria as in seed_circle, over 2 s windows.
extends: seed_circle
name: circle_short
description: >
  seed_circle started on its contour (centre (1, 0), rod radial), 4 s long, no push.
duration_s: 4.0
object:
  initial_pose: {x_m: 1.0, y_m: 0.0, phi_rad: 0.0}
disturbances: []
metrics:
  steady_window_s: 2.0
  recovery_s: 2.0
