"""The real ``tissue_sim`` process over DDS: joint states in, tip pose and tissue state out."""

from __future__ import annotations

import math
import signal
import time

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from needle_interfaces.msg import StageLoad, TissueState
from rosutil import RosGraph, wait_for

NAMES = ["insertion", "theta2", "theta3"]


def _stamp_s(msg: TissueState) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _js(t_s: float, positions: list[float], names: list[str] = NAMES) -> JointState:
    msg = JointState()
    ns = int(round(t_s * 1e9))
    msg.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    msg.name = names
    msg.position = positions
    return msg


def test_tissue_node_follows_joint_states_and_survives_bad_input(ros_graph: RosGraph) -> None:
    proc = ros_graph.spawn("needle_sim", "tissue_sim", params={"publish_rate_hz": 50.0})
    poses = ros_graph.collect(PoseStamped, "/needle/tip_pose")
    states = ros_graph.collect(TissueState, "/needle/tissue_state")
    loads = ros_graph.collect(StageLoad, "/needle/stage_load")
    pub = ros_graph.node.create_publisher(JointState, "/needle/joint_states", 50)
    wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=20.0, what="tissue_sim subscribing")

    # Drive the needle 20 mm in (the capsule, 5 mm ahead of the tip, punctures at 13 mm).
    t = 100.0
    v = 0.003
    sent = {"k": 0}

    def push(n: int) -> None:
        # In batches, waiting for the node to catch up: a burst would overrun its queue.
        for _ in range(0, n, 10):
            for _ in range(10):
                k = sent["k"]
                pub.publish(_js(t + k * 0.01, [v * 0.01 * k * 3.0, 0.0, 0.0]))
                sent["k"] = k + 1
            last_t = t + (sent["k"] - 1) * 0.01
            # Outputs go out once per 0.02 s publish period of the stamps.
            wait_for(lambda: states and _stamp_s(states[-1]) >= last_t - 0.02 - 1e-6, timeout_s=10.0,
                     what=f"tissue state within 0.02 s of t = {last_t:.2f} s")

    # 0.01 s apart in stamps, 0.09 mm per message: 20 mm in ~222 messages.
    push(230)
    wait_for(lambda: states and states[-1].phase == "punctured", timeout_s=20.0, what="a punctured tissue state")
    last = states[-1]
    assert last.cutting_force == 0.94
    assert last.header.frame_id == "world"
    assert math.isfinite(last.puncture_time)
    wait_for(lambda: poses, timeout_s=10.0, what="a tip pose")
    assert poses[-1].header.frame_id == "world"
    assert poses[-1].pose.position.x > 0.215
    wait_for(lambda: loads and loads[-1].force > 0.94, timeout_s=10.0, what="a stage load")

    # Bad input: NaN, an unknown joint, time going backwards. Each is rejected, nothing
    # is published from it, and the node stays alive and keeps working.
    n_states = len(states)
    pub.publish(_js(t + sent["k"] * 0.01, [0.02, math.nan, 0.0]))
    pub.publish(_js(t + sent["k"] * 0.01, [0.02, 0.0, 0.0], names=["insertion", "theta2", "wrist"]))
    pub.publish(_js(t, [0.0, 0.0, 0.0]))
    wait_for(lambda: proc.output().count("joint_states rejected") >= 3, timeout_s=10.0,
             what="three rejection warnings")
    out = proc.output()
    assert "position[1] (theta2)" in out and "'wrist'" in out and "backwards" in out
    assert proc.alive()
    assert all(s.depth > 0.0 for s in states[n_states:])
    push(20)
    assert states[-1].phase == "punctured" and states[-1].cutting_force == 0.94
    assert proc.alive()


def test_with_sim_time_the_node_follows_clock_and_stamps(ros_graph: RosGraph) -> None:
    from rosgraph_msgs.msg import Clock

    proc = ros_graph.spawn("needle_sim", "tissue_sim", params={"use_sim_time": True, "publish_rate_hz": 50.0})
    states = ros_graph.collect(TissueState, "/needle/tissue_state")
    clock = ros_graph.node.create_publisher(Clock, "/clock", 10)
    pub = ros_graph.node.create_publisher(JointState, "/needle/joint_states", 50)
    wait_for(lambda: pub.get_subscription_count() > 0 and clock.get_subscription_count() > 0,
             timeout_s=20.0, what="tissue_sim subscribing to joint states and /clock")
    t0 = 50.0
    k = 0

    def tick(n: int) -> None:
        nonlocal k
        before = _stamp_s(states[-1]) if states else -1.0
        for _ in range(n):
            t = t0 + 0.01 * k
            pub.publish(_js(t, [0.001 * k, 0.0, 0.0]))
            c = Clock()
            c.clock = _js(t, [0.0, 0.0, 0.0]).header.stamp
            clock.publish(c)
            k += 1
        # Every 0.1 s of sim time spans five publish periods: a newer state must come.
        wait_for(lambda: states and _stamp_s(states[-1]) > before, timeout_s=10.0,
                 what=f"a tissue state newer than {before:.2f} s")

    for _ in range(10):
        tick(10)
    assert proc.alive()
    stamps = [_stamp_s(s) for s in states]
    # Stamps are the physics grid on the joint states' sim time, not wall time.
    assert all(t0 <= s <= t0 + 0.01 * k for s in stamps)
    assert all(abs(s * 1000.0 - round(s * 1000.0)) < 1e-6 for s in stamps)
    assert stamps == sorted(stamps)


def test_a_bad_parameter_stops_the_node_with_one_line_naming_it(ros_graph: RosGraph) -> None:
    proc = ros_graph.spawn("needle_sim", "tissue_sim", params={"tissue_profile": "spleen"})
    wait_for(lambda: not proc.alive(), timeout_s=20.0, what="tissue_sim to refuse the parameter")
    assert proc.proc is not None and proc.proc.returncode == 2
    assert "tissue_profile: got 'spleen'" in proc.output()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_while_publishing_exits_cleanly(ros_graph: RosGraph, sig: signal.Signals) -> None:
    """A tissue_sim publishing at 500 Hz (fed joint states at 500 Hz) stopped by SIGINT or SIGTERM
    exits 0, three times per signal: a publish caught by the signal's shutdown is a normal stop."""
    feed = ros_graph.node.create_publisher(JointState, "/needle/joint_states", 10)
    timer = ros_graph.node.create_timer(0.002, lambda: feed.publish(_js(time.time(), [0.1, 0.0, 0.0])))
    poses: list[PoseStamped] = []
    ros_graph.node.create_subscription(PoseStamped, "/needle/tip_pose", poses.append, 10)
    try:
        for _ in range(3):
            proc = ros_graph.spawn("needle_sim", "tissue_sim", params={"publish_rate_hz": 500.0})
            n0 = len(poses)
            wait_for(lambda: len(poses) > n0 + 50, timeout_s=15.0, what="tissue_sim publishing")
            proc.signal(sig)
            assert proc.proc is not None
            code = proc.proc.wait(timeout=10.0)
            out = proc.output()
            assert code == 0 and "Traceback" not in out, f"{sig.name}: exit {code}: {out[-1500:]}"
    finally:
        ros_graph.node.destroy_timer(timer)
