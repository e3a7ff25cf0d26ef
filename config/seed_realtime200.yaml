# The seeds' scenario for a realtime run at 200 Hz: plant and controllers in
# separate processes, each on its own fixed-rate loop (pvfc-hil launch
# --mode realtime). Only the control rate and γ differ from seed_circle.
#
# Why γ changes. In lockstep every command acts exactly one sample after the
# sensors it answers (bus_delay_samples = 1). With free-running loops the
# delay varies: the sensor frame waits up to one controller period before it
# is read, the command up to one plant period before it is applied, so the
# loop sees d = 1..3 samples of delay (3 when a frame misses its period by
# jitter). PVFC's velocity loop is then x_{k+1} = x_k − λT_s·x_{k−d}, stable
# only for λT_s < 2·sin(π / (2(2d + 1))): 1 for d = 1, 0.618 for d = 2,
# 0.445 for d = 3. seed_circle's γ = 0.1 gives λ = 2γβĒ = 100 1/s, λT_s =
# 0.5 at 200 Hz: inside the bound for d ≤ 2 but not for d = 3 (an in-process
# lockstep run with bus_delay_samples = 3 goes unstable, with 2 it converges).
# γ = 0.025 gives λ = 25 1/s, λT_s = 0.125: 3.6× inside the d = 3 bound, about
# seed_circle's own margin (λT_s = 0.2 against the d = 1 bound of 1). The
# velocity loop's time constant 1/λ = 40 ms stays far below the 6 s approach.
#
# Why the hold budgets grow. A controller and the plant talk through
# python-can-remote (a websocket) on a shared 2-core machine, where a process
# is now and then descheduled for 20–60 ms. seed_circle's budgets (odometry
# held 3 ticks = 15 ms at 200 Hz, motor watchdog 10 ms) would turn every such
# stall into a safe stop. Here a stream may be held 20 ticks (100 ms) and the
# motor driver keeps its last command for 100 ms, still well inside the
# supervisor's 300 ms heartbeat timeout; a plant silent for longer still stops
# the robots (PLANT_TIMEOUT, odometry timeout, motor watchdog).
# The team supervisor still stops the team when a robot's status is silent for 60 ms
# (three 20 ms periods, from the DBC): `launch` runs the python-can-remote bridge at the
# loops' SCHED_FIFO priority, so the loops cannot starve the process that carries their
# frames (at SCHED_OTHER it delayed status frames sent on time past that budget).
#
# Safety goals: seed_circle's (same robots, lane, speed: the hazard does not change with
# the control rate). The 100 ms hold budgets above break them: `pvfc-hil check-safety
# seed_realtime200` fails SG1 (every drive safe only 138 ms after a sensor stream is lost,
# 173 ms after the force sensor freezes, 159 ms after the commands are lost; FTTI 100 ms) and SG3 (a command held for 100 ms at the
# torque limit can inject several J). It is the expected failure of CI's check-safety loop:
# a shared PC's 20–60 ms stalls are tolerated here at the price of safety. A real rig runs
# seed_circle's budgets on a real-time OS.
extends: seed_circle.yaml
name: seed_realtime200
description: >
  seed_circle at 200 Hz with γ = 0.025, for free-running (realtime) loops
  whose bus delay varies between one and three samples.
duration_s: 20.0
timing:
  control_rate_hz: 200.0
  # RK4 of the plant at 1 kHz, as in seed_circle.
  plant_substeps: 5
robot_defaults:
  motor:
    watchdog_ms: 100.0
controller:
  pvfc:
    gamma: 0.025
  safety:
    hold_cycles: 20
