"""Exceptions of the controller firmware (python-can style tree).

``NodeError`` → ``NodeInitializationError``: the node cannot be built (bad
parameters, a bus that will not open). A running node never raises: it
latches a fault and stops its robot instead.
"""

from __future__ import annotations


class NodeError(Exception):
    """Base of every error raised by a controller node."""


class NodeInitializationError(NodeError):
    """The node cannot be built: bad parameters, a bus that will not open."""
