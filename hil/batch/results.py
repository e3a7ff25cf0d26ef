"""The results table of a batch: one Parquet file, one row per finished run.

Columns: ``run_id``, ``batch`` (the command), ``label``, ``seed``, ``verdict``, ``failed``,
``score`` (how close the run came to failing: its worst measured/limit ratio, > 1 failed),
``wall_s``, every scalar number of the run's row as a float column, and ``row_json`` (the
whole row, exact). Parquet files are written whole, so an append writes the old rows and
the new ones to ``FILE.tmp`` and renames it over ``FILE`` (atomic on POSIX): a batch killed
at any instant leaves the table as it was after its last finished task, never half a file.
A file that is not such a table is refused before anything is written.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.errors import HilInitializationError

#: columns every results table has (a file without them is not one)
REQUIRED = ("run_id", "batch", "label", "seed", "verdict", "failed", "score", "row_json")


@dataclass(frozen=True, slots=True)
class Finished:
    """A finished run as the engine hands it to the table."""

    run_id: str
    batch: str
    label: str
    seed: int
    row: dict[str, Any]
    failed: bool
    score: float
    wall_s: float


def _scalars(row: dict[str, Any]) -> dict[str, float]:
    """The row's scalar numbers (bools as 0/1), as float columns (None → NaN)."""
    out: dict[str, float] = {}
    for k, v in row.items():
        if isinstance(v, bool):
            out[k] = float(v)
        elif isinstance(v, int | float):
            out[k] = float(v)
    return out


class ResultsTable:
    """A Parquet results table on disk (created by the first append).

    Parameters
    ----------
    path
        The ``.parquet`` file. An existing file is read at once: one that is not a results
        table raises :class:`~hil.errors.HilInitializationError` and is left untouched.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._rows: list[dict[str, Any]] = []
        if self.path.exists():
            self._rows = read_rows(self.path)

    @property
    def done(self) -> set[str]:
        """Ids of the runs already in the table."""
        return {r["run_id"] for r in self._rows}

    def rows(self) -> list[dict[str, Any]]:
        """Every run's record (the table's columns, ``row`` the run's own row)."""
        return list(self._rows)

    def append(self, finished: Iterable[Finished]) -> None:
        """Add finished runs (an id already present is replaced: a rerun's newer row)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        new = [_record(f) for f in finished]
        if not new:
            return
        ids = {r["run_id"] for r in new}
        self._rows = [r for r in self._rows if r["run_id"] not in ids] + new
        cols = sorted({k for r in self._rows for k in r["metrics"]})
        data: dict[str, list[Any]] = {k: [r[k] for r in self._rows] for k in REQUIRED[:-1]}
        data["wall_s"] = [r["wall_s"] for r in self._rows]
        for c in cols:
            data[f"m.{c}"] = [r["metrics"].get(c, math.nan) for r in self._rows]
        data["row_json"] = [json.dumps(r["row"], default=str) for r in self._rows]
        table = pa.table(data)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)


def _record(f: Finished) -> dict[str, Any]:
    return {
        "run_id": f.run_id,
        "batch": f.batch,
        "label": f.label,
        "seed": int(f.seed),
        "verdict": str(f.row.get("verdict", "")),
        "failed": bool(f.failed),
        "score": float(f.score),
        "wall_s": float(f.wall_s),
        "metrics": _scalars(f.row),
        "row": f.row,
    }


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """Every record of a results table; a file that is not one is a one-line error."""
    import pyarrow.parquet as pq

    p = Path(path)
    try:
        table = pq.read_table(p)
    except OSError as e:
        raise HilInitializationError(f"results {p}: cannot read it ({e.strerror or e})") from None
    except Exception as e:  # pyarrow's ArrowInvalid and kin: not a Parquet file
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise HilInitializationError(
            f"results {p}: not a Parquet results table ({first})"
        ) from None
    missing = [c for c in REQUIRED if c not in table.column_names]
    if missing:
        raise HilInitializationError(
            f"results {p}: not a results table (missing column(s) {', '.join(missing)})"
        )
    out = []
    d = table.to_pydict()
    for j in range(table.num_rows):
        try:
            row = json.loads(d["row_json"][j])
        except (TypeError, ValueError):
            raise HilInitializationError(
                f"results {p}: row {j} (run_id {d['run_id'][j]}): row_json is not JSON"
            ) from None
        rec = {k: d[k][j] for k in REQUIRED[:-1]}
        rec["wall_s"] = d["wall_s"][j] if "wall_s" in d else math.nan
        rec["metrics"] = {c[2:]: d[c][j] for c in d if c.startswith("m.")}
        rec["row"] = row
        out.append(rec)
    return out


def summarize(records: list[dict[str, Any]], worst: int = 10) -> dict[str, Any]:
    """Counts by verdict (the verdict's kind: the text before ':') and the worst runs."""
    counts: dict[str, int] = {}
    for r in records:
        key = str(r["verdict"]).split(":")[0]
        counts[key] = counts.get(key, 0) + 1
    ranked = sorted(
        records,
        key=lambda r: (not r["failed"], -(r["score"] if math.isfinite(r["score"]) else -1e300)),
    )
    return {
        "runs": len(records),
        "failed": sum(1 for r in records if r["failed"]),
        "by_verdict": dict(sorted(counts.items(), key=lambda kv: -kv[1])),
        "worst": ranked[:worst],
    }
