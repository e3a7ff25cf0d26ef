"""The controller node as firmware: inputs checked, state machine, limits."""

from __future__ import annotations

import math

import can
import pytest

import config
import dbc
from dbc import MessageKind as K
from dbc import NodeState, SupervisorCommand
from firmware_model import ControllerNode, FaultFlag
from firmware_model.limits import TorqueLimiter

T = 0.002


@pytest.fixture
def codec() -> dbc.Codec:
    return dbc.load_file()


@pytest.fixture
def scn() -> config.Scenario:
    return config.load_file("seed_circle")


class Plant:
    """Just enough of a plant to feed robot 1's node well-formed frames."""

    def __init__(self, codec: dbc.Codec, robot: int = 1) -> None:
        self.odo = codec.sender(K.ODOMETRY, robot)
        self.force = codec.sender(K.FORCE, robot)
        self.sync = codec.sender(K.SYNC)
        self.sup = codec.sender(K.SUPERVISOR)
        self.ticks = 1000

    def frames(self, k: int, *, fx: float = 0.1) -> list[can.Message]:
        self.ticks = (self.ticks + 37) % 65536
        t = k * T
        return [
            self.odo.message(
                {"TicksRight": self.ticks, "TicksLeft": self.ticks, "JointCounts": 1 << 18},
                timestamp=t,
            ),
            self.force.message({"ForceX": fx, "ForceY": 0.0, "SatX": 0, "SatY": 0}, timestamp=t),
            self.sync.message({"Tick": k}, timestamp=t),
        ]

    def supervisor(self, cmd: SupervisorCommand, t: float = 0.0) -> can.Message:
        return self.sup.message({"Command": int(cmd), "TargetMask": 0xFFFF}, timestamp=t)


class SpyReceiver:
    """Wraps a codec receiver and records the frame id of every check/decode."""

    def __init__(self, rx: dbc.Receiver, seen: list[int]) -> None:
        self.rx, self.seen = rx, seen
        self.robot = rx.robot

    def check(self, data: bytes) -> dbc.E2EResult:
        self.seen.append(self.rx.frame_id)
        return self.rx.check(data)

    def decode(self, data: bytes) -> dict[str, float]:
        self.seen.append(self.rx.frame_id)
        return self.rx.decode(data)

    def reset(self) -> None:
        self.rx.reset()

    def __getattr__(self, name: str) -> object:  # mark, rewind, …: not a decode
        return getattr(self.rx, name)


def spy_on_decoding(node: ControllerNode, seen: list[int]) -> None:
    """Route every codec access of ``node`` through :class:`SpyReceiver`."""
    inp = node.inputs
    inp._rx = {fid: (kind, SpyReceiver(rx, seen)) for fid, (kind, rx) in inp._rx.items()}


def tick(node: ControllerNode, frames: list[can.Message], t: float) -> list[can.Message]:
    out: list[can.Message] = []
    for m in frames:
        if node.receive(m, t) is not None:
            out += node.step(t)
    return out


def decode_cmd(codec: dbc.Codec, msgs: list[can.Message]) -> dict[str, float]:
    cmd = [m for m in msgs if m.arbitration_id == codec.frame_id(K.MOTOR_CMD, 1)]
    assert len(cmd) == 1
    return codec.decode(cmd[0].arbitration_id, cmd[0].data).values


def test_state_machine_init_ready_run_stop(codec: dbc.Codec, scn: config.Scenario) -> None:
    node = ControllerNode(scn, 1, codec)
    p = Plant(codec)
    assert node.state is NodeState.INIT
    out = tick(node, p.frames(0), 0.0)
    assert node.state is NodeState.READY
    assert decode_cmd(codec, out)["Mode"] == 0  # motors off until RUN
    node.receive(p.supervisor(SupervisorCommand.RUN), T)
    out = tick(node, p.frames(1), T)
    assert node.state is NodeState.RUN
    assert decode_cmd(codec, out)["Mode"] == 1
    node.receive(p.supervisor(SupervisorCommand.STOP, 2 * T), 2 * T)
    tick(node, p.frames(2), 2 * T)
    assert node.state is NodeState.SAFE_STOP


def test_estop_is_a_latched_fault_with_motors_off(codec: dbc.Codec, scn: config.Scenario) -> None:
    node = ControllerNode(scn, 1, codec)
    p = Plant(codec)
    node.receive(p.supervisor(SupervisorCommand.RUN), 0.0)
    tick(node, p.frames(0), 0.0)
    node.receive(p.supervisor(SupervisorCommand.ESTOP, T), T)
    out = tick(node, p.frames(1), T)
    assert node.state is NodeState.FAULT and node.faults & FaultFlag.ESTOP
    c = decode_cmd(codec, out)
    assert (c["Mode"], c["TorqueRight"], c["TorqueLeft"]) == (0, 0.0, 0.0)
    node.receive(p.supervisor(SupervisorCommand.RUN, 2 * T), 2 * T)
    tick(node, p.frames(2), 2 * T)
    assert node.state is NodeState.FAULT  # latched: RUN does not clear it
    node.receive(p.supervisor(SupervisorCommand.RESET, 3 * T), 3 * T)
    tick(node, p.frames(3), 3 * T)
    assert node.state is NodeState.READY


