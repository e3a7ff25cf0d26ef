"""The robot controller ECU as firmware (design: issue 2 item 4).

Inputs checked (E2E counter/CRC, timeouts, ranges) → the cooperative law of
``controller/`` once per tick → limits → encoded command and status frames.
"""

from firmware_model.errors import NodeError, NodeInitializationError, NodeOperationError
from firmware_model.faults import FaultFlag
from firmware_model.node import ControllerNode

__all__ = [
    "ControllerNode",
    "FaultFlag",
    "NodeError",
    "NodeInitializationError",
    "NodeOperationError",
]
