"""The value tables of the bus contract as ``IntEnum``s (the DBC's ``VAL_`` lines).

Every node compares decoded values with these names, never with bare numbers.
``tests/contract/test_dbc_values.py`` checks each enum against the value table
the DBC declares for its signal, so the two cannot drift apart.
"""

from __future__ import annotations

import enum

from dbc._spec import MessageKind


class NodeState(enum.IntEnum):
    """``R{i}_Status.State``: a controller node's state, INIT → READY → RUN → SAFE_STOP / FAULT."""

    INIT = 0  # waiting for valid sensor streams; motors off
    READY = 1  # sensors valid, estimator running, waiting for RUN; motors off
    RUN = 2  # control law active
    SAFE_STOP = 3  # wheel torques that only dissipate energy (τ = −c ω)
    FAULT = 4  # motors off; latched until RESET when configured so


#: States in which the firmware has stopped its robot (it no longer follows the task).
STOPPED_STATES = frozenset({NodeState.SAFE_STOP, NodeState.FAULT})


class SupervisorCommand(enum.IntEnum):
    """``Supervisor.Command``: the requested team mode (state-based, repeated)."""

    IDLE = 0
    RUN = 1
    STOP = 2
    ESTOP = 3
    RESET = 4


class MotorMode(enum.IntEnum):
    """``R{i}_MotorCmd.Mode``."""

    OFF = 0
    TORQUE = 1


class PlantState(enum.IntEnum):
    """``PlantStatus.State``: the plant emulator's state."""

    INIT = 0
    RUN = 1
    STOPPED = 2
    ESTOP = 3


#: (message kind, signal) → the enum of its value table, for the contract test.
VALUE_TABLES: dict[tuple[MessageKind, str], type[enum.IntEnum]] = {
    (MessageKind.STATUS, "State"): NodeState,
    (MessageKind.SUPERVISOR, "Command"): SupervisorCommand,
    (MessageKind.MOTOR_CMD, "Mode"): MotorMode,
    (MessageKind.PLANT_STATUS, "State"): PlantState,
}
