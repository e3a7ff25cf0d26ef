"""E2E Profile 11 sender counter and receiver state machine."""

from __future__ import annotations

import pytest
from e2e.p11 import e2e_p11_protect

import dbc
from dbc import E2EResult, E2EStatus, MessageKind
from dbc.e2e import E2EReceiver, E2ESender, protect, verify_crc

S = E2EStatus
MOTOR = {"Mode": 1, "TorqueRight": 0.5, "TorqueLeft": -0.25}


def frames(codec: dbc.Codec, count: int, robot: int = 1) -> list[bytes]:
    """``count`` consecutive MotorCmd frames with counters 0, 1, 2, ... (mod 15)."""
    tx = codec.sender(MessageKind.MOTOR_CMD, robot)
    return [tx.encode(MOTOR) for _ in range(count)]


def statuses(rx: dbc.Receiver, sequence: list[bytes]) -> list[tuple[E2EStatus, int | None, int]]:
    return [tuple(rx.check(f)) for f in sequence]  # type: ignore[misc]


def test_sender_counter_sequence_and_wrap(codec: dbc.Codec) -> None:
    tx = codec.sender(MessageKind.MOTOR_CMD, 1)
    assert tx.next_counter == 0
    counters = [tx.encode(MOTOR)[1] & 0x0F for _ in range(32)]
    assert counters == [i % 15 for i in range(32)]
    assert max(counters) == 14
    tx.reset()
    assert tx.next_counter == 0
    assert tx.encode(MOTOR)[1] & 0x0F == 0


def test_senders_do_not_share_counters(codec: dbc.Codec) -> None:
    a = codec.sender(MessageKind.MOTOR_CMD, 1)
    b = codec.sender(MessageKind.MOTOR_CMD, 1)
    a.encode(MOTOR)
    a.encode(MOTOR)
    assert (a.next_counter, b.next_counter) == (2, 0)


def test_in_order_sequence(codec: dbc.Codec) -> None:
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert rx.last_counter is None
    assert statuses(rx, frames(codec, 4)) == [
        (S.INITIAL, 0, 0),
        (S.OK, 1, 0),
        (S.OK, 2, 0),
        (S.OK, 3, 0),
    ]
    assert rx.last_counter == 3


def test_wrap_14_to_0_is_ok(codec: dbc.Codec) -> None:
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    results = [rx.check(f) for f in frames(codec, 40)]
    assert results[0].status is S.INITIAL
    assert all(r.status is S.OK for r in results[1:])
    assert [r.counter for r in results[13:17]] == [13, 14, 0, 1]


def test_repeated(codec: dbc.Codec) -> None:
    f = frames(codec, 3)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert statuses(rx, [f[0], f[1], f[1], f[1], f[2]]) == [
        (S.INITIAL, 0, 0),
        (S.OK, 1, 0),
        (S.REPEATED, 1, 0),
        (S.REPEATED, 1, 0),
        (S.OK, 2, 0),
    ]
    assert not rx.check(f[2]).ok  # REPEATED is not usable


def test_lost_one_and_two(codec: dbc.Codec) -> None:
    f = frames(codec, 8)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert statuses(rx, [f[0], f[2], f[5], f[6]]) == [
        (S.INITIAL, 0, 0),
        (S.OK_SOME_LOST, 2, 1),
        (S.OK_SOME_LOST, 5, 2),
        (S.OK, 6, 0),
    ]


def test_lost_across_wrap(codec: dbc.Codec) -> None:
    f = frames(codec, 20)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert statuses(rx, [f[13], f[16]]) == [(S.INITIAL, 13, 0), (S.OK_SOME_LOST, 1, 2)]


