"""JSON reports: one rule for what JSON cannot hold (NaN and ∞ become ``null``).

Every report and summary the project writes — a daemon's ``r{i}.json`` and
``plant.json``, a run's ``summary.json``, ``check-gains --json`` — goes
through :func:`json_safe`, so "no value" reads the same everywhere.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def json_safe(x: Any) -> Any:
    """``x`` with every non-finite float replaced by ``None`` (JSON has no NaN or ∞).

    Mappings and sequences are converted recursively (tuples become lists);
    numpy scalars become Python floats.
    """
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        f = float(x)
        return f if math.isfinite(f) else None
    return x


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON (non-finite floats as ``null``)."""
    path.write_text(json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")
