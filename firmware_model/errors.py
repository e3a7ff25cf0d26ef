"""Exceptions of the controller firmware (python-can style tree).

``NodeError`` → ``NodeInitializationError`` (the node cannot be built: bad
parameters, a bus that will not open) and ``NodeOperationError`` (a running
daemon cannot go on: its CAN interface went down, ``firmware_model.bus.BusDownError``).
The node itself never raises while running: it latches a fault and stops its robot.
"""

from __future__ import annotations


class NodeError(Exception):
    """Base of every error raised by a controller node."""


class NodeInitializationError(NodeError):
    """The node cannot be built: bad parameters, a bus that will not open."""


class NodeOperationError(NodeError):
    """A running daemon met a condition it cannot continue from (its bus went away)."""
