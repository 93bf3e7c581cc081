"""/needle/insert against the FK tip fixture: open and closed loop, offset correction,
cancel, a second goal, e-stop and a stale tip pose. Real processes over DDS."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped
from needle_core.profiles import load_profile
from needle_core.trajectory import check_limits
from needle_interfaces.action import Insert
from planner_peers import dist, rebuild, spawn_fixture, spawn_planner
from rclpy.action import ActionClient
from rosutil import RosGraph, wait_for
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

PROFILE = load_profile("prototype")
NAMES = PROFILE.joint_names
TOL = 5e-4


class Goal:
    """One goal's feedback and result, collected from the test node."""

    def __init__(self, client: ActionClient, goal: Insert.Goal) -> None:
        self.feedback: list[tuple[float, Insert.Feedback]] = []
        self._clock = client._node.get_clock()
        self.sent = client.send_goal_async(goal, feedback_callback=self._fb)
        self.result_future = None

    def _fb(self, msg) -> None:
        self.feedback.append((self._clock.now().nanoseconds * 1e-9, msg.feedback))

    def result(self, timeout_s: float = 20.0) -> Insert.Result:
        wait_for(self.sent.done, timeout_s=10.0, what="goal response")
        handle = self.sent.result()
        if self.result_future is None:
            self.result_future = handle.get_result_async()
        wait_for(self.result_future.done, timeout_s=timeout_s, what="Insert result")
        return self.result_future.result().result


def _graph(ros_graph: RosGraph, *, fixture: dict | None = None, planner: dict | None = None):
    # two consumers of the trajectories: the fixture and this test's recorder
    procs = [spawn_fixture(ros_graph, **(fixture or {})),
             spawn_planner(ros_graph, min_trajectory_subscribers=2, **(planner or {}))]
    client = ActionClient(ros_graph.node, Insert, "/needle/insert")
    wait_for(client.server_is_ready, timeout_s=20.0, what="the Insert action server")
    states = ros_graph.collect(JointState, "/needle/joint_states")
    tips = ros_graph.collect(PoseStamped, "/needle/tip_pose")
    trajs = ros_graph.collect(JointTrajectory, "/needle/joint_trajectory")
    wait_for(lambda: states and tips, timeout_s=20.0, what="fixture output")
    return procs, client, states, tips, trajs


def _goal(x: float, y: float, duration: float, closed: bool) -> Insert.Goal:
    return Insert.Goal(target=Point(x=x, y=y, z=0.0), duration=duration, closed_loop=closed)


def _check_trajectories(trajs: list[JointTrajectory]) -> None:
    """Every published trajectory within limits; each replacement continuous at its stamp."""
    built = [rebuild(m, NAMES) for m in trajs]
    for (s0, old), (s1, new) in zip(built, built[1:]):
        st = old.sample((s1 - s0) * 1e-9)
        np.testing.assert_allclose(new.knot_q[0], st.q, atol=1e-9)
        np.testing.assert_allclose(new.knot_qd[0], st.qd, atol=1e-9)
    for _, tr in built:
        assert check_limits(tr, limits=PROFILE.limits, names=NAMES) == []


def test_open_and_closed_loop_with_a_1mm_tip_offset(ros_graph: RosGraph) -> None:
    procs, client, states, tips, trajs = _graph(ros_graph, fixture={"offset_y_m": 0.001})
    # open loop: FK reaches the target, the true (offset) tip is 1 mm off
    g = Goal(client, _goal(0.21, 0.0015, 1.5, False))
    res = g.result()
    assert not res.success and abs(res.error - 0.001) < 5e-5, res.message
    true_tip = tips[-1].pose.position
    assert abs(dist((true_tip.x, true_tip.y), (0.21, 0.0015)) - 0.001) < 5e-5
    # closed loop to a second target: the correction cancels the offset
    n0 = len(trajs)
    g = Goal(client, _goal(0.22, 0.0005, 1.5, True))
    res = g.result()
    assert res.success, res.message
    n_at_result = len(tips)
    wait_for(lambda: len(tips) > n_at_result + 2, timeout_s=5.0, what="tip poses after the result")
    true_tip = tips[-1].pose.position
    assert dist((true_tip.x, true_tip.y), (0.22, 0.0005)) < TOL
    assert dist((res.final_tip.x, res.final_tip.y), (0.22, 0.0005)) < TOL
    assert len(trajs) - n0 >= 2  # the plan and at least one spliced correction
    _check_trajectories(trajs[n0:])
    # feedback at >= 10 Hz through the insertion, ending done with progress 1
    times = [t for t, _ in g.feedback]
    assert len(times) >= 10 * (times[-1] - times[0]) * 0.9
    # the last feedback (phase done) travels on the feedback topic, the result on a service: either may land first
    wait_for(lambda: g.feedback[-1][1].phase == "done", timeout_s=5.0, what="the final 'done' feedback")
    phases = {fb.phase for _, fb in g.feedback}
    assert "inserting" in phases
    assert g.feedback[-1][1].progress == 1.0
    assert all(p.alive() for p in procs)


