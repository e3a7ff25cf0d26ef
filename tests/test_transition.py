"""The node's state machine as a table: ``transition(state, events) → (state, actions)``."""

from __future__ import annotations

import itertools

import pytest

from dbc import NodeState as S
from dbc import SupervisorCommand as C
from firmware_model.faults import FATAL, STOPPING, FaultFlag
from firmware_model.transition import Actions, Events, transition

F = FaultFlag
NONE = F.NONE

# (state, supervisor, faults, sensors valid, require reset) → (next state, actions)
TABLE: list[tuple[S, C, FaultFlag, bool, bool, S, Actions]] = [
    # start-up
    (S.INIT, C.IDLE, NONE, False, False, S.INIT, Actions()),
    (S.INIT, C.IDLE, NONE, True, False, S.READY, Actions()),
    (S.INIT, C.RUN, NONE, True, False, S.RUN, Actions(entered_run=True)),
    (S.READY, C.IDLE, NONE, True, False, S.READY, Actions()),
    (S.READY, C.RUN, NONE, True, False, S.RUN, Actions(entered_run=True)),
    (S.RUN, C.RUN, NONE, True, False, S.RUN, Actions()),
    # after an unexpected restart: RUN only after a RESET
    (S.READY, C.RUN, NONE, True, True, S.READY, Actions()),
    (S.INIT, C.RESET, NONE, True, True, S.READY, Actions(clear_require_reset=True)),
    # stopping faults
    (S.RUN, C.RUN, F.FORCE_TIMEOUT, True, False, S.SAFE_STOP, Actions()),
    (S.RUN, C.RUN, F.SUPERVISOR_TIMEOUT, True, False, S.SAFE_STOP, Actions()),
    (S.RUN, C.RUN, F.MOTOR_OFF, True, False, S.SAFE_STOP, Actions()),
    (S.READY, C.RUN, F.ODOMETRY_TIMEOUT, True, False, S.INIT, Actions()),
    (S.INIT, C.RUN, F.PLANT_TIMEOUT, True, False, S.INIT, Actions()),
    (S.SAFE_STOP, C.RUN, F.FORCE_TIMEOUT, True, False, S.SAFE_STOP, Actions()),
    # a team STOP
    (S.RUN, C.STOP, NONE, True, False, S.SAFE_STOP, Actions()),
    (S.READY, C.STOP, NONE, True, False, S.READY, Actions()),
    (S.SAFE_STOP, C.RUN, NONE, True, False, S.SAFE_STOP, Actions()),  # no way back but RESET
    # fatal faults, from any state
    (S.RUN, C.RUN, F.NONFINITE, True, False, S.FAULT, Actions()),
    (S.READY, C.RUN, F.SPOOFED_COMMAND, True, False, S.FAULT, Actions()),
    (S.SAFE_STOP, C.STOP, F.NONFINITE | F.FORCE_TIMEOUT, True, False, S.FAULT, Actions()),
    (S.RUN, C.ESTOP, NONE, True, False, S.FAULT, Actions(raise_faults=F.ESTOP)),
    (S.INIT, C.ESTOP, NONE, False, False, S.FAULT, Actions(raise_faults=F.ESTOP)),
    # RESET clears SAFE_STOP and FAULT (and the faults with them)
    (S.FAULT, C.RESET, F.ESTOP, True, False, S.READY, Actions(F.NONE, True, True)),
    (S.SAFE_STOP, C.RESET, F.FORCE_TIMEOUT, True, False, S.READY, Actions(F.NONE, True, True)),
    (S.SAFE_STOP, C.RESET, F.FORCE_TIMEOUT, False, True, S.INIT, Actions(F.NONE, True, True)),
    (S.RUN, C.RESET, NONE, True, False, S.RUN, Actions(clear_require_reset=True)),
    # a latched fault stays until RESET
    (S.FAULT, C.RUN, F.ESTOP, True, False, S.FAULT, Actions()),
    (S.FAULT, C.RUN, NONE, True, False, S.FAULT, Actions()),
]


@pytest.mark.parametrize(("state", "sup", "faults", "valid", "req", "want", "acts"), TABLE)
def test_transition_table(
    state: S, sup: C, faults: FaultFlag, valid: bool, req: bool, want: S, acts: Actions
) -> None:
    got, actions = transition(state, Events(sup, faults, valid, req))
    assert (got, actions) == (want, acts)


def test_unlatched_fault_returns_at_once() -> None:
    assert transition(S.FAULT, Events(C.IDLE, NONE, True), fault_latching=False)[0] is S.READY
    assert transition(S.FAULT, Events(C.IDLE, NONE, True), fault_latching=True)[0] is S.FAULT


def test_every_combination_has_a_defined_and_safe_answer() -> None:
    """Over all states × commands × flag classes: never RUN with a stopping or fatal fault
    latched, never *into* RUN without valid sensors or a RUN command, and a fatal fault
    always ends in FAULT."""
    classes = [NONE, F.FORCE_TIMEOUT, F.NONFINITE, F.E2E_CRC, STOPPING, FATAL]
    n = 0
    for st, sup, flt, valid, req in itertools.product(S, C, classes, (False, True), (False, True)):
        got, act = transition(st, Events(sup, flt, valid, req))
        latched = NONE if act.clear_faults else flt | act.raise_faults
        if got is S.RUN:
            assert not latched & (STOPPING | FATAL), (st, sup, flt)
            if st is not S.RUN:
                assert valid and sup is C.RUN and not req, (st, sup, flt, valid, req)
        if latched & FATAL:
            assert got is S.FAULT
        n += 1
    assert n == len(S) * len(C) * len(classes) * 4
