"""The team supervisor: RUN for everyone, STOP for everyone once one robot drops out.

The object is rigid: when one robot leaves RUN (safe stop, fault, restart) or
falls silent, the others cannot carry on alone — they would drag it. The
supervisor watches every robot's ``R{i}_Status`` heartbeat (state-based
commands, repeated every Supervisor cycle and sent at once on a change)
and requests STOP for the whole team; each controller then brakes with
dissipative torques only. A latched STOP is lifted only by an operator
(a new run, or RESET then RUN from outside).
"""

from __future__ import annotations

import can

from config import Scenario
from dbc import Codec, MessageKind, NodeState, SupervisorCommand

K = MessageKind


class Supervisor:
    """Team-level supervisor fed by what the plant node receives.

    Parameters
    ----------
    scn : Scenario
    codec : Codec
    """

    def __init__(self, scn: Scenario, codec: Codec) -> None:
        self.n = scn.n_robots
        self.T_s = scn.timing.T_s
        self._tx = codec.sender(K.SUPERVISOR)
        self.every = max(1, round(codec.cycle_time_s(K.SUPERVISOR) / self.T_s))
        self.silent_after_s = codec.timeout_s(K.STATUS)
        self.command = SupervisorCommand.RUN
        self._started = [False] * self.n
        self.reason: str | None = None
        self.stopped_at: float | None = None
        self._changed = False

    def observe(self, t: float, states: list[int | None], status_t: list[float | None]) -> None:
        """Robots' last reported states and the times of their last status frames."""
        if self.command is not SupervisorCommand.RUN:
            return
        for i, (st, ts) in enumerate(zip(states, status_t, strict=True)):
            if st == NodeState.RUN:
                self._started[i] = True
            if not self._started[i]:
                continue
            why = None
            if st != NodeState.RUN:
                why = f"robot {i + 1} reports {NodeState(st).name if st is not None else '?'}"
            elif ts is None or t - ts > self.silent_after_s:
                why = f"robot {i + 1} is silent (no R{i + 1}_Status for > {self.silent_after_s} s)"
            if why:
                self.command = SupervisorCommand.STOP
                self.reason = why
                self.stopped_at = t
                self._changed = True
                return

    def frames(self, k: int) -> list[can.Message]:
        """The Supervisor frame of tick ``k``, if one is due (cycle or change)."""
        if k % self.every and not self._changed:
            return []
        self._changed = False
        return [
            self._tx.message(
                {"Command": int(self.command), "TargetMask": 0xFFFF}, timestamp=k * self.T_s
            )
        ]