def test_open_loop_without_offset_succeeds(ros_graph: RosGraph) -> None:
    procs, client, states, tips, trajs = _graph(ros_graph)
    res = Goal(client, _goal(0.205, -0.001, 1.0, False)).result()
    assert res.success, res.message
    assert res.error < 1e-6
    assert 1.0 <= res.duration < 5.0
    _check_trajectories(trajs)
    assert all(p.alive() for p in procs)


def test_feedback_keeps_its_own_rate_under_a_faster_control_rate(ros_graph: RosGraph) -> None:
    # Monitoring at 200 Hz, feedback asked at 10 Hz: a 1.5 s goal sends about 15, not about 300.
    procs, client, states, tips, trajs = _graph(ros_graph, planner={"control_rate_hz": 200.0, "feedback_rate_hz": 10.0})
    g = Goal(client, _goal(0.21, 0.001, 1.5, True))
    res = g.result()
    assert res.success, res.message
    times = [t for t, _ in g.feedback]
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert 7.0 < rate < 13.0, f"{len(times)} feedback messages in {times[-1] - times[0]:.2f} s"
    assert all(p.alive() for p in procs)


def test_second_goal_rejected_and_cancel_stops_at_rest(ros_graph: RosGraph) -> None:
    procs, client, states, tips, trajs = _graph(ros_graph)
    first = Goal(client, _goal(0.24, 0.0, 4.0, False))
    wait_for(lambda: any(fb.progress > 0.2 for _, fb in first.feedback), timeout_s=10.0, what="progress")
    second = Goal(client, _goal(0.21, 0.0, 1.0, False)).result()
    assert not second.success and second.message.startswith("rejected: another insertion is running")
    wait_for(first.sent.done, timeout_s=5.0, what="first goal handle")
    first.sent.result().cancel_goal_async()
    res = first.result()
    assert res.message == "cancelled" and not res.success
    # the stop trajectory brings every joint to rest within the limits
    _check_trajectories(trajs)
    _, stop = rebuild(trajs[-1], NAMES)
    np.testing.assert_allclose(stop.knot_qd[-1], 0.0, atol=1e-12)
    wait_for(lambda: max(abs(v) for v in states[-1].velocity) == 0.0, timeout_s=5.0, what="rest")
    assert all(p.alive() for p in procs)


def test_estop_and_bad_goal_rejected_with_reason(ros_graph: RosGraph) -> None:
    procs, client, states, tips, trajs = _graph(ros_graph)
    bad = Goal(client, _goal(math.nan, 0.0, 1.0, False)).result()
    assert not bad.success and "target.x: got nan" in bad.message
    bad = Goal(client, _goal(0.21, 0.0, -1.0, False)).result()
    assert not bad.success and "duration: got -1.0" in bad.message
    pub = ros_graph.node.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def diag(latched: bool) -> DiagnosticArray:
        st = DiagnosticStatus(name="driver", values=[KeyValue(key="estop_latched", value="true" if latched else "false")])
        return DiagnosticArray(status=[st])

    wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=10.0, what="the planner's /diagnostics subscription")

    def rejected_for_estop() -> bool:
        pub.publish(diag(True))
        n = len(trajs)
        r = Goal(client, _goal(0.21, 0.0, 1.0, False)).result()
        # a rejected goal publishes nothing (a goal that raced the first diagnostics message may run)
        return "e-stop latched" in r.message and not r.success and len(trajs) == n

    wait_for(rejected_for_estop, timeout_s=15.0, what="an e-stop rejection", interval_s=0.1)
    for _ in range(3):
        pub.publish(diag(False))
    wait_for(lambda: Goal(client, _goal(0.205, 0.0, 1.0, False)).result().success, timeout_s=15.0,
             what="a goal after the e-stop is released", interval_s=0.1)
    assert all(p.alive() for p in procs)


def test_stale_tip_pose_holds_then_aborts(ros_graph: RosGraph) -> None:
    procs, client, states, tips, trajs = _graph(
        ros_graph, fixture={"tip_dropout_after_s": 0.4},
        planner={"stale_pose_timeout_s": 0.2, "max_hold_s": 0.5},
    )
    g = Goal(client, _goal(0.23, 0.0, 3.0, True))
    res = g.result()
    assert not res.success and "tip pose stale" in res.message and "max_hold_s 0.5 s" in res.message
    assert "holding" in {fb.phase for _, fb in g.feedback}
    _check_trajectories(trajs)
    _, stop = rebuild(trajs[-1], NAMES)
    np.testing.assert_allclose(stop.knot_qd[-1], 0.0, atol=1e-12)
    assert res.duration < 3.0  # stopped early, well before the planned end
    assert all(p.alive() for p in procs)


def test_goal_without_a_trajectory_consumer_fails_with_reason(ros_graph: RosGraph) -> None:
    planner = spawn_planner(ros_graph, consumer_timeout_s=0.3)
    client = ActionClient(ros_graph.node, Insert, "/needle/insert")
    wait_for(client.server_is_ready, timeout_s=20.0, what="the Insert action server")
    res = Goal(client, _goal(0.21, 0.0, 1.0, False)).result()
    assert not res.success
    assert res.message.startswith("no subscriber on /needle/joint_trajectory after consumer_timeout_s 0.3 s")
    assert planner.alive()


