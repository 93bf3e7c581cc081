"""The driver's lease watch takes no trajectories but still hears the writers' liveliness.

needle_driver.node.LEASE_WATCH_FILTER is the content filter of the safety thread's lease
subscription: it must pass no message (that thread then does not wake 200 times a second
for messages it drops), and it must not change which writers match or how their liveliness
is reported. Checked over DDS in this process, against an unfiltered subscription of the
same topic and QoS, from a publisher in another process.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription_content_filter_options import ContentFilterOptions
from trajectory_msgs.msg import JointTrajectory

from needle_driver.node import LEASE_WATCH_FILTER
from rosutil import RosGraph, wait_for

TOPIC = "/test/lease_filter"
MESSAGES = 40


_PEER = """
import rclpy
from builtin_interfaces.msg import Duration as DurationMsg
from rclpy.duration import Duration
from rclpy.qos import LivelinessPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

rclpy.init()
node = rclpy.create_node("lease_filter_peer")
qos = QoSProfile(depth={n}, reliability=ReliabilityPolicy.RELIABLE, liveliness=LivelinessPolicy.AUTOMATIC,
                 liveliness_lease_duration=Duration(seconds=0.5))
pub = node.create_publisher(JointTrajectory, {topic!r}, qos)
state = {{"sent": False}}


def tick():
    if state["sent"] or pub.get_subscription_count() < 2:
        return
    for k in range({n}):
        msg = JointTrajectory()
        # The frame ids a trajectory may carry: the planner's, none, and anything else.
        msg.header.frame_id = ("needle_base", "", "x" * k)[k % 3]
        msg.header.stamp.sec = k
        msg.joint_names = ["stage", "links"]
        msg.points = [JointTrajectoryPoint(positions=[0.001 * k, 0.0], time_from_start=DurationMsg(sec=1))]
        pub.publish(msg)
    state["sent"] = True


node.create_timer(0.05, tick)
rclpy.spin(node)
"""


def _qos() -> QoSProfile:
    return QoSProfile(depth=MESSAGES, reliability=ReliabilityPolicy.RELIABLE, liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(seconds=0.5))


def test_the_lease_watch_filter_passes_no_message_and_keeps_the_liveliness(ros_graph: RosGraph, tmp_path: Path) -> None:
    node = ros_graph.node
    filtered: list[Any] = []
    unfiltered: list[Any] = []
    alive: list[int] = []
    sub = node.create_subscription(
        JointTrajectory, TOPIC, filtered.append, _qos(), raw=True,
        event_callbacks=SubscriptionEventCallbacks(liveliness=lambda ev: alive.append(ev.alive_count)),
        content_filter_options=ContentFilterOptions(filter_expression=LEASE_WATCH_FILTER, expression_parameters=[]))
    node.create_subscription(JointTrajectory, TOPIC, unfiltered.append, _qos(), raw=True)
    assert sub.is_cft_enabled, "the middleware took no content filter: the lease watch would wake for every message"
    script = tmp_path / "lease_filter_peer.py"
    script.write_text(_PEER.format(n=MESSAGES, topic=TOPIC))
    peer = ros_graph.spawn_python(script, name="lease_filter_peer")
    wait_for(lambda: bool(alive) and alive[-1] == 1, timeout_s=20.0, what="the writer reported alive to the watch")
    wait_for(lambda: len(unfiltered) == MESSAGES, timeout_s=20.0, what=f"{MESSAGES} trajectories unfiltered")
    # The filtered reader was sent the same messages, and the other has them all by now.
    assert filtered == []
    peer.signal(signal.SIGKILL)
    wait_for(lambda: alive[-1] == 0, timeout_s=10.0, what="the killed writer's lease reported lost to the watch")
