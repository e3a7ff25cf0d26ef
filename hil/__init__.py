"""The HIL side: the plant emulator and everything that runs, breaks, judges and shows a run.

Rooms (sub-packages, one job each; ``docs/architecture.md``): ``emulator``, ``run``, ``daemons``,
``analysis``, ``faults``, ``design``, ``cli``.
"""
