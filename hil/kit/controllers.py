"""The controller under test: which node answers the plant for each robot, and where it runs.

Four ways to put a controller into the loop:

:class:`Firmware`
    This project's controller firmware (``firmware_model.ControllerNode``): in this
    process (the default), or as one ``pvfc-hil controller`` process per robot.
:class:`PythonController`
    Any Python object with the node protocol (:class:`NodeProtocol`), made per robot
    by a factory, stepped in this process in lockstep with the plant.
:class:`Subprocess`
    A command line started once per robot (a C build for the ECU, a ROS node behind a
    CAN bridge, a Python rewrite); ``{robot}``, ``{interface}``, ``{channel}`` … are
    substituted (:data:`PLACEHOLDERS`).
:class:`OnBus`
    Controllers that are already running on a bus the kit does not own; the kit only
    brings the plant.

A node speaks nothing but the DBC: it reads its own robot's frames and the global ones
(``Sync``, ``Supervisor``, ``PlantStatus``) and sends its ``R{i}_MotorCmd`` (every tick)
and ``R{i}_Status`` (every Status cycle). In lockstep the plant waits for each robot's
command after every ``Sync`` (``reply timeout``), so a node must answer each ``Sync``.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import can

from config import Scenario
from dbc import Codec
from hil.errors import HilInitializationError

#: Placeholders of a :class:`Subprocess` command, and what they become.
PLACEHOLDERS: Mapping[str, str] = {
    "robot": "robot number, 1-based",
    "interface": "python-can interface of the robot's bus (remote, socketcan, …)",
    "channel": "python-can channel of the robot's bus (ws://127.0.0.1:PORT/, vcan0, …)",
    "scenario": "path of the run's scenario as a YAML file (overrides and faults applied)",
    "out": "the run's output directory",
    "mode": "lockstep or realtime",
    "ready_file": "a path the process writes (any content) once it listens on its bus",
    "python": "this Python interpreter (sys.executable)",
}


@runtime_checkable
class NodeProtocol(Protocol):
    """What the plant needs of one robot's controller node (``firmware_model.node``'s protocol).

    Time is an argument: a node never reads a clock. ``receive`` is called with every
    frame on the bus, ``step`` once per tick after the node has seen that tick's
    ``Sync``.
    """

    def receive(self, msg: can.Message, now: float) -> int | None:
        """Take one frame received at time ``now`` (s); the tick if it is a valid ``Sync``."""
        ...

    def step(self, t: float) -> list[can.Message]:
        """One control tick at time ``t`` (s): the frames to send now (its ``R{i}_MotorCmd``,
        and its ``R{i}_Status`` when due)."""
        ...


#: ``(scenario, robot, codec) -> node``: makes robot ``robot``'s node (1-based).
NodeFactory = Callable[[Scenario, int, Codec], NodeProtocol]


@dataclass(frozen=True)
class Firmware:
    """This project's controller firmware as the controller under test.

    Parameters
    ----------
    process : bool
        Run it as one ``pvfc-hil controller`` process per robot (over the same bridge a
        third-party process would use) instead of in this process.
    extra_args : sequence of str
        More options for ``pvfc-hil controller`` (with ``process``).
    """

    process: bool = False
    extra_args: tuple[str, ...] = ()

    def describe(self) -> str:
        return "firmware (processes)" if self.process else "firmware (in-process)"

    def as_subprocess(self) -> Subprocess:
        """The same firmware as a :class:`Subprocess` command."""
        return Subprocess(
            [
                "{python}", "-m", "hil.cli", "controller", "{scenario}", "--robot", "{robot}",
                "--interface", "{interface}", "--channel", "{channel}", "--mode", "{mode}",
                "--out", "{out}", "--ready-file", "{ready_file}", *self.extra_args,
            ],
            name="firmware (processes)",
        )  # fmt: skip


@dataclass(frozen=True)
class PythonController:
    """A Python object per robot as the controller under test, stepped in this process.

    Parameters
    ----------
    factory : callable
        ``factory(scenario, robot, codec)`` returns robot ``robot``'s node
        (:class:`NodeProtocol`). A crash fault with a restart calls it again: the
        restarted node is a new object, as after a power cycle.
    name : str
        For reports (default: the factory's name).
    """

    factory: NodeFactory
    name: str = ""

    def describe(self) -> str:
        return self.name or f"python {getattr(self.factory, '__qualname__', repr(self.factory))}"


@dataclass(frozen=True)
class Subprocess:
    """A command line, started once per robot, as the controller under test.

    Parameters
    ----------
    command : str or sequence of str
        The argv (a string is split like a shell would, without running one).
        :data:`PLACEHOLDERS` in braces are substituted per robot; ``{{`` is a brace.
    ready_after_s : float, optional
        With no ``{ready_file}`` in the command, how long the kit waits after starting
        the processes before the plant's first tick (s). One of the two is required: a
        lockstep plant starts with tick 0 at once, and a controller that is not
        listening yet would miss it.
    env : mapping, optional
        Extra environment variables for the processes.
    name : str
        For reports (default: the command).
    """

    command: str | Sequence[str]
    ready_after_s: float | None = None
    env: Mapping[str, str] = field(default_factory=dict)
    name: str = ""

    def argv_template(self) -> list[str]:
        return shlex.split(self.command) if isinstance(self.command, str) else list(self.command)

    def describe(self) -> str:
        return self.name or "subprocess " + shlex.join(self.argv_template())

    def check(self) -> None:
        """Raise :class:`HilInitializationError` for an unknown placeholder or no ready rule."""
        argv = self.argv_template()
        if not argv:
            raise HilInitializationError("Subprocess: the command is empty")
        for arg in argv:
            _substitute(arg, {k: "" for k in PLACEHOLDERS})
        uses_ready = any("{ready_file}" in a for a in argv)
        if not uses_ready and self.ready_after_s is None:
            raise HilInitializationError(
                "Subprocess: the command has no {ready_file} placeholder: pass ready_after_s=S "
                "(how long your controller needs to open its bus), or have it write the file"
            )
        if self.ready_after_s is not None and not self.ready_after_s >= 0:
            raise HilInitializationError(
                f"Subprocess: ready_after_s = {self.ready_after_s}: must be >= 0 s"
            )

    def argv(self, values: Mapping[str, str]) -> list[str]:
        """The command for one robot, placeholders substituted."""
        return [_substitute(a, values) for a in self.argv_template()]


@dataclass(frozen=True)
class OnBus:
    """Controllers already running on a bus the kit does not start.

    Parameters
    ----------
    interface : str, optional
        Their python-can interface (default: the run's bus).
    channel : str, optional
        Their channel, shared by every robot (default: the run's bus).
    channels : mapping of int to str, optional
        Each robot on its own channel (needed to inject a fault between the bus and
        one robot's controller).
    name : str
        For reports.
    """

    interface: str | None = None
    channel: str | None = None
    channels: Mapping[int, str] | None = None
    name: str = ""

    def describe(self) -> str:
        return self.name or "already on the bus"


#: Everything that can be under test.
ControllerSpec = Firmware | PythonController | Subprocess | OnBus


def _substitute(arg: str, values: Mapping[str, str]) -> str:
    try:
        return arg.format_map(values)
    except KeyError as e:
        allowed = ", ".join("{" + k + "}" for k in PLACEHOLDERS)
        raise HilInitializationError(
            f"Subprocess: unknown placeholder {{{e.args[0]}}} in {arg!r} (allowed: {allowed})"
        ) from None
    except (ValueError, IndexError) as e:
        raise HilInitializationError(
            f"Subprocess: {arg!r} is not a valid template ({e}); write {{{{ for a brace"
        ) from None
