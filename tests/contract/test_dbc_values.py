"""The IntEnums of ``dbc.values`` are the DBC's value tables, name for name, number for number."""

from __future__ import annotations

import enum

import pytest

import dbc
from dbc.values import VALUE_TABLES


@pytest.mark.parametrize(("key", "enum_cls"), sorted(VALUE_TABLES.items(), key=str))
def test_enum_equals_the_value_table_of_every_frame(
    codec: dbc.Codec, key: tuple[dbc.MessageKind, str], enum_cls: type[enum.IntEnum]
) -> None:
    kind, signal = key
    want = {int(m): m.name for m in enum_cls}
    robots = codec.robots if kind.per_robot else [None]
    for r in robots:
        spec = codec.message_spec(kind, r)
        table = {int(v): str(n) for v, n in codec.choices(kind, signal).items()}
        assert table == want, f"{spec.name}.{signal}: DBC {table} != {enum_cls.__name__} {want}"
        db_sig = codec.database.get_message_by_name(spec.name).get_signal_by_name(signal)
        assert {int(v): str(n) for v, n in db_sig.choices.items()} == want, spec.name


def test_a_renamed_value_is_caught(codec: dbc.Codec) -> None:
    """The comparison above can fail: a DBC whose STOP is called HALT differs."""
    text = dbc.default_dbc_path().read_text().replace('2 "STOP"', '2 "HALT"')
    other = dbc.load_string(text)
    choices = other.choices(dbc.MessageKind.SUPERVISOR, "Command")
    table = {int(v): str(n) for v, n in choices.items()}
    assert table != {int(m): m.name for m in dbc.SupervisorCommand}


def test_every_value_table_of_the_dbc_has_an_enum(codec: dbc.Codec) -> None:
    """No signal carries named values that the code would have to spell as numbers."""
    with_tables = set()
    for spec in codec.messages:
        for name in codec.signal_names(spec.kind):
            if codec.choices(spec.kind, name):
                with_tables.add((spec.kind, name))
    assert with_tables == set(VALUE_TABLES)
