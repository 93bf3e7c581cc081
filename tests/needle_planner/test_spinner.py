"""SubscriptionSpinner: a node's subscription callbacks from one wait set, over DDS."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import pytest
import rclpy
from rclpy.parameter import Parameter
from std_msgs.msg import Header, String

from rosutil import RosGraph, wait_for

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "needle_planner"))

from needle_planner.spinner import SubscriptionSpinner  # noqa: E402

QUIET = [Parameter("start_type_description_service", Parameter.Type.BOOL, False)]


def _inputs(graph: RosGraph, name: str) -> rclpy.node.Node:
    return rclpy.create_node(name, context=graph.node.context, start_parameter_services=False,
                             parameter_overrides=QUIET)


def test_every_message_of_every_subscription_reaches_its_callback_in_order(ros_graph: RosGraph) -> None:
    node = _inputs(ros_graph, "spinner_under_test")
    headers: list[str] = []
    texts: list[str] = []
    node.create_subscription(Header, "/needle/test_spin_a", lambda m: headers.append(m.frame_id), 100)
    node.create_subscription(String, "/needle/test_spin_b", lambda m: texts.append(m.data), 100)
    spinner = SubscriptionSpinner(node)
    thread = threading.Thread(target=spinner.spin, daemon=True)
    thread.start()
    pub_a = ros_graph.node.create_publisher(Header, "/needle/test_spin_a", 100)
    pub_b = ros_graph.node.create_publisher(String, "/needle/test_spin_b", 100)
    try:
        wait_for(lambda: pub_a.get_subscription_count() > 0 and pub_b.get_subscription_count() > 0,
                 timeout_s=10.0, what="both subscriptions matched")
        for k in range(50):
            pub_a.publish(Header(frame_id=str(k)))
            pub_b.publish(String(data=str(100 + k)))
        wait_for(lambda: len(headers) == 50 and len(texts) == 50, timeout_s=10.0, what="all 100 messages")
        assert headers == [str(k) for k in range(50)]
        assert texts == [str(100 + k) for k in range(50)]
    finally:
        spinner.shutdown()
        thread.join(timeout=5.0)
        alive = thread.is_alive()
        spinner.destroy()
        node.destroy_node()
    # shutdown() wakes the wait at once: the loop ends well before its 0.5 s wait would
    assert not alive


def test_a_node_with_a_timer_or_a_service_is_refused_by_name(ros_graph: RosGraph) -> None:
    node = _inputs(ros_graph, "spinner_refuses")
    try:
        node.create_timer(1.0, lambda: None)
        with pytest.raises(ValueError, match="node 'spinner_refuses': has timers; a SubscriptionSpinner serves "
                                             "subscriptions only"):
            SubscriptionSpinner(node)
    finally:
        node.destroy_node()
    plain = rclpy.create_node("spinner_refuses_services", context=ros_graph.node.context)
    try:
        with pytest.raises(ValueError, match="has services"):
            SubscriptionSpinner(plain)  # parameter services, as every node has by default
    finally:
        plain.destroy_node()


def test_a_callbacks_exception_leaves_spin(ros_graph: RosGraph) -> None:
    node = _inputs(ros_graph, "spinner_raises")

    def boom(msg: Header) -> None:
        raise RuntimeError(f"bad message {msg.frame_id}")

    node.create_subscription(Header, "/needle/test_spin_raise", boom, 10)
    spinner = SubscriptionSpinner(node)
    caught: list[BaseException] = []

    def run() -> None:
        try:
            spinner.spin()
        except RuntimeError as exc:
            caught.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    pub = ros_graph.node.create_publisher(Header, "/needle/test_spin_raise", 10)
    try:
        wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=10.0, what="the subscription matched")
        pub.publish(Header(frame_id="x"))
        wait_for(lambda: bool(caught), timeout_s=10.0, what="the callback's exception")
        assert str(caught[0]) == "bad message x"
    finally:
        spinner.shutdown()
        thread.join(timeout=5.0)
        spinner.destroy()
        node.destroy_node()
