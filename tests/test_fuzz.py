"""Decoder fuzz: ≥ 100 000 arbitrary frames through every receive path, no exception escapes."""

from __future__ import annotations

import random

import can
from hypothesis import given, settings
from hypothesis import strategies as st

import config
import dbc
from dbc import DecodeError
from firmware_model import ControllerNode
from hil.emulator.node import PlantNode

CODEC = dbc.load_file()
SCN = config.load_file("triangle3")
IDS = sorted(m.frame_id for m in CODEC.messages)
BATCH = 1000
EXAMPLES = 110  # × BATCH frames = 110 000

_counted = {"frames": 0}


def _valid(rng: random.Random) -> can.Message:
    """A well-formed frame of a random kind, to mutate from."""
    spec = rng.choice(CODEC.messages)
    tx = CODEC.sender(spec.kind, spec.robot)
    vals = {}
    for name in CODEC.signal_names(spec.kind):
        lo, hi = CODEC.signal_range(spec.kind, name)
        s = CODEC.signal(spec.kind, name)
        v = rng.uniform(lo, hi)
        vals[name] = round(v) if s.scale == 1 and s.offset == 0 else v
    return tx.message(vals)


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=EXAMPLES, deadline=None, derandomize=False)
def test_no_exception_escapes_any_receive_path(seed: int) -> None:
    rng = random.Random(seed)
    nodes = [ControllerNode(SCN, i + 1, CODEC) for i in range(SCN.n_robots)]
    plant = PlantNode(SCN, CODEC)
    for k in range(BATCH):
        r = rng.random()
        if r < 0.4:  # a valid frame, mutated: bit flips, truncation, extension
            m = _valid(rng)
            data = bytearray(m.data)
            for _ in range(rng.randint(0, 4)):
                if data:
                    data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            if rng.random() < 0.2:
                data = data[: rng.randint(0, len(data))]
            elif rng.random() < 0.1:
                data += bytes(rng.randint(1, 8 - len(data)) if len(data) < 8 else 0)
            fid = m.arbitration_id
        else:  # arbitrary bytes on a known or random id
            fid = rng.choice(IDS) if r < 0.8 else rng.randrange(0x800)
            data = bytearray(rng.randbytes(rng.randint(0, 8)))
        msg = can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False)
        for stateless in (CODEC.decode, CODEC.verify_crc):
            try:
                stateless(fid, bytes(data))
            except DecodeError:
                pass  # the one exception the stateless codec may raise
        for nd in nodes:
            if nd.receive(msg, k * 0.002) is not None:
                nd.step(k * 0.002)
        plant.receive(msg)
        _counted["frames"] += 1
    assert all(nd.counters.ticks >= 0 for nd in nodes)


def test_fuzz_saw_at_least_100k_frames() -> None:
    """Runs after the fuzz test (file order): the budget was really spent."""
    assert _counted["frames"] >= 100_000
