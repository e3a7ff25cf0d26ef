# circle_short with the seeds' (10, 0) N push on the object, at 4-6 s instead of 15-20 s,
# and the window after it: 10 s in all.
extends: circle_short.yaml
name: push_short
description: >
  seed_circle started on its contour, 10 s long, with the (10, 0) N push from 4 s to 6 s.
duration_s: 10.0
disturbances:
  - {start_s: 4.0, end_s: 6.0, force_N: [10.0, 0.0]}
