"""The node's parameter table: every declared range and choice is enforced with a reason."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "needle_planner"))

from needle_planner.node import PARAMETERS, check_parameter  # noqa: E402


def test_defaults_are_valid_and_thesis_speed() -> None:
    for name, (default, _, _) in PARAMETERS.items():
        assert check_parameter(name, default) is None, name
    assert PARAMETERS["insertion_speed_mps"][0] == 0.003
    assert PARAMETERS["profile"][0] == "prototype"


def test_out_of_range_names_parameter_and_limit() -> None:
    assert check_parameter("insertion_speed_mps", 0.03) == "insertion_speed_mps: 0.03 exceeds limit 0.02 by 0.01"
    assert check_parameter("control_rate_hz", 5.0) == "control_rate_hz: 5 is below limit 10 by 5"
    assert check_parameter("goal_tolerance_m", float("nan")) == "goal_tolerance_m: got nan, must be finite"
    assert check_parameter("replan_period_s", "fast") == "replan_period_s: got 'fast', expected a number"
    assert check_parameter("mode", "auto") == "mode: got 'auto', expected one of open_loop, closed_loop"
    assert "default_strategy: got 'zigzag'" in check_parameter("default_strategy", "zigzag")
    assert check_parameter("feedback_rate_hz", 0.5) == "feedback_rate_hz: 0.5 is below limit 1 by 0.5"
    assert check_parameter("correction_deadband_m", -1e-6) == "correction_deadband_m: -1e-06 is below limit 0 by 1e-06"
    assert check_parameter("correction_deadband_m", 0.0) is None


def test_integer_parameter_range() -> None:
    assert check_parameter("min_trajectory_subscribers", 0) == "min_trajectory_subscribers: 0 is outside 1..16"
    assert check_parameter("min_trajectory_subscribers", 2.5) == "min_trajectory_subscribers: got 2.5, expected an integer"
    assert check_parameter("min_trajectory_subscribers", 3) is None


def test_the_planner_reads_the_drivers_stop_events_by_the_drivers_own_marks() -> None:
    # The planner does not import the driver (separate packages): its copies of the marks
    # must be the texts the driver's core sends, and it waits longer than the driver does.
    from needle_driver import core
    from needle_planner import node

    assert node.STOP_SETTLED_MARK == core.STOP_SETTLED_MARK
    assert node.RESUME_MAX_WAIT_S > core.STOP_CONFIRM_TIMEOUT_S


def test_boolean_parameter_takes_only_true_or_false() -> None:
    assert check_parameter("compensate_backlash", True) is None
    assert check_parameter("compensate_backlash", False) is None
    assert check_parameter("compensate_backlash", 1) == "compensate_backlash: got 1, expected true or false"
    assert check_parameter("compensate_backlash", "off") == "compensate_backlash: got 'off', expected true or false"
