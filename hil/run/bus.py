"""Fresh virtual channels, so concurrent runs in one process never share a bus.

The in-process ``virtual`` interface is the default test backend: every bus
opened on the same channel name sees every other one's frames, in order.
Buses are opened by :func:`firmware_model.bus.open_bus`, the one place that
knows how (timestamps kept, kernel filters only where they act before ``recv``).
"""

from __future__ import annotations

import itertools
import os

_channels = itertools.count()


def unique_virtual_channel(prefix: str = "pvfc-hil") -> str:
    """A fresh virtual channel name, so concurrent runs in one process never mix."""
    return f"{prefix}-{os.getpid()}-{next(_channels)}"
