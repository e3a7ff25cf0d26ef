"""Fresh virtual channels, and which frame travels on which bus of a scenario.

The in-process ``virtual`` interface is the default test backend: every bus
opened on the same channel name sees every other one's frames, in order.
Buses are opened by :func:`firmware_model.bus.open_bus`, the one place that
knows how (timestamps kept, kernel filters only where they act before ``recv``).
A scenario with ``buses:`` has several; :class:`BusLayout` routes the frames.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from config import Scenario
from dbc import Codec, MessageKind
from hil.errors import HilInitializationError

_channels = itertools.count()


def unique_virtual_channel(prefix: str = "pvfc-hil") -> str:
    """A fresh virtual channel name, so concurrent runs in one process never mix."""
    return f"{prefix}-{os.getpid()}-{next(_channels)}"


@dataclass(frozen=True)
class BusLayout:
    """Which frames travel on which bus of a scenario.

    Frames of robot i (every per-robot kind, ``R{i}_*``) travel only on robot i's
    bus; every other frame (Supervisor, Sync, PlantStatus, PlantTiming: the plant's and
    the supervisor's) on every bus, each bus with its own copy. Robot masks (Supervisor
    ``TargetMask``, PlantStatus ``TorqueOffMask``) stay global: bit i−1 is robot i
    whatever its bus.

    Attributes
    ----------
    names : tuple of str
        Bus names; the index is the bus's logical channel (0 → "CAN 1" in a BLF log).
    robots : tuple of tuple of int
        Per bus, its robots (1-based).
    """

    names: tuple[str, ...]
    robots: tuple[tuple[int, ...], ...]
    _by_id: Mapping[int, int] = field(repr=False)
    _everywhere: tuple[int, ...] = field(repr=False)

    @property
    def n(self) -> int:
        """Number of buses."""
        return len(self.names)

    def bus_of(self, robot: int) -> int:
        """Bus index of ``robot`` (1-based)."""
        for b, robots in enumerate(self.robots):
            if robot in robots:
                return b
        raise ValueError(f"robot {robot} is on no bus of {self.names}")

    def route(self, frame_id: int) -> tuple[int, ...]:
        """The buses (indices) a frame with ``frame_id`` goes out on."""
        b = self._by_id.get(frame_id)
        return self._everywhere if b is None else (b,)

    def bus_ids(self, b: int) -> frozenset[int]:
        """The per-robot frame ids of bus ``b``'s robots."""
        return frozenset(fid for fid, bus in self._by_id.items() if bus == b)


def bus_layout(scn: Scenario, codec: Codec) -> BusLayout:
    """The :class:`BusLayout` of ``scn`` (one bus carrying everything without ``buses:``)."""
    by_id: dict[int, int] = {}
    robots = scn.bus_robots()
    for b, rs in enumerate(robots):
        for r in rs:
            for kind in MessageKind:
                if kind.per_robot:
                    by_id[codec.frame_id(kind, r)] = b
    return BusLayout(
        names=tuple(scn.bus_names()),
        robots=tuple(tuple(rs) for rs in robots),
        _by_id=MappingProxyType(by_id),
        _everywhere=tuple(range(len(robots))),
    )


def bus_channels(
    scn: Scenario,
    channel: str | None,
    channels: Mapping[str, str] | None,
    *,
    default: Callable[[str], str | None] | None = None,
) -> list[str | None]:
    """The channel of each of ``scn``'s buses, in its bus order.

    ``channels`` maps bus names to channels (``--bus NAME=CHANNEL``); a one-bus scenario may
    take ``channel`` instead (``--channel``). A bus given no channel gets ``default(name)``;
    without ``default`` a one-bus scenario's channel is ``None`` (python-can's
    configuration decides) and a bus of a multi-bus scenario is an error.

    Raises
    ------
    HilInitializationError
        A channel for a bus the scenario does not have, ``channel`` for a multi-bus
        scenario, both for the one bus, or a bus of a multi-bus scenario without one.
    """
    names = scn.bus_names()
    given = dict(channels or {})
    listed = ", ".join(names)
    for name in given:
        if name not in names:
            raise HilInitializationError(
                f"--bus {name}={given[name]}: {scn.name} has no bus {name!r} (buses: {listed})"
            )
    if len(names) == 1:
        name = names[0]
        if channel is not None and name in given and given[name] != channel:
            raise HilInitializationError(
                f"--channel {channel} and --bus {name}={given[name]}: two channels for one bus"
            )
        ch = given.get(name, channel)
        return [default(name) if ch is None and default is not None else ch]
    if channel is not None:
        raise HilInitializationError(
            f"--channel {channel}: {scn.name} has {len(names)} buses ({listed}); give each "
            "its channel with --bus NAME=CHANNEL"
        )
    out: list[str | None] = []
    for name in names:
        ch = given.get(name)
        if ch is None and default is not None:
            ch = default(name)
        if ch is None:
            raise HilInitializationError(
                f"bus {name!r} of {scn.name} has no channel (give it one: --bus {name}=CHANNEL)"
            )
        out.append(ch)
    return out
