"""Scenario validation of the fields, the tangent task, the law and the guard (issue 16)."""

from __future__ import annotations

from pathlib import Path

import pytest

import config
from config import ConfigError, load_file
from firmware_model.params import path_field

BASE = "extends: seed_circle\nname: t\n"


def _load(tmp_path: Path, text: str) -> config.Scenario:
    p = tmp_path / "t.yaml"
    p.write_text(BASE + text)
    return load_file(p)


def _problems(tmp_path: Path, text: str) -> list[str]:
    with pytest.raises(ConfigError) as ei:
        _load(tmp_path, text)
    assert all("\n" not in q for q in ei.value.problems)
    return ei.value.problems


@pytest.mark.parametrize(
    "text, expected",
    [
        ("field: {type: blob, k_per_m: 1}", "field.type = 'blob': unknown field type (allowed: "),
        (
            "field: {type: ellipse, semi_axes_m: [2.0, -1.0], k_per_m: 1}",
            "field.semi_axes_m[1] = -1.0 is out of range: allowed (0.0, 1000.0]",
        ),
        (
            "field: {type: rounded_rectangle, size_m: [4, 2], corner_radius_m: 1.5, k_per_m: 1}",
            "field.corner_radius_m = 1.5 is out of range: allowed (0, 1]",
        ),
        (
            "field: {type: spline, waypoints_m: [[0, 0], [1, 0]], k_per_m: 1}",
            "field.waypoints_m has 2 entries",
        ),
        (
            "field: {type: spline, waypoints_m: [[0, 0], [1, 0], [1, 0], [0, 1]], k_per_m: 1}",
            "field.waypoints_m[1] = [1.0, 0.0] and waypoints_m[2] = [1.0, 0.0] are 0 m apart",
        ),
        (
            "field: {type: line, start_m: [0, 0], goal_m: [0, 0], k_per_m: 1}",
            "field.goal_m = [0.0, 0.0] must be >= 1 mm from start_m",
        ),
        (
            "field: {type: line, start_m: [0, 0], goal_m: [3, 0], k_per_m: 1}",
            "controller.orientation.task = 'radial' needs a field with a centre",
        ),
        (
            "controller: {law: tracking, guard: {mode: rotation}}",
            "controller.guard.mode = 'rotation': the passivity guard acts on PVFC's port",
        ),
        ("controller: {law: sliding}", "controller.law = 'sliding': input should be"),
        (
            "controller: {orientation: {task: sideways}}",
            "controller.orientation.task = 'sideways': input should be",
        ),
        (
            "controller: {guard: {max_accel_mps2: 0}}",
            "controller.guard.max_accel_mps2 = 0",
        ),
    ],
)
def test_bad_input_names_key_value_and_limit(tmp_path: Path, text: str, expected: str) -> None:
    got = _problems(tmp_path, text)
    assert any(p.startswith(expected) for p in got), got


def test_a_new_field_type_does_not_inherit_the_base_circles_keys(tmp_path: Path) -> None:
    """extends: a mapping that changes its type replaces the base's (no stray radius_m)."""
    scn = _load(tmp_path, "field: {type: ellipse, semi_axes_m: [2.0, 1.0], k_per_m: 5.0}\n")
    assert scn.field.type == "ellipse" and not hasattr(scn.field, "radius_m")
    assert scn.field.centre_m == [0.0, 0.0]  # the ellipse's own default, not the base's
    # the same type still merges key by key
    scn = _load(tmp_path, "field: {radius_m: 2.0}\n")
    assert scn.field.type == "circle" and scn.field.radius_m == 2.0 and scn.field.k_per_m == 20.0


def test_a_spline_that_crosses_itself_is_named_where_it_is_built(tmp_path: Path) -> None:
    scn = _load(
        tmp_path, "field: {type: spline, waypoints_m: [[0, 0], [2, 2], [2, 0], [0, 2]], k_per_m: 1}"
    )
    with pytest.raises(ConfigError, match=r"field\.waypoints_m: SplineField: .* crosses itself"):
        path_field(scn)


def test_every_field_type_builds(tmp_path: Path) -> None:
    for text in (
        "field: {type: ellipse, semi_axes_m: [2.0, 1.0], k_per_m: 5.0, direction: cw}",
        "field: {type: rounded_rectangle, size_m: [4, 2], corner_radius_m: 0.5, k_per_m: 5}",
        "field: {type: spline, waypoints_m: [[1, 0], [0, 1], [-1, 0], [0, -1.2]], k_per_m: 5}",
        "field: {type: line, start_m: [0, 0], goal_m: [3, 1], k_per_m: 5}\n"
        "controller: {orientation: {task: tangent}}",
    ):
        f = path_field(_load(tmp_path, text))
        vx, vy = f.value(0.3, -0.2)
        assert abs(vx * vx + vy * vy - 1.0) < 1e-12
