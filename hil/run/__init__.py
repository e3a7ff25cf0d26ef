"""Runs in one process: the lockstep ticker and ``run_lockstep``, the CAN recorder, bus opening."""
