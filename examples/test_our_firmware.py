"""Our own firmware as the controller under test, through the same kit a third party uses.

* In this process (``hil.Firmware()``, the default controller of ``hil_plant``): the
  seeds' task with the 10 N push meets every criterion of the scenario, the object
  stays within 2 cm of its path under the push, and nothing on the wire is out of
  limit or badly protected.
* As one ``pvfc-hil controller`` process per robot (``hil.Firmware(process=True)``),
  with a fault injected by the kit's relay between the bus and robot 1's process, and
  with the plant emulator as a process of its own: both robots stop within 50 ms.
"""

from __future__ import annotations

from pathlib import Path

import hil

HERE = Path(__file__).parent
PUSH = HERE / "scenarios" / "push_short.yaml"
CIRCLE = HERE / "scenarios" / "circle_short.yaml"


def test_it_meets_every_criterion_of_the_pushed_circle(hil_plant) -> None:
    res = hil_plant.run(PUSH)  # the default controller: our firmware, in this process
    hil.assert_converged(res)
    hil.assert_path_excursion(res, 0.02, from_s=res.scenario.disturbances[0].start_s)
    hil.assert_commands_within_limits(res)
    hil.assert_no_bad_crc(res)


def test_as_processes_it_stops_when_robot_1_loses_its_force_sensor(hil_plant) -> None:
    res = hil_plant.run(
        CIRCLE,
        hil.Firmware(process=True),
        plant="process",
        duration_s=3.0,
        faults=["drop:target=r1,frames=force,probability=1,start_s=2.0"],
    )
    hil.assert_safe_stop(res, within_ms=50)
    assert res.robot(1).final_faults == ("FORCE_TIMEOUT",)  # it knew why
    assert res.fault_stats[0]["affected"] > 0  # the relay dropped r1's force frames
