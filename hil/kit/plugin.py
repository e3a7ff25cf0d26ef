"""The pytest plugin of the HIL test kit (entry point ``pvfc_hil`` in the ``pytest11`` group).

Installed with the package, it adds options and fixtures and nothing else: no hooks
that change collection, no autouse fixtures, no imports beyond pytest until a fixture
is used (``-p no:pvfc_hil`` turns it off).

Fixtures
--------
``hil_bus``
    The :class:`~hil.kit.runner.BusSpec` of the session: ``--hil-interface``,
    ``--hil-channel``, ``--hil-bitrate``, ``--hil-robot-channels``, else the
    ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE`` variables, else the in-process
    ``virtual`` interface (a fresh channel per test). ``hil_bus.open()`` connects to it.
``hil_supervisor``
    The team supervisor's operator script of the test
    (:class:`~hil.kit.runner.SupervisorScript`): ``hil_supervisor.stop_at(2.0)``.
``hil_controller``
    The controller under test when a test does not name one: ``--hil-controller CMD``
    (a command line, per robot, :data:`~hil.kit.controllers.PLACEHOLDERS`), or
    ``--hil-controller on-bus`` (already running on ``hil_bus``), else our firmware.
``hil_plant``
    The plant emulator on ``hil_bus`` (:class:`HilPlant`), in this process or, with
    ``--hil-plant process``, as its own; ``hil_plant.run(scenario, …)`` runs it against
    the controller under test with the supervisor script and returns a
    :class:`~hil.kit.result.HilResult`. Its files go to the test's ``tmp_path``, or
    under ``--hil-out DIR`` (one directory per test) to keep them.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from hil.kit.controllers import ControllerSpec
    from hil.kit.result import HilResult
    from hil.kit.runner import BusSpec, SupervisorScript


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("pvfc-hil", "pvfc-hil HIL test kit (fixtures hil_bus, hil_plant, …)")
    g.addoption("--hil-interface", default=None, help="python-can interface (or CAN_INTERFACE)")
    g.addoption("--hil-channel", default=None, help="python-can channel (or CAN_CHANNEL)")
    g.addoption("--hil-bitrate", type=int, default=None, help="bit/s (or CAN_BITRATE)")
    g.addoption(
        "--hil-robot-channels",
        default=None,
        metavar="CH1,CH2,…",
        help="each robot's controller on its own channel (SocketCAN), for faults per robot",
    )
    g.addoption(
        "--hil-plant",
        choices=("inprocess", "process"),
        default="inprocess",
        help="run the plant emulator in the test process or as its own process",
    )
    g.addoption(
        "--hil-mode", choices=("lockstep", "realtime"), default="lockstep", help="time mode"
    )
    g.addoption(
        "--hil-controller",
        default=None,
        metavar="CMD|on-bus",
        help="the controller under test: a command per robot ({robot}, {channel}, "
        "{interface}, {ready_file}, … substituted), or on-bus; default: our firmware",
    )
    g.addoption(
        "--hil-ready-after",
        type=float,
        default=None,
        metavar="S",
        help="with --hil-controller CMD without {ready_file}: seconds until it listens",
    )
    g.addoption("--hil-out", default=None, metavar="DIR", help="keep every run's files under DIR")


@pytest.fixture
def hil_bus(request: pytest.FixtureRequest) -> BusSpec:
    """The bus of the run (options, then ``CAN_*`` variables, then in-process virtual)."""
    from hil.kit.runner import BusSpec

    o = request.config.option
    chans = tuple(c for c in (o.hil_robot_channels or "").split(",") if c.strip())
    spec = BusSpec.from_env(o.hil_interface, o.hil_channel, o.hil_bitrate, chans)
    if spec.interface == "virtual" and spec.channel is None:
        from hil.run.bus import unique_virtual_channel

        spec = BusSpec("virtual", unique_virtual_channel("hil-test"), spec.bitrate, chans)
    return spec


@pytest.fixture
def hil_supervisor() -> SupervisorScript:
    """The team supervisor's operator commands for this test (``stop_at(t)`` …)."""
    from hil.kit.runner import SupervisorScript

    return SupervisorScript()


@pytest.fixture
def hil_controller(request: pytest.FixtureRequest, hil_bus: BusSpec) -> ControllerSpec:
    """The controller under test: ``--hil-controller``, else our firmware.

    Our firmware runs in this process, or as processes with ``--hil-plant process``.
    """
    from hil.kit.controllers import Firmware, OnBus, Subprocess

    o = request.config.option
    cmd = o.hil_controller
    if not cmd:
        return Firmware(process=o.hil_plant == "process")
    if cmd == "on-bus":
        return OnBus(hil_bus.interface, hil_bus.channel)
    sub = Subprocess(cmd, ready_after_s=o.hil_ready_after)
    sub.check()  # a bad placeholder or no ready rule: an error before any run
    return sub


class HilPlant:
    """The plant emulator of one test, on its bus, with its supervisor script.

    Parameters
    ----------
    bus : BusSpec
    supervisor : SupervisorScript
    controller : ControllerSpec
        Used when :meth:`run` is not given one.
    where : str
        ``inprocess`` or ``process``.
    mode : str
        ``lockstep`` or ``realtime``.
    out_root : Path
        Each run writes into a numbered directory below it.
    """

    def __init__(
        self,
        bus: BusSpec,
        supervisor: SupervisorScript,
        controller: ControllerSpec,
        where: str,
        mode: str,
        out_root: Path,
    ) -> None:
        self.bus = bus
        self.supervisor = supervisor
        self.controller = controller
        self.where = where
        self.mode = mode
        self.out_root = out_root
        self.runs: list[HilResult] = []

    def run(
        self, scenario: Any, controller: ControllerSpec | None = None, **kwargs: Any
    ) -> HilResult:
        """:func:`hil.run_scenario` on this plant; keyword arguments as there."""
        from hil.kit.runner import run_scenario

        ctrl = controller if controller is not None else self.controller
        where = kwargs.pop("plant", self.where)
        out = self.out_root / f"run{len(self.runs) + 1}"
        res = run_scenario(
            scenario,
            ctrl,
            mode=kwargs.pop("mode", self.mode),
            bus=kwargs.pop("bus", self.bus),
            plant=where,
            supervisor=kwargs.pop("supervisor", self.supervisor),
            out_dir=kwargs.pop("out_dir", out),
            **kwargs,
        )
        self.runs.append(res)
        return res


@pytest.fixture
def hil_plant(
    request: pytest.FixtureRequest,
    tmp_path: Path,
    hil_bus: BusSpec,
    hil_supervisor: SupervisorScript,
    hil_controller: ControllerSpec,
) -> Iterator[HilPlant]:
    """The plant emulator on ``hil_bus``: ``hil_plant.run(scenario, controller, …)``."""
    o = request.config.option
    if o.hil_out:
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid)[-120:]
        root = Path(o.hil_out) / safe
        root.mkdir(parents=True, exist_ok=True)
    else:
        root = tmp_path / "hil"
    yield HilPlant(hil_bus, hil_supervisor, hil_controller, o.hil_plant, o.hil_mode, root)
