"""Plant and controller daemons as threads of one process on one virtual bus (tests, checks)."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any


def run_threads(
    scn: Any,
    mode: str,
    out_dir: Path | None,
    *,
    channel: str | None = None,
    controller_opts: dict[str, Any] | None = None,
    plant_opts: dict[str, Any] | None = None,
    stop: threading.Event | None = None,
) -> dict[str, Any]:
    """Plant and controller daemons as threads of this process on one virtual bus.

    The same daemon code as :func:`run_launch`, without processes or a
    bridge (tests, quick checks). Returns ``{"plant": report, "r1": …}``; with
    ``out_dir`` the daemons' files are written and merged (:func:`merge_run`).
    """
    from firmware_model.bus import open_bus
    from firmware_model.daemon import ControllerDaemon, DaemonOptions
    from hil.daemons.merge import merge_run
    from hil.daemons.plant import PlantDaemon, PlantOptions
    from hil.run.bus import unique_virtual_channel

    ch = channel or unique_virtual_channel("pvfc-daemons")
    stop = stop or threading.Event()
    buses = []
    reports: dict[str, Any] = {}
    errors: list[BaseException] = []
    try:
        ctrls = []
        for i in range(1, scn.n_robots + 1):
            bus = open_bus("virtual", ch)
            buses.append(bus)
            opts = DaemonOptions(mode=mode, out_dir=out_dir, **(controller_opts or {}))
            ctrls.append(ControllerDaemon(scn, i, bus, opts=opts, stop=stop))
        pbus = open_bus("virtual", ch)
        buses.append(pbus)
        popts = PlantOptions(mode=mode, out_dir=out_dir, **(plant_opts or {}))
        plant = PlantDaemon(scn, pbus, opts=popts, stop=stop)

        def run(name: str, d: Any) -> None:
            try:
                reports[name] = d.run()
            except BaseException as e:  # reported to the caller below
                errors.append(e)
                stop.set()

        threads = [
            threading.Thread(target=run, args=(f"r{c.robot}", c), name=f"r{c.robot}") for c in ctrls
        ]
        for t in threads:
            t.start()
        run("plant", plant)
        if mode == "realtime":
            stop.set()  # realtime controllers run until stopped
        for t in threads:
            t.join()
    finally:
        stop.set()
        for b in buses:
            b.shutdown()
    if errors:
        raise errors[0]
    if out_dir is not None:
        reports["summary"], _ = merge_run(scn, out_dir)
    return reports
