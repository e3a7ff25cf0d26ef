"""Controller step (estimation + PVFC + minor loop) in µs, on snapshots of a real run.

The sensor snapshots robot 1's firmware handed to ``RobotController.step`` during a
short lockstep run of ``seed_circle`` are recorded once, then replayed through a fresh
controller per repeat (the controller is deterministic, so the replay follows the
run's trajectory exactly). Reported, median over repeats of the whole replay:

* ``step_us``: ``controller.RobotController.step`` — the whole law per tick; target
  ≤ 25 µs;
* ``estimate_us``: ``RobotController.estimate`` alone (odometry + object estimate);
* ``pvfc_us`` / ``pvfc_numpy_us``: the scalar ``FlywheelPVFC.torque`` the controller
  runs, against the general n-DOF numpy law ``controller.pvfc.coupling_torque`` on the
  same states (the baseline the specialisation is measured against).

Usage::

    python benchmarks/bench_controller.py [--quick] [--json]
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
from _common import bench_main, now, short_scenario, summary

import config
from controller import RobotController, SensorSnapshot
from controller.pvfc import coupling_torque
from firmware_model.node import ControllerNode
from firmware_model.params import controller_params, initial_pose
from hil.emulator.node import PlantNode
from hil.run.lockstep import RunOptions, run_lockstep

TARGET_US = 25.0

T = TypeVar("T")


def record_snapshots(scn: config.Scenario, robot: int = 1) -> list[SensorSnapshot]:
    """The snapshots robot ``robot``'s node passed to its controller during ``scn``."""
    seen: list[SensorSnapshot] = []

    def hook(tick: int, nodes: list[ControllerNode], _plant: PlantNode) -> None:
        if tick == 0:
            ctl = nodes[robot - 1].controller
            step = ctl.step

            def recording(snap: SensorSnapshot) -> Any:
                seen.append(snap)
                return step(snap)

            ctl.step = recording  # type: ignore[method-assign]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # metrics of a short run
        run_lockstep(scn, RunOptions(plots=False, on_tick=hook))
    return seen


def replay_us(
    make: Callable[[], Callable[[T], object]], inputs: Sequence[T], repeats: int
) -> dict[str, Any]:
    """µs per call of ``make()``'s function over ``inputs`` (fresh state per repeat)."""
    samples = []
    for _ in range(repeats):
        fn = make()
        start = now()
        for x in inputs:
            fn(x)
        samples.append((now() - start) / len(inputs) * 1e6)
    return summary(samples)


def run(quick: bool = False) -> dict[str, Any]:
    scn = short_scenario(config.load_file("seed_circle"), 1.0 if quick else 4.0)
    snaps = record_snapshots(scn)
    repeats = 5 if quick else 15
    params = controller_params(scn, 1)
    pose = initial_pose(scn, 1)

    def fresh() -> RobotController:
        return RobotController(params, *pose)

    step = replay_us(lambda: fresh().step, snaps, repeats)
    estimate = replay_us(lambda: fresh().estimate, snaps, repeats)

    # PVFC core on the run's own states: (ẋ, ẏ, q̇_F, V, V̇) per tick
    ctl = fresh()
    states = []
    for s in snaps:
        res = ctl.step(s)
        est = res.est
        Vx, Vy, Vdx, Vdy = params.field.derivative_along(est.x_o, est.y_o, est.xdot_o, est.ydot_o)
        states.append((est.xdot_o, est.ydot_o, res.qF_dot, Vx, Vy, Vdx, Vdy))
    pv = ctl.pvfc
    M = np.diag([pv.M, pv.M])
    zero = np.zeros((2, 2))

    def scalar(st: tuple[float, ...]) -> tuple[float, float, float]:
        return pv.torque(*st)

    def numpy_law(st: tuple[float, ...]) -> np.ndarray:
        xd, yd, qf, Vx, Vy, Vdx, Vdy = st
        return coupling_torque(
            M,
            zero,
            zero,
            (Vx, Vy),
            (Vdx, Vdy),
            (xd, yd),
            qf,
            E_bar=pv.E_bar,
            M_F=pv.M_F,
            gamma=pv.gamma,
        )

    # the two forms agree (the controller's test proves it; here it guards the benchmark)
    for st in states[:: max(1, len(states) // 20)]:
        np.testing.assert_allclose(scalar(st), numpy_law(st), rtol=1e-9, atol=1e-12)
    pvfc = replay_us(lambda: scalar, states, repeats)
    pvfc_np = replay_us(lambda: numpy_law, states, repeats)
    return {
        "snapshots": len(snaps),
        "step_us": step,
        "estimate_us": estimate,
        "pvfc_us": pvfc,
        "pvfc_numpy_us": pvfc_np,
        "pvfc_ratio": pvfc["median"] / pvfc_np["median"],
        "target_us": TARGET_US,
        "target_ratio": step["median"] / TARGET_US,
        "within_target": step["median"] <= TARGET_US,
    }


def print_report(res: dict[str, Any]) -> None:
    verdict = "OK" if res["within_target"] else "MISSED"
    print(
        f"controller step ({res['snapshots']} snapshots of seed_circle, robot 1), µs, median: "
        f"step {res['step_us']['median']:.2f} (target <= {res['target_us']:g}: {verdict}), "
        f"estimate {res['estimate_us']['median']:.2f}"
    )
    print(
        f"  PVFC core: scalar {res['pvfc_us']['median']:.2f} vs numpy coupling_torque "
        f"{res['pvfc_numpy_us']['median']:.2f} (ratio {res['pvfc_ratio']:.3f})"
    )


def main(argv: list[str] | None = None) -> int:
    return bench_main(__doc__ or "", run, print_report, argv)


if __name__ == "__main__":
    sys.exit(main())
