"""A CAN interface that goes down under a running daemon (no SocketCAN needed).

SocketCAN says so with ENETDOWN on the next send or receive (python-can raises
``CanOperationError`` with that errno). The real thing, ``ip link set vcan0 down``
under ``pvfc-hil launch``, is in ``test_socketcan.py``; here a bus that fails the
same way checks each piece on this kernel.
"""

from __future__ import annotations

import errno
import json
import threading
from pathlib import Path
from typing import Any

import can
import pytest
from test_daemons_common import short_seed

import dbc
from firmware_model.bus import BusDownError, BusPort, is_bus_down, open_bus
from firmware_model.daemon import ControllerDaemon, ControllerOptions
from hil.cli.main import main
from hil.daemons.launch import EXIT_BUS_DOWN, EXIT_DAEMON_DIED, Launch
from hil.daemons.plant import PlantDaemon, PlantOptions
from hil.run.bus import unique_virtual_channel

DOWN = can.CanOperationError("Error receiving: Network is down", errno.ENETDOWN)


class GoesDown(can.BusABC):
    """A virtual bus whose receives fail with ENETDOWN after ``after`` frames."""

    def __init__(self, inner: can.BusABC, after: int) -> None:
        self.inner = inner
        self.after = after
        self.received = 0
        self.channel_info = "socketcan channel 'vcan9'"
        super().__init__(channel="vcan9")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.received >= self.after:
            raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.received >= self.after:
            raise DOWN
        msg = self.inner.recv(timeout)
        if msg is not None:
            self.received += 1
        return msg, False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def test_bus_down_is_recognised_by_errno_through_python_cans_wrapping() -> None:
    assert is_bus_down(DOWN)
    assert is_bus_down(OSError(errno.ENODEV, "No such device"))
    wrapped = can.CanOperationError("Failed to transmit")
    wrapped.__cause__ = OSError(errno.ENETDOWN, "Network is down")
    assert is_bus_down(wrapped)
    assert not is_bus_down(can.CanOperationError("Transmit buffer full"))
    assert not is_bus_down(OSError(errno.ENOBUFS, "No buffer space available"))


def test_port_counts_failed_sends_then_every_receive_raises() -> None:
    ch = unique_virtual_channel("down")
    with open_bus("virtual", ch) as inner:
        bus = GoesDown(inner, after=0)
        sent: list[can.Message] = []
        port = BusPort(bus, "r1", sent.append, lambda _s: None)
        port.send([can.Message(arbitration_id=0x201, data=b"\x00")] * 2)  # never raises
        assert port.send_errors == 2 and not sent
        assert port.down is not None and "r1: CAN interface down" in port.down
        assert "vcan9" in port.down and "\n" not in port.down
        with pytest.raises(BusDownError, match="CAN interface down"):
            port.recv(0.0)
        bus.shutdown()


def test_controller_on_a_dead_bus_stops_with_motors_off_and_writes_its_files(
    tmp_path: Path,
) -> None:
    """The controller's receive fails: ``run`` raises :class:`BusDownError`, and before
    that its ``finally`` tried its motors-off frames (counted as unsent), closed its CAN
    log and wrote its report with ``end_reason: bus_down``."""
    scn = short_seed(1.0)
    ch = unique_virtual_channel("down")
    with open_bus("virtual", ch) as inner, open_bus("virtual", ch) as peer:
        bus = GoesDown(inner, after=3)
        for k in range(3):
            peer.send(can.Message(arbitration_id=0x7FF, data=bytes([k])))
        d = ControllerDaemon(scn, 1, bus, opts=ControllerOptions(out_dir=tmp_path))
        with pytest.raises(BusDownError):
            d.run()
        bus.shutdown()
    rep = json.loads((tmp_path / "r1.json").read_text())
    assert rep["end_reason"] == "bus_down" and "Network is down" in rep["bus_down"]
    assert rep["send_errors"] == 2  # the motors-off command and the last status
    assert rep["frames_received"] == 3
    with can.LogReader(str(tmp_path / "r1.blf")) as reader:
        assert sum(1 for _ in reader) == 3


def test_plant_on_a_dead_bus_writes_its_files(tmp_path: Path) -> None:
    scn = short_seed(1.0)
    ch = unique_virtual_channel("down")
    with open_bus("virtual", ch) as inner:
        bus = GoesDown(inner, after=0)
        opts = PlantOptions(out_dir=tmp_path, startup_timeout_s=0.2)
        plant = PlantDaemon(scn, bus, codec=dbc.load_file(), opts=opts, stop=threading.Event())
        with pytest.raises(BusDownError):
            plant.run()
        bus.shutdown()
    rep = json.loads((tmp_path / "plant.json").read_text())
    assert rep["end_reason"] == "bus_down"
    assert not any(d.enabled for d in plant.plant.drivers)
    with can.LogReader(str(tmp_path / "can.blf")) as reader:
        assert sum(1 for _ in reader) == 0  # every frame of tick 0 failed to go out


def test_cli_says_it_in_one_line_with_exit_4(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import hil.cli.daemons as daemons

    def dead_bus(_args: Any, _filters: Any = None, _channel: Any = None) -> can.BusABC:
        return GoesDown(open_bus("virtual", unique_virtual_channel("down")), after=0)

    monkeypatch.setattr(daemons, "_bus", dead_bus)
    rc = main(["controller", "seed_circle", "--robot", "1", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == EXIT_BUS_DOWN == 4
    assert len(err) == 1 and "CAN interface down" in err[0] and "could not send it" in err[0]
    rc = main(["plant", "seed_circle", "--out", str(tmp_path), "--startup-timeout", "0.2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 4 and len(err) == 1 and "CAN interface down" in err[0]


def test_launch_exits_4_only_when_every_failed_daemon_lost_its_bus(tmp_path: Path) -> None:
    la = Launch("seed_circle", 2, "lockstep", tmp_path, [])
    assert la.exit_status() == 0
    la.failed, la.codes = ["r1 exited 4", "plant exited 4"], {"r1": 4, "plant": 4}
    assert la.exit_status() == EXIT_BUS_DOWN
    la.failed, la.codes = ["r1 exited 4", "plant exited 1"], {"r1": 4, "plant": 1}
    assert la.exit_status() == EXIT_DAEMON_DIED
    la.failed, la.codes = ["r2 not ready after 60 s"], {}
    assert la.exit_status() == EXIT_DAEMON_DIED
