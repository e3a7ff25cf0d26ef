"""Checks of a design before it runs: CAN timing and bus load, gain check, gain sweeps."""
