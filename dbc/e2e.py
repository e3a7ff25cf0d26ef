"""AUTOSAR E2E Profile 11 state machines (sender counter, receiver check).

The CRC itself is never computed here: protection and CRC verification are delegated to
``autosar-e2e`` (:func:`e2e.p11.e2e_p11_protect` / :func:`e2e.p11.e2e_p11_check`) in
``E2E_P11_DATAID_BOTH`` mode with the library's default header layout, which is the layout the
DBC contract enforces: ``CRC`` at bit 0 (8 bits, byte 0), ``Counter`` at bit 8 (4 bits, low nibble
of byte 1). The library defines the CRC as CRC-8/SAE-J1850 (polynomial 0x1D) with start value
0x00 and no final XOR over ``data_id & 0xFF, data_id >> 8, payload[1:]``; expressed with
:func:`e2e.crc.calculate_crc8` that is
``calculate_crc8(bytes([lo, hi]) + payload[1:], start_value=0xFF, first_call=False) ^ 0xFF``.

All state lives in :class:`E2ESender` / :class:`E2EReceiver` objects (one per message and
node); there is no module-level mutable state.

Sender: the alive counter starts at 0 and is incremented by one modulo 15 (range 0..14) per
protected frame. Receiver (:meth:`E2EReceiver.check`), for a frame of the right length and a
correct CRC, with ``delta = (counter - last_counter) mod 15``:

- first frame: :attr:`E2EStatus.INITIAL`;
- ``delta == 0``: :attr:`E2EStatus.REPEATED` (stale data);
- ``delta == 1``: :attr:`E2EStatus.OK`;
- ``2 <= delta <= max_delta``: :attr:`E2EStatus.OK_SOME_LOST` with ``lost = delta - 1``;
- ``delta > max_delta``: :attr:`E2EStatus.WRONG_SEQUENCE`; the receiver resynchronises on the
  received counter (as AUTOSAR P11 does), so the next consecutive frame is ``OK`` again.

A wrong length gives :attr:`E2EStatus.WRONG_LENGTH`, a CRC mismatch (including a wrong data id
and the invalid counter value 15, which the library rejects) :attr:`E2EStatus.WRONG_CRC`; both
leave the receiver state unchanged. ``check`` never raises for any bytes-like input.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

from e2e.p11 import e2e_p11_check, e2e_p11_protect

from dbc.errors import DbcError

__all__ = [
    "COUNTER_MODULO",
    "DEFAULT_MAX_DELTA",
    "E2EReceiver",
    "E2EResult",
    "E2ESender",
    "E2EStatus",
    "protect",
    "verify_crc",
]

COUNTER_MODULO = 15
"""The P11 alive counter counts 0..14 and wraps to 0 (15 is invalid)."""

DEFAULT_MAX_DELTA = 3
"""Default largest accepted counter jump (2 frames lost) before ``WRONG_SEQUENCE``."""

_NEXT = tuple((c + 1) % COUNTER_MODULO for c in range(COUNTER_MODULO))
_LAST_BEFORE_FIRST = COUNTER_MODULO - 1  # so that the first protected frame carries counter 0


class E2EStatus(enum.Enum):
    """Outcome of checking one received frame."""

    OK = "OK"
    """CRC correct, counter incremented by exactly one."""
    INITIAL = "INITIAL"
    """CRC correct, first frame since construction or :meth:`E2EReceiver.reset`."""
    REPEATED = "REPEATED"
    """CRC correct, same counter as the previous accepted frame (stale data)."""
    OK_SOME_LOST = "OK_SOME_LOST"
    """CRC correct, counter jumped by 2..max_delta; :attr:`E2EResult.lost` frames were lost."""
    WRONG_SEQUENCE = "WRONG_SEQUENCE"
    """CRC correct, counter jumped by more than max_delta."""
    WRONG_CRC = "WRONG_CRC"
    """CRC mismatch (corruption, wrong data id / masquerading, or counter value 15)."""
    WRONG_LENGTH = "WRONG_LENGTH"
    """Payload length differs from the message's DLC."""
    UNPROTECTED = "UNPROTECTED"
    """The message has no E2E protection; only the length was checked (and it is right)."""


_USABLE = frozenset(
    {E2EStatus.OK, E2EStatus.INITIAL, E2EStatus.OK_SOME_LOST, E2EStatus.UNPROTECTED}
)