def test_corrupted_frames_never_reach_the_law(codec: dbc.Codec, scn: config.Scenario) -> None:
    node = ControllerNode(scn, 1, codec)
    p = Plant(codec)
    node.receive(p.supervisor(SupervisorCommand.RUN), 0.0)
    tick(node, p.frames(0), 0.0)
    good = node.inputs.force.values
    frames = p.frames(1, fx=25.0)
    bad = bytearray(frames[1].data)
    bad[3] ^= 0x40  # flip a bit of ForceX
    frames[1] = can.Message(
        arbitration_id=frames[1].arbitration_id, data=bytes(bad), is_extended_id=False
    )
    tick(node, frames, T)
    assert node.faults & FaultFlag.E2E_CRC
    assert node.counters.rejected["WRONG_CRC"] == 1
    assert node.inputs.force.values == good  # held, not the corrupted 25 N
    assert node.inputs.force.missed == 1


def test_a_stream_held_too_long_ends_in_safe_stop(codec: dbc.Codec, scn: config.Scenario) -> None:
    node = ControllerNode(scn, 1, codec)
    p = Plant(codec)
    node.receive(p.supervisor(SupervisorCommand.RUN), 0.0)
    tick(node, p.frames(0), 0.0)
    assert node.state is NodeState.RUN
    k = 1
    for _ in range(node.max_hold_ticks):  # force frames lost: hold the last value
        f = p.frames(k)
        tick(node, [f[0], f[2]], k * T)
        assert node.state is NodeState.RUN
        k += 1
    f = p.frames(k)
    tick(node, [f[0], f[2]], k * T)
    assert node.state is NodeState.SAFE_STOP
    assert node.faults & FaultFlag.FORCE_TIMEOUT


def test_foreign_frames_are_dropped_before_the_codec(
    codec: dbc.Codec, scn: config.Scenario
) -> None:
    node = ControllerNode(scn, 1, codec)
    seen: list[int] = []
    spy_on_decoding(node, seen)
    other = Plant(codec, robot=2)
    for m in other.frames(0)[:2]:
        assert node.receive(m, 0.0) is None
    assert seen == []
    assert node.counters.ignored_foreign == 2


def test_own_command_id_from_someone_else_is_a_spoof(
    codec: dbc.Codec, scn: config.Scenario
) -> None:
    node = ControllerNode(scn, 1, codec)
    spoof = codec.sender(K.MOTOR_CMD, 1).message({"Mode": 1, "TorqueRight": 0.4, "TorqueLeft": 0.4})
    node.receive(spoof, 0.0)
    assert node.faults & FaultFlag.SPOOFED_COMMAND
    p = Plant(codec)
    out = tick(node, p.frames(0), 0.0)
    assert node.state is NodeState.FAULT
    assert decode_cmd(codec, out)["Mode"] == 0


def test_nonfinite_law_output_is_never_sent(
    codec: dbc.Codec, scn: config.Scenario, monkeypatch: pytest.MonkeyPatch
) -> None:
    node = ControllerNode(scn, 1, codec)
    p = Plant(codec)
    node.receive(p.supervisor(SupervisorCommand.RUN), 0.0)
    tick(node, p.frames(0), 0.0)
    real = node.controller.step

    def nan_step(snap):  # type: ignore[no-untyped-def]
        r = real(snap)
        return r._replace(tau_right=math.nan)

    monkeypatch.setattr(node.controller, "step", nan_step)
    out = tick(node, p.frames(1), T)
    c = decode_cmd(codec, out)
    assert node.state is NodeState.FAULT and node.faults & FaultFlag.NONFINITE
    assert (c["Mode"], c["TorqueRight"], c["TorqueLeft"]) == (0, 0.0, 0.0)


def test_limiter_bounds_magnitude_and_rate() -> None:
    lim = TorqueLimiter(limit=0.5, rate=100.0, T_s=T)
    prev = (0.0, 0.0)
    for cmd in [(10.0, -10.0), (10.0, -10.0), (-3.0, 0.1), (math.inf, 0.0), (0.2, 0.2)]:
        r = lim.limit_torques(*cmd)
        for v, p0 in zip((r.right, r.left), prev, strict=True):
            assert math.isfinite(v) and abs(v) <= 0.5
            assert abs(v - p0) <= 100.0 * T + 1e-12
        prev = (r.right, r.left)


def test_robot_outside_the_scenario_is_an_init_error(
    codec: dbc.Codec, scn: config.Scenario
) -> None:
    from firmware_model import NodeInitializationError

    with pytest.raises(
        NodeInitializationError, match=r"--robot 3 is outside the scenario's robots 1..2"
    ):
        ControllerNode(scn, 3, codec)
