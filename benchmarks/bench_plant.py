"""Plant step (``hil.emulator.plant.CooperativePlant.step``) in µs, for N = 2, 4, 8 robots.

One step integrates one control period with ``timing.plant_substeps`` RK4 steps, i.e.
4 · substeps evaluations of the equations of motion. The baseline, measured in the same
run, is one evaluation (``CooperativePlant.accelerations``): ``step / (4 · substeps ·
evaluation)`` is the integrator's own overhead (1.0 = none). The plant is stepped along
the seeds' trajectory: torques recorded from a lockstep run are replayed, so the state
(and the branch through the friction model) is the one of a real run. The realtime
budget column is the step's share of the control period. The last row is the slip plant
(``slippery``: wheels that slip, μ = 0.2), whose step sub-divides itself for the contact's
stiffness (its ``substeps`` column is the count it used).

Usage::

    python benchmarks/bench_plant.py [--quick] [--json]
"""

from __future__ import annotations

import sys
import warnings
from typing import Any

from _common import (
    ROBOT_COUNTS,
    bench_main,
    now,
    scenario_with_robots,
    short_scenario,
    summary,
)

import config
from firmware_model.node import ControllerNode
from hil.emulator.node import PlantNode, build_plant
from hil.run.lockstep import RunOptions, run_lockstep

Torques = list[tuple[float, float]]


def record_inputs(scn: config.Scenario) -> list[tuple[Torques, tuple[float, float, float]]]:
    """The torques and external force the plant integrated at each tick of a run."""
    seen: list[tuple[Torques, tuple[float, float, float]]] = []

    def hook(tick: int, _nodes: list[ControllerNode], plant: PlantNode) -> None:
        seen.append((list(plant.tau), plant.disturbance(tick * plant.T_s)))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run_lockstep(scn, RunOptions(plots=False, on_tick=hook))
    return seen


def bench_one(scn: config.Scenario, repeats: int) -> dict[str, Any]:
    inputs = record_inputs(scn)
    T, sub = scn.timing.T_s, scn.timing.plant_substeps
    plant = build_plant(scn)
    states = []
    for tau, qe in inputs:
        states.append(plant.y)
        plant.step(T, tau, qe, sub)
    sub = plant.substeps_used or sub  # the slip plant may sub-divide further
    steps, evals = [], []
    for _ in range(repeats):
        plant = build_plant(scn)
        step = plant.step
        start = now()
        for tau, qe in inputs:
            step(T, tau, qe, sub)
        steps.append((now() - start) / len(inputs) * 1e6)
        plant = build_plant(scn)
        acc = plant.accelerations
        start = now()
        for y, (tau, qe) in zip(states, inputs, strict=True):
            plant.y = y  # the run's state at this tick
            acc(tau, qe)
        evals.append((now() - start) / len(inputs) * 1e6)
    step_s, eval_s = summary(steps), summary(evals)
    return {
        "robots": scn.n_robots,
        "substeps": sub,
        "steps": len(inputs),
        "step_us": step_s,
        "evaluation_us": eval_s,
        "integrator_overhead": step_s["median"] / (4 * sub * eval_s["median"]),
        "period_fraction": step_s["median"] * 1e-6 / T,
    }


def run(quick: bool = False) -> dict[str, Any]:
    base = config.load_file("seed_circle")
    duration = 0.5 if quick else 2.0
    repeats = 5 if quick else 11
    rows = [bench_one(short_scenario(base, duration), repeats)]
    rows += [
        bench_one(short_scenario(scenario_with_robots(base, n), duration), repeats)
        for n in ROBOT_COUNTS
        if n != base.n_robots
    ]
    if "slippery" in {p.stem for p in config.shipped_scenarios()}:
        rows.append(bench_one(short_scenario(config.load_file("slippery"), duration), repeats))
        rows[-1]["scenario"] = "slippery"
    return {"rows": rows}


def print_report(res: dict[str, Any]) -> None:
    print(
        "plant step, µs, median: N  substeps  step  1 evaluation  step/(4·substeps·eval)  of period"
    )
    for r in res["rows"]:
        print(
            f"  {r['robots']:>2} {r['substeps']:>8} {r['step_us']['median']:>7.2f} "
            f"{r['evaluation_us']['median']:>8.2f} {r['integrator_overhead']:>10.2f} "
            f"{100 * r['period_fraction']:>12.1f} %  {r.get('scenario', '')}"
        )


def main(argv: list[str] | None = None) -> int:
    return bench_main(__doc__ or "", run, print_report, argv)


if __name__ == "__main__":
    sys.exit(main())
