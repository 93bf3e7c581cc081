"""The planner process refuses a bad parameter override at start-up: one line naming it, exit 2."""

from __future__ import annotations

from rosutil import RosGraph, wait_for


def test_a_bad_start_up_override_exits_2_with_one_line_naming_the_parameter_and_its_limit(ros_graph: RosGraph) -> None:
    proc = ros_graph.spawn("needle_planner", "planner", params={"control_rate_hz": 250.0})
    wait_for(lambda: not proc.alive(), timeout_s=20.0, what="the planner to refuse control_rate_hz 250")
    out = proc.output()
    assert proc.proc is not None and proc.proc.returncode == 2, out
    assert "control_rate_hz" in out and "250.0" in out and "Max: 200.0" in out, out
    assert "Traceback" not in out, out


def test_a_non_boolean_compensate_backlash_at_start_up_exits_2_naming_it(ros_graph: RosGraph) -> None:
    proc = ros_graph.spawn("needle_planner", "planner", params={"compensate_backlash": "maybe"})
    wait_for(lambda: not proc.alive(), timeout_s=20.0, what="the planner to refuse compensate_backlash 'maybe'")
    out = proc.output()
    assert proc.proc is not None and proc.proc.returncode == 2, out
    assert "compensate_backlash: got 'maybe', expected true or false" in out, out
    assert "Traceback" not in out, out
