"""The planner node's /needle/plan service and parameters, as a separate process over DDS."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from geometry_msgs.msg import Point
from needle_core.kinematics import tip_position
from needle_core.mechanism import BarMechanism
from needle_core.profiles import load_profile
from needle_core.trajectory import check_limits
from needle_interfaces.srv import PlanInsertion
from planner_peers import rebuild, spawn_planner
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosutil import RosGraph, wait_for

PROFILE = load_profile("prototype")
NAMES = PROFILE.joint_names


def _plan(graph: RosGraph, client, x: float, y: float, duration: float = 1.5, strategy: str = "cubic", z: float = 0.0):
    return graph.call(client, PlanInsertion.Request(target=Point(x=x, y=y, z=z), duration=duration, strategy=strategy))


def test_plan_meets_boundary_conditions_limits_and_ik(ros_graph: RosGraph) -> None:
    planner = spawn_planner(ros_graph)
    client = ros_graph.wait_for_service(PlanInsertion, "/needle/plan")
    target = (0.21, 0.0015)
    for strategy in ("cubic", "spline", "wave", "min_energy"):
        resp = _plan(ros_graph, client, *target, strategy=strategy)
        assert resp.success, resp.message
        msg = resp.trajectory
        assert list(msg.joint_names) == list(NAMES)
        assert all(len(p.positions) == 3 and len(p.velocities) == 3 for p in msg.points)
        _, traj = rebuild(msg, NAMES)
        np.testing.assert_allclose(traj.knot_q[0], [0.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(traj.knot_qd[0], 0.0, atol=1e-12)
        np.testing.assert_allclose(traj.knot_qd[-1], 0.0, atol=1e-12)
        assert abs(traj.knot_t_s[-1] - 1.5) < 1e-9
        tip = tip_position(PROFILE.geometry.lengths_m, traj.knot_q[-1])
        assert math.hypot(tip[0] - target[0], tip[1] - target[1]) < 1e-6
        assert check_limits(traj, limits=PROFILE.limits, names=NAMES, n_samples=1001) == []
        _, residual = BarMechanism.from_profile(PROFILE).motor_angle_array(traj.knot_q[:, 1:])
        assert float(np.max(residual)) <= PROFILE.mechanism.tolerance_rad
        assert len(resp.tip_path.poses) == len(msg.points)
        last = resp.tip_path.poses[-1].position
        assert math.hypot(last.x - target[0], last.y - target[1]) < 1e-6
        assert math.isfinite(resp.bending_energy) and resp.bending_energy >= 0.0
    assert planner.alive()


def test_bad_requests_rejected_and_node_alive(ros_graph: RosGraph) -> None:
    planner = spawn_planner(ros_graph)
    client = ros_graph.wait_for_service(PlanInsertion, "/needle/plan")
    cases = [
        (dict(x=math.nan, y=0.0), "target.x: got nan"),
        (dict(x=0.21, y=math.inf), "target.y: got inf"),
        (dict(x=0.21, y=0.0, z=0.02), "target.z"),
        (dict(x=0.05, y=0.0), "behind the needle base"),
        (dict(x=0.21, y=0.05), "outside the workspace by"),
        (dict(x=0.21, y=0.0, duration=-2.0), "duration: got -2.0"),
        (dict(x=0.21, y=0.0, strategy="zigzag"), "strategy: got 'zigzag'"),
        (dict(x=0.25, y=0.0, duration=0.5), "exceeds limit"),
    ]
    for fields, needle in cases:
        resp = _plan(ros_graph, client, **fields)
        assert not resp.success and needle in resp.message, (fields, resp.message)
        assert len(resp.trajectory.points) == 0
    assert planner.alive()
    assert _plan(ros_graph, client, 0.21, 0.001).success


def test_parameters_rejected_with_reason(ros_graph: RosGraph) -> None:
    planner = spawn_planner(ros_graph)
    client = ros_graph.wait_for_service(SetParameters, "/planner/set_parameters")

    def set_one(name: str, value: ParameterValue):
        resp = ros_graph.call(client, SetParameters.Request(parameters=[Parameter(name=name, value=value)]))
        return resp.results[0]

    dbl = lambda v: ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)  # noqa: E731
    txt = lambda v: ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)  # noqa: E731
    bad = set_one("insertion_speed_mps", dbl(0.5))
    assert not bad.successful and "insertion_speed_mps" in bad.reason
    bad = set_one("mode", txt("sideways"))
    assert not bad.successful and "mode: got 'sideways', expected one of open_loop, closed_loop" in bad.reason
    bad = set_one("profile", txt("no_such_rig"))
    assert not bad.successful and "profile" in bad.reason
    ok = set_one("insertion_speed_mps", dbl(0.005))
    assert ok.successful
    plan = ros_graph.wait_for_service(PlanInsertion, "/needle/plan")
    resp = _plan(ros_graph, plan, 0.21, 0.0, duration=0.0)
    assert resp.success
    # default duration: 0.01 m of tip travel at the new 5 mm/s
    _, traj = rebuild(resp.trajectory, NAMES)
    assert abs(traj.knot_t_s[-1] - 0.01 / 0.005) < 1e-6
    # switching profile while idle: thesis4 plans with its four independent joints
    assert set_one("profile", txt("thesis4")).successful
    resp = _plan(ros_graph, plan, 0.22, 0.002, duration=3.0)
    assert resp.success, resp.message
    assert list(resp.trajectory.joint_names) == ["insertion", "theta2", "theta3", "theta4"]
    assert len(resp.trajectory.points) == 2  # one exact cubic segment per joint (Eq 3.7)
    assert planner.alive()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_while_planning_exits_cleanly(ros_graph: RosGraph, sig: signal.Signals) -> None:
    """A planner answering plan requests back to back, stopped by SIGINT or SIGTERM, exits 0
    without a traceback (its Ctrl-C comes through rclpy's handler: needle_core.stop_signal)."""
    planner = spawn_planner(ros_graph)
    client = ros_graph.wait_for_service(PlanInsertion, "/needle/plan", timeout_s=30.0)
    answered = []

    def again(future=None) -> None:
        if future is not None:
            answered.append(future)
        if planner.alive():
            req = PlanInsertion.Request(target=Point(x=0.21, y=0.001, z=0.0), duration=1.5, strategy="cubic")
            client.call_async(req).add_done_callback(again)

    again()
    wait_for(lambda: len(answered) >= 5, timeout_s=20.0, what="the planner answering")
    planner.signal(sig)
    assert planner.proc is not None
    code = planner.proc.wait(timeout=15.0)
    out = planner.output()
    assert code == 0 and "Traceback" not in out, f"{sig.name}: exit {code}: {out[-1500:]}"
