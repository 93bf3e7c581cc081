"""NewestMessage: the planner's on-demand take of the newest joint state, over DDS."""

from __future__ import annotations

import sys
from pathlib import Path

import rclpy
from std_msgs.msg import Header

from rosutil import RosGraph, wait_for

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "needle_planner"))

from needle_planner.node import NewestMessage  # noqa: E402


def test_a_take_gives_the_newest_message_then_none_until_another_arrives(ros_graph: RosGraph) -> None:
    samples = rclpy.create_node("samples_under_test", context=ros_graph.node.context)  # spun by no executor
    newest = NewestMessage(samples, Header, "/needle/test_samples")
    pub = ros_graph.node.create_publisher(Header, "/needle/test_samples", 10)
    try:
        wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=10.0, what="the sampler matched")
        seen: list[str] = []

        def got_last() -> bool:
            msg = newest.take()
            if msg is not None:
                seen.append(msg.frame_id)
            return bool(seen) and seen[-1] == "3"

        for k in ("1", "2", "3"):
            pub.publish(Header(frame_id=k))
        wait_for(got_last, timeout_s=10.0, what="message 3 taken")
        assert seen == sorted(seen) and len(seen) <= 3, seen  # in order, none twice
        assert newest.take() is None  # nothing new since
        pub.publish(Header(frame_id="4"))
        wait_for(lambda: (m := newest.take()) is not None and m.frame_id == "4", timeout_s=10.0,
                 what="message 4 taken")
    finally:
        samples.destroy_node()
