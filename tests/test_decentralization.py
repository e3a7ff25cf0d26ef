"""Robot i's controller reads only robot i's frames (plus SYNC, Supervisor, PlantStatus)."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from helpers import OnlyIds
from test_node import spy_on_decoding

import config
import dbc
from dbc import MessageKind as K
from firmware_model import ControllerNode
from hil.run.lockstep import RunOptions, run_lockstep


def _scenario() -> config.Scenario:
    return config.with_overrides(
        config.load_file("triangle3"), {"duration_s": 2.0, "disturbances": []}
    )


def _allowed(codec: dbc.Codec, robot: int) -> set[int]:
    own = {codec.frame_id(k, robot) for k in (K.ODOMETRY, K.FORCE)}
    return own | {codec.frame_id(k) for k in (K.SYNC, K.SUPERVISOR, K.PLANT_STATUS)}


def test_no_controller_decodes_another_robots_frame() -> None:
    codec = dbc.load_file()
    seen: dict[int, list[int]] = {}

    def spy(tick: int, nodes: list[ControllerNode], plant: object) -> None:
        if tick == 0:
            for nd in nodes:
                spy_on_decoding(nd, seen.setdefault(nd.robot, []))

    scn = _scenario()
    r = run_lockstep(scn, RunOptions(codec=codec, on_tick=spy))
    assert r.summary["ticks"] == round(scn.duration_s * scn.timing.control_rate_hz)
    for robot, ids in seen.items():
        assert ids, f"robot {robot} decoded nothing"
        foreign = set(ids) - _allowed(codec, robot)
        assert not foreign, f"robot {robot} decoded {sorted(hex(i) for i in foreign)}"
    for nd in r.nodes:  # every node saw the other robots' frames and dropped them unread
        assert nd.counters.ignored_foreign > 0
    assert r.summary["foreign_frames_decoded"] == 0  # counted at every node's decoders


def test_a_node_with_another_robots_receiver_is_counted() -> None:
    """The measured count can fail: plant robot 2's odometry receiver in robot 1's inputs."""
    codec = dbc.load_file()

    def plant_receiver(tick: int, nodes: list[ControllerNode], plant: object) -> None:
        if tick == 0:
            fid = codec.frame_id(K.ODOMETRY, 2)
            nodes[0].inputs._rx[fid] = (K.ODOMETRY, codec.receiver(K.ODOMETRY, 2))

    r = run_lockstep(_scenario(), RunOptions(codec=codec, on_tick=plant_receiver))
    ticks = r.summary["ticks"]  # (robot 1 now drives on robot 2's wheels: the run may end early)
    assert ticks > 0
    # the hook runs before the controllers drain: every tick's R2_Odometry is decoded by r1
    assert r.nodes[0].counters.foreign_decoded == ticks
    assert r.summary["foreign_frames_decoded"] == ticks


@pytest.mark.parametrize("robot", [1, 3])
def test_hiding_the_other_robots_frames_changes_nothing(tmp_path: Path, robot: int) -> None:
    """Robot i behaves byte-identically whether or not other robots' frames reach it."""
    codec = dbc.load_file()
    ids = frozenset(_allowed(codec, robot))

    def wrap(role: str, bus: can.BusABC) -> can.BusABC:
        return OnlyIds(bus, ids) if role == f"r{robot}" else bus

    a = run_lockstep(_scenario(), RunOptions(out_dir=tmp_path / "a", plots=False, codec=codec))
    b = run_lockstep(
        _scenario(), RunOptions(out_dir=tmp_path / "b", plots=False, codec=codec, bus_wrapper=wrap)
    )
    assert Path(a.files["can_log"]).read_bytes() == Path(b.files["can_log"]).read_bytes()
    assert b.nodes[robot - 1].counters.ignored_foreign == 0


# ------------------------------------------------------------ with pose sensors (issue 10)
def _pose_scenario() -> config.Scenario:
    """triangle3 with an absolute pose sensor on every robot."""
    scn = _scenario()
    pose = {"rate_hz": 30.0, "latency_ms": 30.0, "noise_std_m": 0.005, "noise_std_rad": 0.0087}
    return config.with_overrides(
        scn, {f"robots.{i}.pose_sensor": dict(pose) for i in range(scn.n_robots)}
    )


def test_no_controller_decodes_another_robots_pose_frame() -> None:
    """Robot i subscribes to R{i}_Pose only; every other robot's pose frame is dropped unread."""
    codec = dbc.load_file()
    seen: dict[int, list[int]] = {}

    def spy(tick: int, nodes: list[ControllerNode], plant: object) -> None:
        if tick == 0:
            for nd in nodes:
                spy_on_decoding(nd, seen.setdefault(nd.robot, []))

    scn = _pose_scenario()
    r = run_lockstep(scn, RunOptions(codec=codec, on_tick=spy))
    for nd in r.nodes:
        own = codec.frame_id(K.POSE, nd.robot)
        assert own in nd.accepted_ids
        others = {codec.frame_id(K.POSE, j) for j in range(1, scn.n_robots + 1)} - {own}
        assert not others & nd.accepted_ids
        ids = seen[nd.robot]
        assert ids.count(own) >= 30  # its own pose frames were decoded (the code was reached)
        foreign = set(ids) - _allowed(codec, nd.robot) - {own}
        assert not foreign, f"robot {nd.robot} decoded {sorted(hex(i) for i in foreign)}"
        f = nd.controller.pose_filter
        assert f is not None and f.fused >= 30
    assert r.summary["foreign_frames_decoded"] == 0


@pytest.mark.parametrize("robot", [1, 3])
def test_hiding_the_other_robots_pose_frames_changes_nothing(tmp_path: Path, robot: int) -> None:
    """With pose sensors too, robot i behaves byte-identically without the others' frames."""
    codec = dbc.load_file()
    ids = frozenset(_allowed(codec, robot) | {codec.frame_id(K.POSE, robot)})

    def wrap(role: str, bus: can.BusABC) -> can.BusABC:
        return OnlyIds(bus, ids) if role == f"r{robot}" else bus

    scn = _pose_scenario()
    a = run_lockstep(scn, RunOptions(out_dir=tmp_path / "a", plots=False, codec=codec))
    b = run_lockstep(
        scn, RunOptions(out_dir=tmp_path / "b", plots=False, codec=codec, bus_wrapper=wrap)
    )
    assert Path(a.files["can_log"]).read_bytes() == Path(b.files["can_log"]).read_bytes()
    assert b.nodes[robot - 1].counters.ignored_foreign == 0
    assert a.nodes[robot - 1].controller.pose_filter.fused > 0  # type: ignore[union-attr]
