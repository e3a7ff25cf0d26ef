"""Run ids and per-run seeds of a batch.

A run's id is a hash of everything that decides its outcome (the resolved scenario, its
faults, its seed and the batch's own settings), so a rerun recognises what is already done
whichever command, order or machine produced it. Per-run seeds come from one
:class:`numpy.random.SeedSequence` of the batch seed, spawned once per run: independent
streams, never the same seed in every task.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

import numpy as np

#: hex digits of a run id (64 bits: a collision in 10⁶ runs has odds ~3·10⁻⁸)
ID_HEX = 16


def _canonical(x: Any) -> Any:
    """JSON-able, order-independent form of ``x`` (floats by ``repr``: exact)."""
    if isinstance(x, dict):
        return {str(k): _canonical(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, list | tuple):
        return [_canonical(v) for v in x]
    if isinstance(x, bool) or x is None or isinstance(x, int | str):
        return x
    if isinstance(x, float):
        return repr(x) if not math.isfinite(x) else float(x)
    if isinstance(x, np.generic):
        return _canonical(x.item())
    return repr(x)


def run_id(kind: str, scenario: dict[str, Any], faults: Any, seed: int, **extra: Any) -> str:
    """The id of one run: a hash of its kind, resolved scenario, faults, seed and settings.

    Parameters
    ----------
    kind
        The batch's command (``campaign``, ``montecarlo``, …): equal inputs under another
        judge are another run.
    scenario
        The resolved scenario (``Scenario.model_dump(mode="json")``).
    faults
        The run's faults (mappings as the schema takes them).
    seed
        The run's seed.
    **extra
        Everything else that decides the outcome (fault onset, duration, …).
    """
    doc = _canonical(
        {"kind": kind, "scenario": scenario, "faults": faults, "seed": int(seed), "extra": extra}
    )
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:ID_HEX]


def spawn_seeds(batch_seed: int, n: int) -> list[int]:
    """``n`` run seeds (0 … 2³²−1) from ``SeedSequence(batch_seed).spawn(n)``.

    Run j's seed depends only on the batch seed and j, so a batch of 40 and a batch of
    400 share their first 40 runs.
    """
    children = np.random.SeedSequence(batch_seed).spawn(n)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


def child_rng(batch_seed: int, j: int) -> np.random.Generator:
    """The random generator of run j's *sampling* (its schedule and parameter errors).

    A second spawn level under run j's child sequence, so the sample and the run's own
    seed (sensor noise) are independent streams.
    """
    child = np.random.SeedSequence(batch_seed).spawn(j + 1)[j]
    return np.random.default_rng(child.spawn(1)[0])