def test_wrong_sequence_beyond_max_delta_then_resync(codec: dbc.Codec) -> None:
    f = frames(codec, 12)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert statuses(rx, [f[0], f[4], f[5], f[0 + 11]]) == [
        (S.INITIAL, 0, 0),
        (S.WRONG_SEQUENCE, 4, 0),  # delta 4 > max_delta 3
        (S.OK, 5, 0),  # resynchronised on the wrong-sequence counter
        (S.WRONG_SEQUENCE, 11, 0),
    ]
    # going backwards by one is a jump of 14 forward: wrong sequence
    assert rx.check(f[10]).status is S.WRONG_SEQUENCE


@pytest.mark.parametrize(
    ("max_delta", "jump", "expected"),
    [
        (1, 2, (S.WRONG_SEQUENCE, 2, 0)),
        (1, 1, (S.OK, 1, 0)),
        (2, 2, (S.OK_SOME_LOST, 2, 1)),
        (2, 3, (S.WRONG_SEQUENCE, 3, 0)),
        (14, 14, (S.OK_SOME_LOST, 14, 13)),
        (3, 3, (S.OK_SOME_LOST, 3, 2)),
    ],
)
def test_max_delta_configurable(
    codec: dbc.Codec, max_delta: int, jump: int, expected: tuple[E2EStatus, int, int]
) -> None:
    f = frames(codec, 15)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1, max_delta=max_delta)
    assert rx.max_delta == max_delta
    assert rx.check(f[0]).status is S.INITIAL
    assert tuple(rx.check(f[jump])) == expected


@pytest.mark.parametrize("max_delta", [0, 15, -1, 2.0, True])
def test_invalid_max_delta(codec: dbc.Codec, max_delta: object) -> None:
    with pytest.raises(dbc.DbcError, match="max_delta"):
        codec.receiver(MessageKind.MOTOR_CMD, 1, max_delta=max_delta)  # type: ignore[arg-type]


def test_default_max_delta(codec: dbc.Codec) -> None:
    assert dbc.DEFAULT_MAX_DELTA == 3
    assert codec.receiver(MessageKind.SYNC).max_delta == 3


@pytest.mark.parametrize("byte", range(6))
@pytest.mark.parametrize("bit", [0, 3, 7])
def test_corrupted_byte_is_wrong_crc_and_leaves_state(
    codec: dbc.Codec, byte: int, bit: int
) -> None:
    f = frames(codec, 3)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    rx.check(f[0])
    corrupted = bytearray(f[1])
    corrupted[byte] ^= 1 << bit
    result = rx.check(bytes(corrupted))
    assert result == E2EResult(S.WRONG_CRC, None, 0)
    assert not result.ok
    assert rx.last_counter == 0
    assert rx.check(f[1]).status is S.OK  # state untouched by the corrupted frame


def test_wrong_data_id_is_wrong_crc(codec: dbc.Codec) -> None:
    # R1 and R2 MotorCmd have the same layout and DLC but data ids 0x201 / 0x202
    frame_of_robot_1 = frames(codec, 1, robot=1)[0]
    rx2 = codec.receiver(MessageKind.MOTOR_CMD, 2)
    assert rx2.check(frame_of_robot_1).status is S.WRONG_CRC
    assert rx2.last_counter is None
    assert codec.receiver(MessageKind.MOTOR_CMD, 1).check(frame_of_robot_1).status is S.INITIAL


def test_truncated_and_extended_are_wrong_length(codec: dbc.Codec) -> None:
    f = frames(codec, 2)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert rx.check(f[0]).status is S.INITIAL
    for bad in (f[1][:5], f[1][:1], b"", f[1] + b"\x00"):
        assert rx.check(bad) == E2EResult(S.WRONG_LENGTH, None, 0)
    assert rx.check(f[1]).status is S.OK


def test_counter_15_is_rejected_as_wrong_crc(codec: dbc.Codec) -> None:
    # A frame whose CRC is correct over counter nibble 15: the library's P11 check refuses it.
    buf = bytearray(frames(codec, 1)[0])
    buf[1] |= 0x0F
    e2e_p11_protect(buf, 0x201, increment_counter=False)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert rx.check(bytes(buf)).status is S.WRONG_CRC


