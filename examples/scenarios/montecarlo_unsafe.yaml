# Deliberately unsafe, to show shrinking: montecarlo_short with a hold budget of 100 DBC
# cycles (200 ms at 500 Hz: twice the 100 ms FTTI) and only stream losses, frozen sensors
# and command losses sampled, several at a time. A lost odometry stream is then held for
# 200 ms, so any such fault longer than the FTTI misses SG1.
extends: montecarlo_short.yaml
name: montecarlo_unsafe
description: >
  montecarlo_short with hold_cycles = 100 (200 ms, far beyond the 100 ms FTTI) and 1-3
  stream losses / freezes / command losses per run.
controller:
  safety:
    hold_cycles: 100
uncertainty:
  faults:
    count: [1, 3]
    kinds: [stream_loss, drop, delay]
    start_s: [2.5, 3.5]
    duration_s: [0.3, 1.2]
    severity: [0.3, 1.0]