class E2EResult(NamedTuple):
    """Result of :meth:`E2EReceiver.check`.

    Attributes
    ----------
    status : E2EStatus
        The check outcome.
    counter : int or None
        The received alive counter (0..14); ``None`` when the frame was rejected before the
        counter could be trusted (wrong length, wrong CRC) or the message is unprotected.
    lost : int
        Number of frames lost in between (``delta - 1``) for ``OK_SOME_LOST``, else 0.
    """

    status: E2EStatus
    counter: int | None = None
    lost: int = 0

    @property
    def ok(self) -> bool:
        """Whether the frame carries fresh, trustworthy data.

        True for ``OK``, ``INITIAL``, ``OK_SOME_LOST`` and ``UNPROTECTED``.
        """
        return self.status in _USABLE


_WRONG_LENGTH = E2EResult(E2EStatus.WRONG_LENGTH)
_WRONG_CRC = E2EResult(E2EStatus.WRONG_CRC)
_UNPROTECTED = E2EResult(E2EStatus.UNPROTECTED)


def _check_data_id(data_id: int) -> int:
    if isinstance(data_id, bool) or not isinstance(data_id, int) or not 0 <= data_id <= 0xFFFF:
        raise DbcError(f"E2E data id {data_id!r} is outside [0, 65535]")
    return data_id


def protect(buf: bytearray, data_id: int, counter: int) -> None:
    """Write ``counter`` and the P11 CRC into ``buf`` in place (stateless helper).

    Parameters
    ----------
    buf : bytearray
        The complete payload (at least 2 bytes); byte 0 receives the CRC, the low nibble of
        byte 1 the counter. All other bits are left untouched.
    data_id : int
        The message's E2E data id (0..65535).
    counter : int
        Alive counter to send, 0..14.

    Raises
    ------
    DbcError
        If the counter, the data id or the buffer length is invalid.
    """
    _check_data_id(data_id)
    if isinstance(counter, bool) or not isinstance(counter, int) or not 0 <= counter <= 14:
        raise DbcError(f"E2E counter {counter!r} is outside [0, 14]")
    if len(buf) < 2:
        raise DbcError(f"E2E protected payload needs at least 2 bytes, got {len(buf)}")
    buf[1] = (buf[1] & 0xF0) | counter
    e2e_p11_protect(buf, data_id, increment_counter=False)


def verify_crc(data: bytes | bytearray | memoryview, data_id: int) -> bool:
    """Return whether ``data`` carries a valid P11 CRC for ``data_id`` (stateless).

    Payloads shorter than 2 bytes (no room for the E2E header) and the invalid counter value
    15 give ``False``. Never raises for bytes-like input.
    """
    if len(data) < 2:
        return False
    buf = data if type(data) is bytearray else bytearray(data)
    return bool(e2e_p11_check(buf, data_id))


class E2ESender:
    """Sender side of E2E P11: owns the alive counter of one message.

    Parameters
    ----------
    data_id : int or None
        E2E data id of the message, ``None`` for an unprotected message (then :meth:`protect`
        is refused and :attr:`next_counter` is ``None``).

    Notes
    -----
    The compiled encoders of :mod:`dbc.codec` inline :meth:`protect` for speed: they pack the
    previous counter (``_last``) into the counter nibble and let ``e2e_p11_protect`` increment
    it (its default ``increment_counter=True``), then advance ``_last``. Both paths produce the
    same counter sequence 0, 1, ..., 14, 0, ...
    """

    __slots__ = ("_data_id", "_last")

    def __init__(self, data_id: int | None) -> None:
        self._data_id = None if data_id is None else _check_data_id(data_id)
        self._last = _LAST_BEFORE_FIRST

    @property
    def data_id(self) -> int | None:
        """E2E data id, or ``None`` for an unprotected message."""
        return self._data_id

    @property
    def next_counter(self) -> int | None:
        """Alive counter the next protected frame will carry (``None`` if unprotected)."""
        return None if self._data_id is None else _NEXT[self._last]

    def reset(self) -> None:
        """Restart the counter sequence at 0 (node restart)."""
        self._last = _LAST_BEFORE_FIRST

    def protect(self, buf: bytearray) -> int:
        """Write the next counter and the CRC into ``buf`` in place and advance the counter.

        Parameters
        ----------
        buf : bytearray
            Complete payload of the message.

        Returns
        -------
        int
            The counter written into the frame.

        Raises
        ------
        DbcError
            If the message is not E2E protected or ``buf`` is shorter than 2 bytes.
        """
        if self._data_id is None:
            raise DbcError("cannot E2E-protect a frame of an unprotected message")
        counter = _NEXT[self._last]
        protect(buf, self._data_id, counter)
        self._last = counter
        return counter


