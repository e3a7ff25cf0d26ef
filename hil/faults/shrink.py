"""Shrinking a failing Monte Carlo run to a minimal reproducer.

Greedy, every candidate verified by a run: a candidate is kept only when it still fails
*the same way* (:func:`hil.faults.montecarlo.signature`: the same goals missed, the same
other reasons). In order: drop whole faults (fewest faults), reset parameter errors to the
scenario's own values, then per fault bisect its severity down (smallest magnitude), its
onset later and its duration shorter. The result is a valid reproducer by construction
(its last run failed that way); it is the smallest found within the budget, not a proven
minimum. Runs are deterministic (the seed is part of the sample), so replaying the
reproducer gives the same failure.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from config import Scenario
from hil.faults.montecarlo import (
    CLASSES,
    Draw,
    Sample,
    judge_scenario,
    onset,
    sample_scenario,
    signature,
)

#: bisection steps per dimension (severity, onset, duration)
BISECT_STEPS = 3


@dataclass
class Shrunk:
    """The outcome of shrinking one failing run."""

    original: Sample
    minimal: Sample
    signature: tuple[str, ...]
    row: dict[str, Any]
    runs: int
    steps: list[str] = field(default_factory=list)


def _judge(base: Scenario, s: Sample, duration_s: float | None) -> dict[str, Any]:
    scn = sample_scenario(base, s, duration_s)
    return judge_scenario(scn, onset(scn) if s.faults else onset(base))


def shrink(
    base: Scenario,
    failing: Sample,
    *,
    duration_s: float | None = None,
    budget: int = 40,
    judge: Callable[[Scenario, Sample, float | None], dict[str, Any]] = _judge,
) -> Shrunk:
    """Shrink ``failing`` (a sample of ``base`` that fails) within ``budget`` runs."""
    row0 = judge(base, failing, duration_s)
    sig = signature(row0)
    out = Shrunk(failing, failing, sig, row0, 1)
    run_s = duration_s if duration_s is not None else base.duration_s

    def fails(c: Sample, what: str) -> bool:
        if out.runs >= budget:
            return False
        out.runs += 1
        row = judge(base, c, duration_s)
        if signature(row) == sig:
            out.minimal, out.row = c, row
            out.steps.append(what)
            return True
        return False

    # fewest faults
    changed = True
    while changed and len(out.minimal.faults) > 1:
        changed = False
        for i, d in enumerate(out.minimal.faults):
            c = replace(out.minimal, faults=out.minimal.faults[:i] + out.minimal.faults[i + 1 :])
            if fails(c, f"dropped fault {d.kind} r{d.robot}"):
                changed = True
                break
    # parameter errors back to the scenario's own values (all at once, then one by one)
    if out.minimal.params and not fails(replace(out.minimal, params=()), "no parameter errors"):
        for k, _ in list(out.minimal.params):
            c = replace(out.minimal, params=tuple(p for p in out.minimal.params if p[0] != k))
            fails(c, f"reset {k}")

    def bisect(i: int, name: str, lo: float, hi: float, shrink_to_lo: bool) -> None:
        """Move fault i's ``name`` towards ``lo`` (or ``hi``) while it still fails."""
        good = getattr(out.minimal.faults[i], name)
        bad = lo if shrink_to_lo else hi
        for _ in range(BISECT_STEPS):
            mid = float(f"{(good + bad) / 2:.9g}")
            d = replace(out.minimal.faults[i], **{name: mid})  # type: ignore[arg-type]
            if d.kind == "crash" and name == "start_s" and mid + d.duration_s > run_s:
                bad = mid
                continue
            c = replace(out.minimal, faults=_with(out.minimal.faults, i, d))
            if fails(c, f"fault {d.kind} r{d.robot}: {name} {good:.4g} → {mid:.4g}"):
                good = mid
            else:
                bad = mid

    for i in range(len(out.minimal.faults)):
        d = out.minimal.faults[i]
        if CLASSES[d.kind][0]:
            bisect(i, "severity", 0.0, d.severity, True)
        bisect(i, "start_s", d.start_s, run_s - 1e-3, False)
        bisect(i, "duration_s", 1e-3, d.duration_s, True)
    return out


def _with(faults: tuple[Draw, ...], i: int, d: Draw) -> tuple[Draw, ...]:
    return (*faults[:i], d, *faults[i + 1 :])


def fault_text(spec: dict[str, Any]) -> str:
    """A fault mapping as ``pvfc-hil run --fault`` takes it (``KIND:key=value,...``)."""

    def val(v: Any) -> str:
        if isinstance(v, list):
            return "+".join(val(x) for x in v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            t = repr(v)  # YAML 1.1 reads 1e-05 as text: give the mantissa a point
            m, e, x = t.partition("e")
            return f"{m}.0e{x}" if e and "." not in m else t
        return str(v)

    keys = [k for k in spec if k != "kind" and spec[k] is not None and spec[k] != []]
    return f"{spec['kind']}:" + ",".join(f"{k}={val(spec[k])}" for k in keys)


def write_reproducer(
    base: Scenario, shrunk: Shrunk, out_dir: Path, name: str, duration_s: float | None = None
) -> dict[str, Any]:
    """Write ``NAME.yaml`` (the scenario, parameter errors and seed applied, no faults) and
    return the command that replays the failure: ``pvfc-hil run NAME.yaml --fault … --judge``.
    """
    scn = sample_scenario(base, shrunk.minimal, duration_s)
    data = scn.model_dump(mode="json")
    specs = [f.model_dump(mode="json", exclude_none=True) for f in scn.faults]
    data["faults"] = []
    data["name"] = name
    data["description"] = (
        f"minimal reproducer of {base.name} Monte Carlo run #{shrunk.original.index} "
        f"({' '.join(shrunk.signature)}), shrunk in {shrunk.runs} runs"
    )
    for k in [k for k, v in data.items() if v is None]:
        del data[k]
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    faults = [fault_text(s) for s in specs]
    cmd = ["pvfc-hil", "run", str(path)]
    for f in faults:
        cmd += ["--fault", f]
    cmd += ["--judge", "--fault-onset", repr(onset(scn) if specs else onset(base))]
    return {
        "scenario": str(path),
        "faults": faults,
        "command": shlex.join(cmd),
        "signature": list(shrunk.signature),
        "verdict": shrunk.row["verdict"],
        "original": shrunk.original.as_dict(),
        "minimal": shrunk.minimal.as_dict(),
        "runs": shrunk.runs,
        "steps": shrunk.steps,
    }
