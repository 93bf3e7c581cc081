"""The real stack: two OS processes exchange a needle_interfaces message, a
service call and an action goal over Fast DDS, on a private domain."""

from __future__ import annotations

import os
from pathlib import Path

from geometry_msgs.msg import Point
from needle_interfaces.action import Insert
from needle_interfaces.msg import StepPulseTrain
from needle_interfaces.srv import PlanInsertion
from rclpy.action import ActionClient
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rosutil import RosGraph, wait_for

PEER = Path(__file__).resolve().parent / "peers" / "echo_peer.py"


def test_message_service_and_action_across_processes(ros_graph: RosGraph) -> None:
    peer = ros_graph.spawn_python(PEER, name="echo_peer")
    assert peer.pid != os.getpid()
    node = ros_graph.node

    # message: publish until the echo arrives (discovery takes a moment)
    got = ros_graph.collect(StepPulseTrain, "/smoke/out")
    pub = node.create_publisher(StepPulseTrain, "/smoke/in", QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE))
    msg = StepPulseTrain(motor="stage", sequence=41, step_offsets=[0.001, 0.002], directions=[1, -1])

    def echoed() -> bool:
        if not got:
            pub.publish(msg)
        return bool(got)

    wait_for(echoed, timeout_s=20.0, what="the echoed StepPulseTrain", interval_s=0.05)
    assert got[0].sequence == 42 and list(got[0].step_offsets) == [0.001, 0.002]
    assert list(got[0].directions) == [1, -1]

    # service
    client = ros_graph.wait_for_service(PlanInsertion, "/smoke/plan")
    req = PlanInsertion.Request(target=Point(x=0.23, y=0.002, z=0.0), duration=4.0, strategy="cubic")
    resp = ros_graph.call(client, req)
    assert resp.success and resp.message == "strategy=cubic"
    assert list(resp.trajectory.joint_names) == ["insertion", "theta2", "theta3"]
    assert list(resp.trajectory.points[0].positions) == [0.23, 0.002, 4.0]

    # action, with feedback
    ac = ActionClient(node, Insert, "/smoke/insert")
    wait_for(ac.server_is_ready, timeout_s=20.0, what="the Insert action server")
    feedback: list[float] = []
    goal = Insert.Goal(target=Point(x=0.22, y=-0.001, z=0.0), duration=3.0, closed_loop=True)
    send = ac.send_goal_async(goal, feedback_callback=lambda fb: feedback.append(fb.feedback.progress))
    wait_for(send.done, timeout_s=10.0, what="goal acceptance")
    handle = send.result()
    assert handle.accepted
    res_future = handle.get_result_async()
    wait_for(res_future.done, timeout_s=10.0, what="the Insert result")
    result = res_future.result().result
    assert result.success and result.message == "closed"
    assert (result.final_tip.x, result.final_tip.y) == (0.22, -0.001)
    assert result.duration == 3.0
    assert peer.alive()


def test_a_message_names_its_senders_process_in_its_publisher_gid(ros_graph: RosGraph) -> None:
    """The driver finds a trajectory source's lifeline from the GID alone (needle_core.lifeline):
    the GID of a message from another process carries that process's id, as the OS numbers it."""
    from needle_core.lifeline import sender_process_key

    peer = ros_graph.spawn_python(PEER, name="echo_peer")
    node = ros_graph.node
    gids: list[bytes] = []
    node.create_subscription(StepPulseTrain, "/smoke/out",
                             lambda _m, info: gids.append(bytes(info["publisher_gid"]["data"])[:16]), 10)
    pub = node.create_publisher(StepPulseTrain, "/smoke/in", 10)

    def echoed() -> bool:
        if not gids:
            pub.publish(StepPulseTrain(motor="stage"))
        return bool(gids)

    wait_for(echoed, timeout_s=20.0, what="an echo from the peer", interval_s=0.05)
    assert sender_process_key(gids[0]) == peer.pid & 0xFFFF
