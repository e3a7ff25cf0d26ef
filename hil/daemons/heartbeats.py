"""The plant's watch on each robot's ``R{i}_Status`` heartbeat: motors off while it is gone.

A robot whose heartbeat has been missing for ``timeout_s`` (``dbc.HEARTBEAT_MISSES``
Status cycles, and at least the robot's own motor watchdog, which would cut the
torque anyway) gets its emulated motor driver disabled until the heartbeat
returns. Lockstep judges by ticks (the plant's time), realtime by the wall clock.
"""

from __future__ import annotations

import logging
from typing import Any

from dbc import PlantState
from hil.emulator.node import PlantNode

log = logging.getLogger(__name__)


class HeartbeatWatch:
    """Per robot: when its last status came, and whether the plant cut its motors for it.

    Parameters
    ----------
    plant : PlantNode
        Whose motor drivers are switched.
    timeout_s : float
        Heartbeat silence that cuts the motors (s).
    events : list of dict
        Where lost/restored events are appended (the daemon's report).
    """

    def __init__(self, plant: PlantNode, timeout_s: float, events: list[dict[str, Any]]) -> None:
        self.plant = plant
        self.n = plant.n
        self.timeout_s = timeout_s
        self.T_s = plant.T_s
        self._ticks = max(1, round(timeout_s / plant.T_s))
        self.events = events
        self.last_tick: list[int | None] = [None] * self.n
        self.last_wall: list[float | None] = [None] * self.n
        self.lost = [False] * self.n
        self._disabled_by_us = [False] * self.n

    def seen(self, i: int, wall: float) -> None:
        """Robot ``i`` (0-based) sent a valid status now."""
        self.last_tick[i] = self.plant.tick
        self.last_wall[i] = wall
        if self.lost[i]:
            self._switch(i, lost=False)

    def check(self, k: int, now: float | None) -> None:
        """At plant tick ``k`` (lockstep, ``now`` None) or wall time ``now`` (realtime)."""
        for i in range(self.n):
            if self.lost[i]:
                continue
            if now is None:
                last_k = self.last_tick[i]
                if last_k is not None and k - last_k > self._ticks:
                    self._switch(i, lost=True)
            else:
                last_w = self.last_wall[i]
                if last_w is not None and now - last_w > self.timeout_s:
                    self._switch(i, lost=True)

    def _switch(self, i: int, *, lost: bool) -> None:
        k = self.plant.tick
        self.lost[i] = lost
        d = self.plant.drivers[i]
        if lost:
            log.warning(
                "plant: R%d_Status heartbeat lost at t = %.3f s: robot %d's motors off",
                i + 1,
                k * self.T_s,
                i + 1,
            )
            if d.enabled:
                d.enabled = False
                self._disabled_by_us[i] = True
        else:
            log.warning("plant: R%d_Status heartbeat back at t = %.3f s", i + 1, k * self.T_s)
            if self._disabled_by_us[i] and self.plant.state != PlantState.ESTOP:
                d.enabled = True
            self._disabled_by_us[i] = False
        event = "heartbeat_lost" if lost else "heartbeat_restored"
        self.events.append({"robot": i + 1, "event": event, "tick": k, "t_s": k * self.T_s})
