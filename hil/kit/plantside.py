"""The plant's side of a kit run against controllers on a bus: in this process, or as its own.

:func:`run_plant_side` runs the plant daemon (``hil.daemons.plant``) on one bus with the
kit's per-tick hook: the device faults of the scenario (force-sensor saturation and bias
act on the plant's sensors, so they act where the plant runs) and the drive probe
(:mod:`hil.kit.drives`). It writes ``drives.csv`` next to the daemon's files.

``python -m hil.kit.plantside CONFIG.json`` is the same as a process (the kit's
``plant="process"``): CONFIG names the scenario file, the bus and the options, and the
process writes ``plant_side.json`` (the plant daemon's report, the motor drivers'
counters, what the device faults did) into the output directory.
"""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can

import config
from config import Scenario
from config.faults import Bias, Saturate
from dbc import Codec, SupervisorCommand
from dbc import load_file as load_dbc
from firmware_model.reports import write_json
from hil.daemons.plant import PlantDaemon, PlantOptions
from hil.emulator.node import PlantNode
from hil.faults.injector import FaultInjector
from hil.kit.drives import DriveProbe

#: Fault kinds that act on the plant's devices rather than on a link.
DEVICE_FAULTS = (Saturate, Bias)

#: Lockstep over a relay: the plant's longest blocking receive while it waits for the
#: controllers (s). A withheld answer is settled by the relay, not by a frame, so the
#: plant must look again soon; 2 ms is one control period at 500 Hz.
LOCKSTEP_POLL_S = 0.002

#: After the last tick, how long the plant waits for the controllers' shutdown frames (s).
#: The relay records the wire until the processes have ended, so nothing is lost when a
#: controller sends none (a third party need not).
SHUTDOWN_WAIT_S = 1.0


def split_faults(scn: Scenario) -> tuple[Scenario, Scenario]:
    """``(link, device)``: ``scn`` with only its link faults, and with only its device faults."""
    link = [f.model_dump() for f in scn.faults if not isinstance(f, DEVICE_FAULTS)]
    dev = [f.model_dump() for f in scn.faults if isinstance(f, DEVICE_FAULTS)]
    if not dev:
        return scn, config.with_overrides(scn, {"faults": []}) if scn.faults else scn
    return config.with_overrides(scn, {"faults": link}), config.with_overrides(scn, {"faults": dev})


def run_plant_side(
    scn: Scenario,
    bus: can.BusABC,
    out_dir: Path,
    *,
    mode: str = "lockstep",
    codec: Codec | None = None,
    supervisor_script: Sequence[tuple[float, SupervisorCommand]] = (),
    foreign_controllers: bool = True,
    reply_timeout_s: float = 5.0,
    startup_timeout_s: float = 10.0,
    stop_on_unstable: bool = True,
    stop: threading.Event | None = None,
    settled: Callable[[int, int], bool] | None = None,
) -> dict[str, Any]:
    """Run the plant of ``scn`` on ``bus`` until its end; returns what happened (JSON-ready).

    Parameters
    ----------
    scn : Scenario
        The run's scenario; only its device faults act here.
    bus : can.BusABC
        The plant's bus (the caller shuts it down).
    out_dir : Path
        The daemon's files (``plant.blf``, ``plant.json``, ``summary.json``,
        ``telemetry.csv``) and ``drives.csv``.
    mode : str
        ``lockstep`` or ``realtime``.
    foreign_controllers : bool
        The controllers are not this project's firmware (``PlantOptions``).
    reply_timeout_s, startup_timeout_s : float
        Lockstep: longest wait for a robot's command in a tick, and in tick 0 (s).
    settled : callable, optional
        Lockstep: the relay's word on answers that will not come
        (:meth:`hil.kit.relay.FaultRelay.settled`).

    Returns
    -------
    dict
        ``plant`` (the daemon's report), ``drivers`` (per robot: watchdog trips,
        command conflicts, valid commands) and ``device_faults`` (frames affected).
    """
    codec = codec or load_dbc()
    _, dev_scn = split_faults(scn)
    inj = FaultInjector(dev_scn, codec) if dev_scn.faults else None
    probe = DriveProbe(scn)

    def on_tick(k: int, plant: PlantNode) -> None:
        if inj is not None:
            inj.on_tick(k, [], plant)
        probe.on_tick(k, plant)

    opts = PlantOptions(
        mode=mode,
        out_dir=out_dir,
        log_name="plant.blf",
        reply_timeout_s=reply_timeout_s,
        startup_timeout_s=max(startup_timeout_s, reply_timeout_s),
        stop_on_unstable=stop_on_unstable,
        on_tick=on_tick,
        supervisor_script=tuple(supervisor_script),
        foreign_controllers=foreign_controllers,
        settled=settled,
        # the relay's word can come at any moment: look often while waiting
        poll_s=LOCKSTEP_POLL_S if settled is not None else PlantOptions.poll_s,
        shutdown_timeout_s=SHUTDOWN_WAIT_S,
    )
    daemon = PlantDaemon(scn, bus, codec=codec, opts=opts, stop=stop)
    try:
        report = daemon.run()
    finally:
        probe.finish()
        probe.write_csv(out_dir / "drives.csv")
    return {
        "plant": report,
        "drivers": probe.driver_stats,
        "device_faults": []
        if inj is None
        else [{"kind": st.kind, "affected": st.affected, **st.details} for st in inj.stats],
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil.kit.plantside CONFIG.json``: the plant side as a process."""
    from firmware_model.bus import open_bus
    from firmware_model.daemon_base import install_stop_signals

    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print("usage: python -m hil.kit.plantside CONFIG.json", file=sys.stderr)
        return 2
    cfg = json.loads(Path(args[0]).read_text(encoding="utf-8"))
    scn = config.load_file(cfg["scenario"])
    out = Path(cfg["out_dir"])
    stop = threading.Event()
    restore = install_stop_signals(stop)
    try:
        with open_bus(cfg["interface"], cfg["channel"]) as bus:
            res = run_plant_side(
                scn,
                bus,
                out,
                mode=cfg["mode"],
                supervisor_script=[(t, SupervisorCommand[c]) for t, c in cfg["supervisor"]],
                foreign_controllers=cfg["foreign_controllers"],
                reply_timeout_s=cfg["reply_timeout_s"],
                stop_on_unstable=cfg["stop_on_unstable"],
                stop=stop,
            )
    finally:
        restore()
    write_json(out / "plant_side.json", res)
    return 0 if res["plant"]["end_reason"] in ("completed", "stopped", "unstable") else 1


if __name__ == "__main__":
    sys.exit(main())
