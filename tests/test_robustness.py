"""``pvfc-hil robustness``: every error class alone at two magnitudes, with and without a pose
sensor; each cell measured by a lockstep run."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from test_cli import assert_one_line_error, cli

import config
from hil.design.robustness import ERROR_CLASSES, case_scenario, cases, run_table


def test_cases_cover_every_class_at_two_magnitudes_with_and_without_pose() -> None:
    scn = config.load_file("seed_realistic")
    cs = cases(scn)
    assert len(cs) == 2 * (1 + 2 * len(ERROR_CLASSES))
    for ec in ERROR_CLASSES:
        for pose in (True, False):
            mags = sorted(
                c.magnitude for c in cs if c.error_class == ec.name and c.with_pose == pose
            )
            assert mags == sorted(ec.magnitudes)


def test_a_case_applies_its_class_alone() -> None:
    """start_heading 5° without pose: beliefs ±5°, no position error, the model exact."""
    scn = config.load_file("seed_realistic")  # ships 1 cm / 1° and 10 % model errors
    c = next(c for c in cases(scn) if c.error_class == "start_heading" and c.magnitude > 0.05)
    c = type(c)(c.error_class, c.magnitude, c.label, False, c.overrides)
    s = case_scenario(scn, c, 30.0)
    assert [r.start_belief.dheading_rad for r in s.robots] == pytest.approx(
        [math.radians(5.0), -math.radians(5.0)]
    )
    assert all(r.start_belief.dx_m == r.start_belief.dy_m == 0.0 for r in s.robots)
    assert all(r.pose_sensor is None for r in s.robots)
    me = s.controller.model_error
    assert (me.robot_mass_scale, me.object_inertia_scale, me.friction_compensation) == (1, 1, 1)
    assert s.duration_s == 30.0 and len(s.disturbances) == 1  # the push at 15–20 s is kept
    nominal = next(c for c in cases(scn) if c.error_class == "nominal" and c.with_pose)
    s = case_scenario(scn, nominal, None)
    assert all(r.pose_sensor is not None for r in s.robots)
    assert all(r.start_belief.dheading_rad == 0.0 for r in s.robots)


@pytest.mark.slow
def test_table_measures_the_error_it_applies() -> None:
    """Dead reckoning from a 5 cm start error fights through the rod; exact beliefs do not."""
    scn = config.load_file("seed_realistic")
    todo = [
        c
        for c in cases(scn)
        if not c.with_pose
        and (
            c.error_class == "nominal" or (c.error_class == "start_position" and c.magnitude > 0.02)
        )
    ]
    assert len(todo) == 2
    nominal, err = run_table(scn, todo, duration_s=14.0, jobs=1)
    assert nominal["verdict"] != "unstable" and err["verdict"] != "unstable"
    assert err["disagreement_rms_m"] > 0.03  # the two 5 cm beliefs, measured
    assert nominal["disagreement_rms_m"] < 1e-3
    assert err["internal_force_rms_N"] > 10.0 * nominal["internal_force_rms_N"]


def test_cli_unknown_class_is_one_line_exit_2(tmp_path: Path) -> None:
    assert_one_line_error(cli("robustness", "seed_realistic", "--only", "wheel_slip"), "wheel_slip")


def test_cli_duration_within_the_approach_is_one_line_exit_2() -> None:
    assert_one_line_error(
        cli("robustness", "seed_realistic", "--duration", "5"), "--duration 5", "approach_s"
    )
