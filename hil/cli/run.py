"""``pvfc-hil run``: a scenario in lockstep on the in-process virtual bus."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from firmware_model.reports import write_json
from hil.cli.common import (
    BUS_HELP,
    EXIT_VERDICT,
    add_guard_option,
    bus_channel,
    bus_channels_arg,
    non_negative_float,
    positive_int,
    with_guard,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run a scenario in lockstep on the in-process virtual bus",
        description="Run a scenario in lockstep: plant + one controller node per robot on "
        "python-can buses (one per bus of the scenario: each robot's frames on its bus, Sync, "
        "Supervisor and PlantStatus on every bus). Writes the CAN log (BLF; bus b on logical "
        "channel b), telemetry.csv, summary.json and the figures.",
    )
    p.add_argument("scenario", nargs="?", default="seed_circle", help="shipped name or YAML path")
    p.add_argument("--out", type=Path, default=None, help="output directory (default out/NAME)")
    p.add_argument("--interface", default="virtual", help="python-can interface (default virtual)")
    p.add_argument("--channel", default=None, help="python-can channel (default: a fresh one)")
    p.add_argument(
        "--bus",
        type=bus_channel,
        action="append",
        default=[],
        metavar="NAME=CHANNEL",
        help=BUS_HELP + "; on virtual every bus not named gets a fresh channel",
    )
    p.add_argument("--log-format", choices=("blf", "asc"), default="blf")
    p.add_argument("--telemetry-every", type=positive_int, default=1, metavar="N")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.add_argument(
        "--dbc", type=Path, default=None, help="bus contract (default: the packaged DBC)"
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:KEY=VALUE,...",
        help="inject a fault in addition to the scenario's, e.g. "
        "'drop:target=r1,frames=force,probability=1,start_s=6' (lists with '+': "
        "frames=odometry+force); see config/faults.py for the kinds and keys",
    )
    p.add_argument(
        "--no-baseline",
        action="store_true",
        help="skip the ideal continuous-time loop computed for comparison",
    )
    p.add_argument(
        "--judge",
        action="store_true",
        help="judge the run as the fault campaign does (the scenario's safety_goals, from "
        "--fault-onset): prints the verdict, writes verdict.json, exit 1 when UNSAFE or a "
        "false trip (how a Monte Carlo reproducer is replayed)",
    )
    p.add_argument(
        "--fault-onset",
        type=non_negative_float,
        default=None,
        metavar="S",
        help="with --judge: where the judge starts measuring (default: the earliest fault's "
        "start_s)",
    )
    add_guard_option(p)
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    import config
    import dbc
    from hil.analysis.tables import print_summary, progress_bar
    from hil.faults.injector import FaultInjector, parse_fault
    from hil.run.lockstep import RunOptions, run_channels, run_lockstep

    scn = with_guard(config.load_file(args.scenario), args.guard)
    if args.fault:
        extra = [parse_fault(text) for text in args.fault]
        scn = config.with_overrides(scn, {"faults": [f.model_dump() for f in scn.faults] + extra})
    codec = dbc.load_file(args.dbc) if args.dbc is not None else dbc.load_file()
    out = args.out if args.out is not None else Path("out") / scn.name
    inj = FaultInjector(scn, codec) if scn.faults else None
    bus_map = bus_channels_arg(args.bus)
    # a bus without a channel is an error before the progress bar starts
    run_channels(scn, RunOptions(interface=args.interface, channel=args.channel, channels=bus_map))
    if args.judge:
        return _judged(args, scn, out, bus_map)
    with progress_bar(enabled=not args.no_progress and not args.json, label=scn.name) as prog:
        res = run_lockstep(
            scn,
            RunOptions(
                out_dir=out,
                interface=args.interface,
                channel=args.channel,
                channels=bus_map,
                log_name=f"can.{args.log_format}",
                telemetry_every=args.telemetry_every,
                plots=not args.no_plots,
                progress=prog,
                codec=codec,
                bus_wrapper=inj.bus_wrapper if inj else None,
                on_tick=inj.on_tick if inj else None,
            ),
        )
    if inj is not None:
        res.summary["faults_injected"] = [
            {"kind": st.kind, "affected": st.affected, **st.details} for st in inj.stats
        ]
        res.summary["frames_sent"] += inj.frames_sent
        write_json(Path(res.files["summary"]), res.summary)
    if (
        not args.no_baseline
        and res.summary["verdict"] != "unstable"
        and scn.controller.law == "pvfc"  # the ideal loop is PVFC's, not the tracking law's
    ):
        from hil.analysis.baseline import compare

        # the ideal continuous-time loop, for "how close does the HIL get"
        res.summary["ideal_continuous"] = compare(scn, res.summary)
        write_json(Path(res.files["summary"]), res.summary)
    if args.json:
        print(json.dumps(res.summary, indent=2))
    else:
        print_summary(res.summary, res.files)
    return 0 if res.summary["verdict"] == "converged" else EXIT_VERDICT


def _judged(args: argparse.Namespace, scn: object, out: Path, bus_map: dict[str, str]) -> int:
    """``run --judge``: the campaign's judge of this one run (a reproducer's replay)."""
    from typing import Any, cast

    from hil.analysis.tables import progress_bar
    from hil.errors import HilInitializationError
    from hil.faults.montecarlo import failed, judge_scenario, signature
    from hil.run.lockstep import RunOptions

    s = cast(Any, scn)
    if args.fault_onset is not None:
        t_f = args.fault_onset
    elif s.faults:
        t_f = min(f.start_s for f in s.faults)
    else:
        raise HilInitializationError("--judge without faults needs --fault-onset S")
    if not t_f < s.duration_s:
        raise HilInitializationError(
            f"--fault-onset {t_f} must be < duration_s = {s.duration_s}"
        )
    with progress_bar(enabled=not args.no_progress and not args.json, label=s.name) as prog:
        row = judge_scenario(
            s,
            t_f,
            RunOptions(
                out_dir=out,
                interface=args.interface,
                channel=args.channel,
                channels=bus_map,
                log_name=f"can.{args.log_format}",
                telemetry_every=args.telemetry_every,
                plots=not args.no_plots,
                progress=prog,
            ),
        )
    row["signature"] = list(signature(row))
    write_json(out / "verdict.json", row)
    if args.json:
        print(json.dumps(row, indent=2, default=str))
    else:
        print(f"{s.name}: {row['verdict']}  (run verdict {row['run_verdict']}; {out})")
    return EXIT_VERDICT if failed(row) else 0