def test_receiver_reset(codec: dbc.Codec) -> None:
    f = frames(codec, 5)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    rx.check(f[0])
    rx.check(f[1])
    rx.reset()
    assert rx.last_counter is None
    assert rx.check(f[4]).status is S.INITIAL


def test_sender_restart_seen_by_receiver(codec: dbc.Codec) -> None:
    tx = codec.sender(MessageKind.MOTOR_CMD, 1)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    for _ in range(8):
        rx.check(tx.encode(MOTOR))
    tx.reset()  # node restart: counter back to 0, delta (0 - 7) mod 15 = 8
    assert tuple(rx.check(tx.encode(MOTOR))) == (S.WRONG_SEQUENCE, 0, 0)
    assert rx.check(tx.encode(MOTOR)).status is S.OK


def test_check_accepts_any_bytes_like(codec: dbc.Codec) -> None:
    f = frames(codec, 3)
    rx = codec.receiver(MessageKind.MOTOR_CMD, 1)
    assert rx.check(f[0]).status is S.INITIAL
    assert rx.check(bytearray(f[1])).status is S.OK
    assert rx.check(memoryview(f[2])).status is S.OK


def test_unprotected_receiver(codec: dbc.Codec) -> None:
    rx = codec.receiver(MessageKind.TIMING, 1)
    assert not rx.is_protected
    assert rx.check(bytes(8)) == E2EResult(S.UNPROTECTED, None, 0)
    assert rx.check(bytes(8)).ok
    assert rx.check(bytes(7)).status is S.WRONG_LENGTH
    tx = codec.sender(MessageKind.TIMING, 1)
    assert tx.next_counter is None
    with pytest.raises(dbc.DbcError, match="unprotected"):
        tx.protect(bytearray(8))


def test_result_ok_property() -> None:
    usable = {S.OK, S.INITIAL, S.OK_SOME_LOST, S.UNPROTECTED}
    for status in S:
        assert E2EResult(status).ok == (status in usable)


# --------------------------------------------------------------------------------------------
# the generic E2E layer (dbc.e2e) agrees with the compiled path
# --------------------------------------------------------------------------------------------


def test_generic_sender_protect_matches_compiled_encode(codec: dbc.Codec) -> None:
    tx = codec.sender(MessageKind.MOTOR_CMD, 3)
    generic = E2ESender(codec.data_id(MessageKind.MOTOR_CMD, 3))
    for _ in range(20):
        data = tx.encode(MOTOR)
        buf = bytearray(data)
        buf[0] = 0
        buf[1] &= 0xF0
        counter = generic.protect(buf)
        assert counter == data[1] & 0x0F
        assert bytes(buf) == data


def test_stateless_protect_and_verify() -> None:
    buf = bytearray(b"\x00\x10\xc4\x09\x1e\xfb")
    protect(buf, 0x201, 0)
    assert bytes(buf) == bytes.fromhex("b8 10 c4 09 1e fb")
    assert verify_crc(bytes(buf), 0x201)
    assert not verify_crc(bytes(buf), 0x202)
    assert not verify_crc(b"\xb8", 0x201)
    with pytest.raises(dbc.DbcError, match="counter 15"):
        protect(buf, 0x201, 15)
    with pytest.raises(dbc.DbcError, match="data id 65536"):
        protect(buf, 65536, 0)
    with pytest.raises(dbc.DbcError, match="at least 2 bytes"):
        protect(bytearray(1), 1, 0)


def test_generic_receiver() -> None:
    rx = E2EReceiver(0x201, 6)
    assert rx.data_id == 0x201
    buf = bytearray(b"\x00\x10\xc4\x09\x1e\xfb")
    protect(buf, 0x201, 7)
    assert tuple(rx.check(buf)) == (S.INITIAL, 7, 0)
    with pytest.raises(dbc.DbcError, match="at least 2 bytes"):
        E2EReceiver(1, 1)