def _build_rows(max_delta: int) -> tuple[tuple[E2EResult, ...], ...]:
    """Precompute, for each previous counter, the result for each received counter."""
    rows = []
    for last in range(COUNTER_MODULO):
        row = []
        for counter in range(COUNTER_MODULO):
            delta = (counter - last) % COUNTER_MODULO
            if delta == 0:
                row.append(E2EResult(E2EStatus.REPEATED, counter))
            elif delta == 1:
                row.append(E2EResult(E2EStatus.OK, counter))
            elif delta <= max_delta:
                row.append(E2EResult(E2EStatus.OK_SOME_LOST, counter, delta - 1))
            else:
                row.append(E2EResult(E2EStatus.WRONG_SEQUENCE, counter))
        rows.append(tuple(row))
    return tuple(rows)


_INITIAL_ROW = tuple(E2EResult(E2EStatus.INITIAL, c) for c in range(COUNTER_MODULO))


class E2EReceiver:
    """Receiver side of E2E P11: checks length, CRC and counter sequence of one message.

    Parameters
    ----------
    data_id : int or None
        E2E data id of the message, ``None`` for an unprotected message (then :meth:`check`
        only verifies the length and returns ``UNPROTECTED``).
    length : int
        Expected payload length (the DLC).
    max_delta : int, optional
        Largest counter jump still accepted as ``OK_SOME_LOST`` (1..14, default 3: up to two
        lost frames). ``1`` makes every loss a ``WRONG_SEQUENCE``.
    """

    __slots__ = ("_data_id", "_last", "_length", "_max_delta", "_row", "_rows")

    def __init__(self, data_id: int | None, length: int, *, max_delta: int = DEFAULT_MAX_DELTA):
        if (
            isinstance(max_delta, bool)
            or not isinstance(max_delta, int)
            or not (1 <= max_delta <= COUNTER_MODULO - 1)
        ):
            raise DbcError(f"E2E max_delta {max_delta!r} is outside [1, {COUNTER_MODULO - 1}]")
        if data_id is not None:
            _check_data_id(data_id)
            if length < 2:
                raise DbcError(f"E2E protected payload needs at least 2 bytes, got {length}")
        self._data_id = data_id
        self._length = length
        self._max_delta = max_delta
        self._rows = _build_rows(max_delta)
        self._row = _INITIAL_ROW
        self._last: int | None = None

    @property
    def data_id(self) -> int | None:
        """E2E data id, or ``None`` for an unprotected message."""
        return self._data_id

    @property
    def max_delta(self) -> int:
        """Largest counter jump accepted as ``OK_SOME_LOST``."""
        return self._max_delta

    @property
    def last_counter(self) -> int | None:
        """Counter of the last frame with a correct CRC, ``None`` before the first one."""
        return self._last

    def reset(self) -> None:
        """Forget the counter history: the next valid frame is ``INITIAL`` again."""
        self._row = _INITIAL_ROW
        self._last = None

    def mark(self) -> tuple[object, int | None]:
        """The counter state now, for :meth:`rewind`."""
        return self._row, self._last

    def rewind(self, mark: tuple[object, int | None]) -> None:
        """Put the counter state back to ``mark`` (from :meth:`mark`).

        For a frame the receiver rejects for its *content* as one from the past (a
        replayed or reordered SYNC whose tick is not newer): it must not move the
        sequence, or the genuine frame after it would look out of sequence.
        """
        self._row, self._last = mark  # type: ignore[assignment]

    def check(self, data: bytes | bytearray | memoryview) -> E2EResult:
        """Check one received payload and update the counter state.

        Parameters
        ----------
        data : bytes-like
            The received payload.

        Returns
        -------
        E2EResult
            Status, received counter and lost-frame count. Never raises for bytes-like input.
        """
        if len(data) != self._length:
            return _WRONG_LENGTH
        data_id = self._data_id
        if data_id is None:
            return _UNPROTECTED
        if type(data) is not bytearray:
            data = bytearray(data)  # the library insists on a writable buffer
        if not e2e_p11_check(data, data_id):
            return _WRONG_CRC
        counter = data[1] & 0x0F
        self._last = counter
        result = self._row[counter]
        self._row = self._rows[counter]
        return result
