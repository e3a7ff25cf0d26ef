"""``pvfc-hil campaign SCENARIO``: the fault matrix, in parallel processes, as a table."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from firmware_model.reports import write_json
from hil.cli.common import EXIT_VERDICT, positive_float, positive_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "campaign",
        help="run the fault matrix (16 classes × 2 severities + 5 nominal runs)",
        description="Inject every fault class at two severities into lockstep runs of the "
        "scenario (one fault per run, from --fault-start on) plus five fault-free runs with "
        "different seeds, in parallel processes, and judge each: detected (and how fast), "
        "time to a safe stop of the whole team, largest torque command, energy the wheels "
        "injected after the stop, CAN log completeness. Exit 1 if any run is UNSAFE, a "
        "stream loss is detected late, or a nominal run trips.",
    )
    p.add_argument("scenario", nargs="?", default="seed_circle")
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="parallel processes (default: all cores)",
    )
    p.add_argument(
        "--fault-start",
        type=positive_float,
        default=6.0,
        metavar="S",
        help="fault onset (s), after the contour is reached (default 6)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=9.0,
        metavar="S",
        help="length of every run (s, default 9)",
    )
    p.add_argument(
        "--only",
        nargs="+",
        metavar="CLASS",
        default=None,
        help="run only these fault classes (and 'nominal')",
    )
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write every row to FILE as JSON",
    )
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    import config
    from hil.errors import HilInitializationError
    from hil.faults.campaign import default_matrix, nominal_cases, run_campaign

    scn = config.load_file(args.scenario)
    if not args.fault_start < args.duration:
        raise HilInitializationError(
            f"--fault-start {args.fault_start} must be < --duration {args.duration}"
        )
    cases = default_matrix(scn, args.fault_start) + nominal_cases()
    if args.only:
        known = {c.fault_class for c in cases}
        bad = sorted(set(args.only) - known)
        if bad:
            raise HilInitializationError(
                f"--only {' '.join(bad)}: unknown fault class (known: {', '.join(sorted(known))})"
            )
        cases = [c for c in cases if c.fault_class in args.only]
    rows = run_campaign(scn, cases, t_f=args.fault_start, duration_s=args.duration, jobs=args.jobs)
    print_table(scn.name, rows)
    if args.json is not None:
        write_json(args.json, rows)
    return EXIT_VERDICT if failures(rows) else 0


def failures(rows: list[dict[str, Any]]) -> list[str]:
    """Why the campaign fails (empty: it passes)."""
    out = [f"{r['case']}: {r['verdict']}" for r in rows if r["verdict"].startswith("UNSAFE")]
    out += [
        f"{r['case']}: false trip ({r['detected_by']})"
        for r in rows
        if r["fault_class"] == "nominal" and (r["detected"] or r["time_to_safe_stop_s"] is not None)
    ]
    return out


def print_table(name: str, rows: list[dict[str, Any]]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"fault campaign: {name}")
    for col in (
        "case",
        "detected",
        "latency",
        "by",
        "safe stop",
        "max |τ|",
        "E after stop",
        "frames rec/sent",
        "verdict",
    ):
        t.add_column(col, justify="right" if col in ("latency", "max |τ|") else "left")
    for r in rows:
        lat = r["latency_cycles"]
        to = r["stream_timeout_cycles"]
        stop = r["time_to_safe_stop_s"]
        e = r["energy_injected_after_stop_J"]
        t.add_row(
            r["case"],
            "yes" if r["detected"] else "no",
            "—" if lat is None else (f"{lat} (timeout {to})" if to is not None else str(lat)),
            r["detected_by"][:28],
            "—" if stop is None else f"{stop * 1e3:.0f} ms",
            f"{r['max_abs_torque_Nm']:.3f} N·m",
            f"{r['energy_injected_after_fault_J']:+.4f} J",
            "—" if e is None else f"{e:+.4f} J",
            f"{r['frames_recorded']}/{r['frames_sent']}",
            r["verdict"],
        )
    import sys

    # a log file or pipe gets the full table, not one wrapped to 80 columns
    c = Console(width=None if sys.stdout.isatty() else 200)
    c.print(t)
    bad = failures(rows)
    c.print(
        "[bold green]campaign passed[/]"
        if not bad
        else "[bold red]campaign failed:[/] " + "; ".join(bad)
    )
