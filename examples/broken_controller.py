"""The PD follower of ``pd_follower.py`` with one deliberate defect, for the kit to catch.

``--bug`` picks it:

``ignores-stop``
    It never leaves RUN for a supervisor STOP: when the team is told to stop, it keeps
    pulling its end of the object along the reference (and keeps reporting RUN).
``bad-crc``
    It protects its ``R{i}_MotorCmd`` with the E2E data id of the *next* robot's
    command (a copy-and-paste slip): every command it sends fails the receiver's CRC
    check, so the plant's motor driver never applies one.
``over-limit``
    A units slip: it sends its wheel torques in N·cm where the DBC says N·m, clamped
    only to what the signal can carry: commands a hundred times too large, beyond its
    motor's limit (the emulated driver clips them; the command on the wire is wrong).

``test_broken_controller.py`` runs each as a process per robot and asserts that the
kit's requirement fails, with the message it gives.
"""

from __future__ import annotations

import sys
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).parent))

from pd_follower import PDFollower, main

import config
import dbc
from dbc import MessageKind as K
from dbc import MotorMode, SupervisorCommand

BUGS = ("ignores-stop", "bad-crc", "over-limit")


class BrokenFollower(PDFollower):
    """A :class:`PDFollower` with the defect ``bug`` (:data:`BUGS`)."""

    def __init__(
        self, scn: config.Scenario, robot: int, codec: dbc.Codec, bug: str = "", **kw: float
    ) -> None:
        if bug not in BUGS:
            raise SystemExit(f"--bug {bug!r}: must be one of {', '.join(BUGS)}")
        super().__init__(scn, robot, codec, **kw)
        self.bug = bug
        if bug == "bad-crc":
            # the next robot's command encoder: its E2E data id, under our frame id
            other = robot % codec.max_robots + 1
            self._wrong_tx = codec.sender(K.MOTOR_CMD, other)
        self._dbc_max = codec.signal_range(K.MOTOR_CMD, "TorqueRight")[1]

    def _stop_requested(self) -> bool:
        if self.bug == "ignores-stop":
            return False
        return self.supervisor is SupervisorCommand.STOP

    def _clamp(self, tr: float, tl: float) -> tuple[float, float]:
        tr, tl = super()._clamp(tr, tl)
        if self.bug == "over-limit":  # N·m → N·cm, then only what the DBC can carry
            m = self._dbc_max
            return max(-m, min(m, 100.0 * tr)), max(-m, min(m, 100.0 * tl))
        return tr, tl

    def _command(self, t: float, mode: MotorMode, tr: float, tl: float) -> can.Message:
        msg = super()._command(t, mode, tr, tl)
        if self.bug == "bad-crc":
            values = {"Mode": int(mode), "TorqueRight": tr, "TorqueLeft": tl}
            msg.data = bytearray(self._wrong_tx.encode(values))
        return msg


if __name__ == "__main__":
    sys.exit(main(node_class=BrokenFollower))
