"""The world: plant physics, emulated devices, the plant node and the team supervisor.

Nothing here imports ``controller`` or ``firmware_model``: the emulator knows the robots only
as the bus and the DBC describe them.
"""