def _watchdog_event(ros_graph: RosGraph) -> Callable[[], None]:
    """A publisher of the driver's watchdog stop event and the settled-stop event after it (the texts the driver sends)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    pub = ros_graph.node.create_publisher(String, "/needle/driver_events", QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE))
    wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=10.0, what="the planner's driver_events subscription")
    text = ("watchdog: the trajectory publisher's liveliness lease expired: trajectory 1 stopped at t = 1.000 s, "
            "40 queued step(s) dropped; holding position")
    settled = "stop settled: the hardware stopped at the cut at t = 1.000 s"

    def send() -> None:
        pub.publish(String(data=text))
        pub.publish(String(data=settled))

    return send


def test_a_watchdog_stop_with_the_planner_alive_replans_from_rest(ros_graph: RosGraph) -> None:
    procs, client, states, tips, trajs = _graph(ros_graph, planner={"max_watchdog_resumes": 1})
    stop = _watchdog_event(ros_graph)

    def stop_and_see_the_replan(g: Goal) -> None:
        n = len(trajs)
        stop()
        # a new plan from rest follows (its first point at rest)
        wait_for(lambda: any(max(abs(v) for v in m.points[0].velocities) == 0.0 for m in trajs[n:]), timeout_s=5.0,
                 what="a trajectory from rest after the watchdog stop")
        k = len(g.feedback)
        wait_for(lambda: len(g.feedback) > k + 5, timeout_s=5.0, what="feedback after the re-plan")

    g = Goal(client, _goal(0.22, 0.0005, 2.0, True))
    wait_for(lambda: any(fb.progress > 0.2 for _, fb in g.feedback), timeout_s=10.0, what="progress")
    stop_and_see_the_replan(g)
    res = g.result()
    assert res.success, res.message
    assert "re-planned from rest after 1 watchdog stop(s)" in res.message
    assert dist((res.final_tip.x, res.final_tip.y), (0.22, 0.0005)) < TOL
    # a second stop is one more than max_watchdog_resumes 1 allows: the goal aborts, naming it
    g = Goal(client, _goal(0.205, 0.0, 2.0, True))
    wait_for(lambda: any(fb.progress > 0.2 for _, fb in g.feedback), timeout_s=10.0, what="progress")
    stop_and_see_the_replan(g)
    stop()
    res = g.result()
    assert not res.success, res.message
    assert "the driver stopped the motion: watchdog:" in res.message and "max_watchdog_resumes 1 reached" in res.message
    assert all(p.alive() for p in procs)


def test_a_refused_correction_then_the_end_of_the_motion_replans_from_rest(ros_graph: RosGraph) -> None:
    # Soak insertion #42 (this round): the driver refused two corrections and ran the trajectory
    # before them to its end; the planner went on sending corrections as splices of a motion that
    # had ended, all refused ("must start at rest"), and the goal ended 0.6 mm off. The driver's
    # two events, as it sends them:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    procs, client, states, tips, trajs = _graph(ros_graph)
    pub = ros_graph.node.create_publisher(String, "/needle/driver_events", QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE))
    wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=10.0, what="the planner's driver_events subscription")
    refusal = ("rejected (splice at t = 1.000 s): t_s[35]: 0.000339 s after point 34, shorter than the minimum "
               "interval 0.001 s")
    g = Goal(client, _goal(0.22, 0.0005, 2.0, True))
    wait_for(lambda: any(fb.progress > 0.2 for _, fb in g.feedback), timeout_s=10.0, what="progress")
    n = len(trajs)
    pub.publish(String(data=refusal))
    pub.publish(String(data="trajectory 7 complete; holding position"))
    wait_for(lambda: any(max(abs(v) for v in m.points[0].velocities) == 0.0 for m in trajs[n:]), timeout_s=5.0,
             what="a trajectory from rest after the motion ended")
    res = g.result()
    assert res.success, res.message
    assert "re-planned from rest after 1 stop(s)" in res.message and "refusing a correction" in res.message
    assert "0.000339 s after point 34" in res.message
    assert dist((res.final_tip.x, res.final_tip.y), (0.22, 0.0005)) < TOL
    # A refusal, then an acceptance of the next correction, then the end of a motion: the driver
    # runs the newest plan, and nothing is re-planned.
    g = Goal(client, _goal(0.205, 0.0, 1.5, True))
    wait_for(lambda: any(fb.progress > 0.2 for _, fb in g.feedback), timeout_s=10.0, what="progress")
    for text in (refusal, "accepted trajectory 9: spliced at t = 1.200 s (10 stage and 0 swim steps)",
                 "trajectory 8 complete; holding position"):
        pub.publish(String(data=text))
    res = g.result()
    assert res.success and "re-planned" not in res.message, res.message
    assert all(p.alive() for p in procs)
