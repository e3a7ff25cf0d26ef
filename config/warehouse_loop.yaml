# The seeds' team on a warehouse loop: a 4 m × 2 m rounded rectangle (issue 16).
#
# Everything about the robots, the rod and the controller is seed_circle's; what
# changes is the task. The path is two 3 m and two 1 m straights joined by
# quarter arcs of 0.5 m (perimeter 11.14 m, a lap in ≈ 111 s at 0.1 m/s); the
# rod is carried along the path (orientation task `tangent`), as down an
# aisle. The object starts 0.25 m outside the bottom straight, heading along
# it; the seeds' push of (10, 0) N from 15 s to 20 s then acts while the object
# is on that straight, along the motion (x ≈ 0.3 → 0.9 m; the corner starts at
# x = 1.5 m).
#
# The curvature jumps from 0 to 1/r = 2 1/m where a straight meets an arc; the
# field is continuous there, its Jacobian jumps (PVFC's feed-forward of the
# field's turning steps from 0 to β²v₀²κ = 0.02 m/s² of centripetal
# acceleration). `check-gains` reports the path's largest curvature against
# the loops it bounds (the field's rate against PVFC's, the tangent task's turn
# rate against the orientation loop and the monitor's spin limit).
extends: seed_circle.yaml
name: warehouse_loop
description: >
  Two lab robots carry a 0.4 m rod around a 4 m × 2 m rounded rectangle (CCW), the
  rod along the path; a (10, 0) N push along the motion on the bottom straight, 15–20 s.

object:
  initial_pose:
    x_m: -1.2
    y_m: -1.25                   # 0.25 m outside the bottom straight (y = −1 m)
    phi_rad: 0.0                 # the rod along the straight
robot_defaults:
  initial:
    heading_rad: 0.0             # both robots along the travel (+x on the bottom straight)

controller:
  orientation:
    task: tangent                # the object's x-axis along the path's tangent
    phi_rad: 0.0                 # no offset: robot 2 (s = (L, 0)) leads
    K_p: 4.0                     # the seeds' gains
    K_v: 4.0

field:
  type: rounded_rectangle
  centre_m: [0.0, 0.0]
  size_m: [4.0, 2.0]
  corner_radius_m: 0.5
  speed: 1.0
  # as the seeds' circle: near the path the offset decays at β v₀ k = 2 1/s
  k_per_m: 20.0
  direction: ccw

disturbances:
  - start_s: 15.0                # the seeds' push, on the bottom straight, along the motion
    end_s: 20.0
    force_N: [10.0, 0.0]
