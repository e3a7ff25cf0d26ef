"""Project-wide test fixtures.

* Every test fails if it leaves a python-can virtual bus open (python-can's
  own test suite does the same for its buses).
* ``vcan0``: the SocketCAN interface, or a skip that says why it is absent.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import can.interfaces.virtual as virtual_can
import pytest


def _open_virtual_buses() -> dict[str, int]:
    return {str(ch): len(queues) for ch, queues in virtual_can.channels.items() if queues}


@pytest.fixture(autouse=True)
def _no_leaked_bus() -> Iterator[None]:
    before = _open_virtual_buses()
    yield
    after = _open_virtual_buses()
    leaked = {ch: n - before.get(ch, 0) for ch, n in after.items() if n > before.get(ch, 0)}
    if leaked:
        for ch in leaked:  # do not let one leak cascade into every later test
            virtual_can.channels.pop(ch, None)
        pytest.fail(f"test left python-can virtual buses open (channel: count): {leaked}")


def socketcan_absent_reason(channel: str = "vcan0") -> str | None:
    """Why SocketCAN ``channel`` cannot be used here, or ``None`` if it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (not Linux?)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as e:
        return f"the kernel has no SocketCAN (CONFIG_CAN off?): {e.strerror}"
    try:
        if not Path(f"/sys/class/net/{channel}").exists():
            return (
                f"no {channel} interface (modprobe vcan; ip link add dev {channel} type vcan; "
                f"ip link set up {channel})"
            )
        s.bind((channel,))
    except OSError as e:
        return f"cannot bind {channel}: {e.strerror}"
    finally:
        s.close()
    return None


@pytest.fixture
def vcan0() -> str:
    """The SocketCAN channel for marked tests (``PVFC_VCAN`` overrides the name)."""
    channel = os.environ.get("PVFC_VCAN", "vcan0")
    reason = socketcan_absent_reason(channel)
    if reason is not None:
        pytest.skip(f"SocketCAN test skipped: {reason}")
    return channel
