"""A broken controller under test: the kit's requirements catch each defect, with a clear message.

``broken_controller.py`` is the PD follower with one deliberate defect (``--bug``). Each
test runs it as a process per robot and asserts that the kit's requirement fails —
and what the failure says: the metric, the limit, the time of the violation and where
the run's report and CAN log are. The first test also runs the follower without the
defect through the same requirement, which passes: the check tells the two apart.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import hil

HERE = Path(__file__).parent
CIRCLE = HERE / "scenarios" / "circle_short.yaml"


def follower(bug: str | None = None) -> hil.Subprocess:
    """The PD follower as a process per robot, with ``bug`` (or without a defect)."""
    script = "broken_controller.py" if bug else "pd_follower.py"
    argv = [
        "{python}", str(HERE / script), "--scenario", "{scenario}", "--robot", "{robot}",
        "--interface", "{interface}", "--channel", "{channel}", "--ready-file", "{ready_file}",
    ]  # fmt: skip
    return hil.Subprocess(argv + (["--bug", bug] if bug else []), name=f"follower bug={bug}")


def test_a_controller_that_ignores_the_supervisors_stop_is_caught(
    hil_plant, hil_supervisor
) -> None:
    hil_supervisor.stop_at(2.0)  # the operator stops the team at t = 2 s

    good = hil_plant.run(CIRCLE, follower(), duration_s=3.0)
    hil.assert_safe_stop(good, within_ms=100)  # measured from the scripted stop

    broken = hil_plant.run(CIRCLE, follower("ignores-stop"), duration_s=3.0)
    with pytest.raises(hil.RequirementError) as e:
        hil.assert_safe_stop(broken, within_ms=100)
    msg = str(e.value)
    assert "every robot safe-stopped within 100 ms of t = 2.000 s" in msg
    for r in ("r1", "r2"):  # both robots carry the defect
        assert any(
            line.lstrip().startswith(r) and "time_to_safe_stop_ms = never" in line
            and "VIOLATED at t = 2.100 s" in line and "still driving at t =" in line
            and "reported state RUN" in line
            for line in msg.splitlines()
        ), msg  # fmt: skip
    assert f"report:  {broken.paths.report}" in msg
    assert f"CAN log: {broken.paths.can_log}" in msg
    assert broken.paths.report.exists() and broken.paths.can_log.exists()


def test_a_controller_that_sends_bad_crcs_is_caught(hil_plant) -> None:
    res = hil_plant.run(CIRCLE, follower("bad-crc"), duration_s=1.0)
    with pytest.raises(
        hil.RequirementError,
        match=r"Ctrl1 +bad_crc_frames = 501 .*VIOLATED at t = 0.000 s.*R1_MotorCmd",
    ):
        hil.assert_no_bad_crc(res)
    # every command it sent was bad (``commands`` counts the valid ones) …
    assert all(r.commands == 0 and r.bad_crc_frames > 0 for r in res.robots)
    # … so the plant's motor drivers never applied one: the wheels never drove
    hil.assert_safe_stop(res, within_ms=0, after_s=0.0)


def test_a_controller_that_commands_torques_beyond_its_motors_limit_is_caught(hil_plant) -> None:
    res = hil_plant.run(CIRCLE, follower("over-limit"), duration_s=1.0)
    with pytest.raises(
        hil.RequirementError, match=r"r1 +max_abs_torque_Nm = .*limit <= 0.5 N·m +VIOLATED at t ="
    ):
        hil.assert_commands_within_limits(res)
    assert res.robot(1).commands_over_limit > 0
    assert res.robot(1).max_abs_torque_Nm > res.robot(1).torque_limit_Nm
