"""NodeSpinner: a node's subscriptions, timers and services from one wait set, over DDS."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
import rclpy
from rclpy.parameter import Parameter
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import Header, String
from std_srvs.srv import SetBool

from rosutil import RosGraph, wait_for

from needle_ros.spinner import NodeSpinner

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
    spinner = NodeSpinner(node)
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


def test_a_node_with_a_client_is_refused_by_name(ros_graph: RosGraph) -> None:
    node = _inputs(ros_graph, "spinner_refuses")
    try:
        node.create_client(SetBool, "/needle/test_spin_client")
        with pytest.raises(ValueError, match="node 'spinner_refuses': has clients; a NodeSpinner serves "
                                             "subscriptions, timers and services only"):
            NodeSpinner(node)
    finally:
        node.destroy_node()
    node = _inputs(ros_graph, "spinner_refuses_guards")
    try:
        node.create_guard_condition(lambda: None)  # nothing here would wait on it
        with pytest.raises(ValueError, match="has guard conditions"):
            NodeSpinner(node)
    finally:
        node.destroy_node()


def test_a_callbacks_exception_leaves_spin(ros_graph: RosGraph) -> None:
    node = _inputs(ros_graph, "spinner_raises")

    def boom(msg: Header) -> None:
        raise RuntimeError(f"bad message {msg.frame_id}")

    node.create_subscription(Header, "/needle/test_spin_raise", boom, 10)
    spinner = NodeSpinner(node)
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


@contextmanager
def _spinning(node: rclpy.node.Node) -> Iterator[NodeSpinner]:
    spinner = NodeSpinner(node)
    thread = threading.Thread(target=spinner.spin, daemon=True)
    thread.start()
    try:
        yield spinner
    finally:
        spinner.shutdown()
        thread.join(timeout=5.0)
        spinner.destroy()
        node.destroy_node()


def test_a_timer_fires_at_its_period(ros_graph: RosGraph) -> None:
    node = _inputs(ros_graph, "spinner_timer")
    ticks: list[float] = []
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    with _spinning(node):
        wait_for(lambda: len(ticks) >= 51, timeout_s=10.0, what="51 ticks of a 10 ms timer")
    # 50 periods of 10 ms: the timer keeps its own grid (rcl), so the span is 0.5 s give or take
    # a late first or last tick; a wait that ignored the timer would tick every 0.5 s.
    assert 0.45 < ticks[50] - ticks[0] < 0.75


def test_a_service_is_answered_and_the_parameter_services_too(ros_graph: RosGraph) -> None:
    node = rclpy.create_node("spinner_services", context=ros_graph.node.context,
                             parameter_overrides=[Parameter("gain", Parameter.Type.DOUBLE, 2.5)],
                             automatically_declare_parameters_from_overrides=True)
    asked: list[bool] = []

    def answer(req: Any, resp: Any) -> Any:
        asked.append(bool(req.data))
        resp.success, resp.message = True, f"got {req.data}"
        return resp

    node.create_service(SetBool, "/needle/test_spin_service", answer)
    with _spinning(node):
        client = ros_graph.wait_for_service(SetBool, "/needle/test_spin_service")
        resp = ros_graph.call(client, SetBool.Request(data=True))
        assert (resp.success, resp.message, asked) == (True, "got True", [True])
        params = ros_graph.wait_for_service(GetParameters, "/spinner_services/get_parameters")
        values = ros_graph.call(params, GetParameters.Request(names=["gain"])).values
        assert [v.double_value for v in values] == [2.5]


def test_a_callback_taking_the_message_info_gets_it(ros_graph: RosGraph) -> None:
    node = _inputs(ros_graph, "spinner_info")
    infos: list[Any] = []
    node.create_subscription(Header, "/needle/test_spin_info", lambda msg, info: infos.append((msg.frame_id, info)), 10)
    pub = ros_graph.node.create_publisher(Header, "/needle/test_spin_info", 10)
    with _spinning(node):
        wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=10.0, what="the subscription matched")
        before_ns = time.time_ns()
        pub.publish(Header(frame_id="x"))
        wait_for(lambda: bool(infos), timeout_s=10.0, what="the message and its info")
    frame, info = infos[0]
    assert frame == "x"
    # The middleware's receive stamp (system clock) lies after the publish.
    assert info["received_timestamp"] >= before_ns
    assert len(bytes(info["publisher_gid"]["data"])) in (16, 24)


def test_a_timer_made_in_a_callback_is_served_and_a_destroyed_one_is_not(ros_graph: RosGraph) -> None:
    # As the driver's lifecycle transitions do: on_activate (a service callback) makes the
    # stream timers, on_deactivate destroys them.
    node = _inputs(ros_graph, "spinner_entities")
    ticks: dict[str, int] = {}
    made: dict[str, Any] = {}
    at_destroy: dict[str, int] = {}

    def tick(name: str) -> None:
        ticks[name] = ticks.get(name, 0) + 1

    def on_cmd(msg: String) -> None:
        verb, name = msg.data.split()
        if verb == "make":
            made[name] = node.create_timer(0.01, lambda: tick(name))
        else:
            node.destroy_timer(made.pop(name))
            at_destroy[name] = ticks.get(name, 0)

    node.create_subscription(String, "/needle/test_spin_entities", on_cmd, 10)
    pub = ros_graph.node.create_publisher(String, "/needle/test_spin_entities", 10)
    with _spinning(node):
        wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=10.0, what="the subscription matched")
        pub.publish(String(data="make a"))
        wait_for(lambda: ticks.get("a", 0) >= 5, timeout_s=2.0, what="5 ticks of the timer made in a callback")
        pub.publish(String(data="destroy a"))
        pub.publish(String(data="make b"))
        # Ten periods of the other timer, made after a was destroyed: a does not tick in them.
        wait_for(lambda: ticks.get("b", 0) >= 10, timeout_s=2.0, what="10 ticks of the second timer")
        assert ticks["a"] == at_destroy["a"]
