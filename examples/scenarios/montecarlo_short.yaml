# A Monte Carlo example that runs in seconds: circle_short (seed_circle on its contour, no
# push), 5 s, with the parameter errors of imperfect robots and up to two faults from 2.5 s
# on. `pvfc-hil montecarlo examples/scenarios/montecarlo_short.yaml --runs 40`.
extends: circle_short.yaml
name: montecarlo_short
description: >
  circle_short, 5 s, with sampled model errors, start-pose beliefs and wheel radii, and
  0-2 faults of any class between 2.5 s and 4 s.
duration_s: 5.0
uncertainty:
  parameters:
    # the firmware's model of masses and friction, ±5 % (1σ)
    - {key: controller.model_error.robot_mass_scale, dist: normal, mean: 1.0, std: 0.05}
    - {key: controller.model_error.object_mass_scale, dist: normal, mean: 1.0, std: 0.05}
    - {key: controller.model_error.friction_compensation, dist: uniform, low: 0.8, high: 1.0}
    # each robot placed by hand within ±5 mm, its wheels within ±0.5 % of nominal
    - {key: robots.*.start_belief.dx_m, dist: uniform, low: -0.005, high: 0.005}
    - {key: robots.*.as_built.wheel_radius_scale_right, dist: normal, mean: 1.0, std: 0.0025}
  faults:
    count: [0, 2]
    start_s: [2.5, 4.0]
    duration_s: [0.05, 1.5]
    severity: [0.0, 1.0]
