"""What was on the wire: a run's CAN log read back with the codec, per sender.

The CAN log of a kit run is the wire (frames as their senders sent them, before any
fault acted on what a node receives). :class:`WireLog` attributes every frame to its
sender by the DBC (``BO_ … sender``) and to a tick by log order, which holds whatever
timestamps a third-party sender puts on its frames: the plant's burst of tick ``k`` is
its supervisor and sensor frames, then ``Sync(k)``, then its status; the controllers
answer after that ``Sync``. So the supervisor and sensor frames after ``Sync(k-1)``
belong to tick ``k``, every other frame to the last ``Sync`` before it.

Per robot it keeps the motor commands (mode, wheel torques) and the status frames
(state, fault flags); for the team the supervisor's commands; for every E2E-protected
frame whether its CRC is right.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
from numpy.typing import NDArray

from config import Scenario
from dbc import Codec, DecodeError, MessageKind, NodeState, SupervisorCommand

K = MessageKind

#: What the plant sends before the Sync of their tick (``PlantNode.begin_tick``, supervisor first).
BEFORE_SYNC = frozenset({K.SUPERVISOR, K.ODOMETRY, K.FORCE})


@dataclass(frozen=True)
class BadFrame:
    """A frame whose E2E CRC (or length) is wrong, as it was sent."""

    t_s: float
    tick: int
    frame_id: int
    name: str
    sender: str


@dataclass
class RobotWire:
    """What one robot's controller sent: its commands and its status frames.

    Arrays are in log order; ``*_tick`` the tick each frame answers.
    """

    robot: int
    cmd_tick: NDArray[np.int64]
    cmd_mode: NDArray[np.int64]
    cmd_torque: NDArray[np.float64]  # shape (n, 2): right, left (N·m)
    status_tick: NDArray[np.int64]
    status_state: NDArray[np.int64]
    status_faults: NDArray[np.int64]

    @property
    def commands(self) -> int:
        return int(self.cmd_tick.size)

    def state_at(self, tick: int) -> NodeState | None:
        """The last state reported at or before ``tick`` (``None`` before the first status)."""
        j = int(np.searchsorted(self.status_tick, tick, side="right")) - 1
        if j < 0:
            return None
        v = int(self.status_state[j])
        return NodeState(v) if v in NodeState._value2member_map_ else None

    @property
    def final_state(self) -> NodeState | None:
        return self.state_at(2**62)

    @property
    def final_faults(self) -> int:
        return int(self.status_faults[-1]) if self.status_faults.size else 0


@dataclass
class WireLog:
    """A run's CAN log, read back (:meth:`read`)."""

    T_s: float
    frames: int
    robots: list[RobotWire]
    #: every change of the supervisor's command: (tick, command)
    supervisor: list[tuple[int, SupervisorCommand]]
    bad_crc: list[BadFrame]
    #: robot → the DBC node that sends its commands (``Ctrl1`` …)
    robot_senders: dict[int, str]
    #: frames per sender (DBC node name; "?" for ids outside the DBC)
    by_sender: Counter[str] = field(default_factory=Counter)
    unknown_ids: Counter[int] = field(default_factory=Counter)

    @classmethod
    def read(cls, path: Path, scn: Scenario, codec: Codec) -> WireLog:
        """Read the CAN log at ``path`` (``.blf`` or ``.asc``) of a run of ``scn``."""
        T = scn.timing.T_s
        n = scn.n_robots
        sync_id = codec.frame_id(K.SYNC)
        cmd_ids = {codec.frame_id(K.MOTOR_CMD, i + 1): i for i in range(n)}
        status_ids = {codec.frame_id(K.STATUS, i + 1): i for i in range(n)}
        sup_id = codec.frame_id(K.SUPERVISOR)
        senders = _senders(codec)
        cmds: dict[int, list[tuple[int, int, float, float]]] = defaultdict(list)
        stats: dict[int, list[tuple[int, int, int]]] = defaultdict(list)
        sup: list[tuple[int, SupervisorCommand]] = []
        bad: list[BadFrame] = []
        by_sender: Counter[str] = Counter()
        unknown: Counter[int] = Counter()
        last_sync: int | None = None
        frames = 0
        with can.LogReader(str(path)) as reader:
            for msg in reader:
                frames += 1
                aid = msg.arbitration_id
                data = bytes(msg.data)
                try:
                    kind, _robot = codec.identify(aid)
                except DecodeError:
                    unknown[aid] += 1
                    by_sender["?"] += 1
                    continue
                if msg.is_extended_id:
                    unknown[aid] += 1
                    by_sender["?"] += 1
                    continue
                sender = senders.get(aid, "?")
                by_sender[sender] += 1
                if last_sync is None:
                    tick = 0
                else:
                    tick = last_sync + 1 if kind in BEFORE_SYNC else last_sync
                ok = len(data) == codec.dlc(kind) and (
                    not codec.is_protected(kind) or codec.verify_crc(aid, data)
                )
                if not ok:
                    name = codec.message_name(kind, _robot)
                    bad.append(BadFrame(tick * T, tick, aid, name, sender))
                    continue
                values = codec.decode(aid, data).values
                if aid == sync_id:
                    last_sync = int(values["Tick"])
                elif aid in cmd_ids:
                    cmds[cmd_ids[aid]].append(
                        (tick, int(values["Mode"]), float(values["TorqueRight"]),
                         float(values["TorqueLeft"]))
                    )  # fmt: skip
                elif aid in status_ids:
                    stats[status_ids[aid]].append(
                        (tick, int(values["State"]), int(values["FaultFlags"]))
                    )
                elif aid == sup_id:
                    c = int(values["Command"])
                    if c in SupervisorCommand._value2member_map_ and (not sup or sup[-1][1] != c):
                        sup.append((tick, SupervisorCommand(c)))
        robots = []
        for i in range(n):
            ca = np.array(cmds[i], dtype=np.float64).reshape(-1, 4)
            sa = np.array(stats[i], dtype=np.int64).reshape(-1, 3)
            robots.append(
                RobotWire(
                    i + 1,
                    ca[:, 0].astype(np.int64),
                    ca[:, 1].astype(np.int64),
                    ca[:, 2:4],
                    sa[:, 0],
                    sa[:, 1],
                    sa[:, 2],
                )
            )
        robot_senders = {
            i + 1: senders.get(codec.frame_id(K.MOTOR_CMD, i + 1), "?") for i in range(n)
        }
        return cls(T, frames, robots, sup, bad, robot_senders, by_sender, unknown)

    def robot(self, i: int) -> RobotWire:
        """Robot ``i`` (1-based)."""
        return self.robots[i - 1]

    def bad_crc_of(self, robot: int) -> list[BadFrame]:
        """Bad frames sent by robot ``robot``'s controller node."""
        who = self.robot_senders.get(robot)
        return [b for b in self.bad_crc if b.sender == who]

    def team_stop(self) -> tuple[float, SupervisorCommand] | None:
        """When the supervisor first commanded STOP or ESTOP, and which (``None``: never)."""
        for tick, c in self.supervisor:
            if c in (SupervisorCommand.STOP, SupervisorCommand.ESTOP):
                return tick * self.T_s, c
        return None


def _senders(codec: Codec) -> dict[int, str]:
    """Frame id → the DBC's sender node (``Plant``, ``Supervisor``, ``Ctrl1`` …)."""
    out = {}
    for m in codec.database.messages:
        out[m.frame_id] = m.senders[0] if m.senders else "?"
    return out
