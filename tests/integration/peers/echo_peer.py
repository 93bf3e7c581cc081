"""A peer process for the smoke test: echoes a needle_interfaces message, answers
a PlanInsertion call and executes an Insert goal (with feedback), so that the
test process and this one exchange all three kinds of interface over Fast DDS.
It is a test fixture, not part of the rig."""

from __future__ import annotations

import rclpy
from geometry_msgs.msg import Point
from needle_interfaces.action import Insert
from needle_interfaces.msg import StepPulseTrain
from needle_interfaces.srv import PlanInsertion
from rclpy.action import ActionServer
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectoryPoint


class EchoPeer(Node):
    def __init__(self) -> None:
        super().__init__("echo_peer")
        self._pub = self.create_publisher(StepPulseTrain, "/smoke/out", 10)
        self.create_subscription(StepPulseTrain, "/smoke/in", self._echo, 10)
        self.create_service(PlanInsertion, "/smoke/plan", self._plan)
        self._action = ActionServer(self, Insert, "/smoke/insert", self._insert)

    def _echo(self, msg: StepPulseTrain) -> None:
        msg.sequence += 1
        self._pub.publish(msg)

    def _plan(self, req: PlanInsertion.Request, resp: PlanInsertion.Response) -> PlanInsertion.Response:
        resp.success = True
        resp.message = f"strategy={req.strategy}"
        resp.trajectory.joint_names = ["insertion", "theta2", "theta3"]
        pt = JointTrajectoryPoint()
        pt.positions = [req.target.x, req.target.y, req.duration]
        resp.trajectory.points = [pt]
        resp.bending_energy = req.target.x + req.target.y
        return resp

    def _insert(self, handle):  # type: ignore[no-untyped-def]
        for i in range(3):
            fb = Insert.Feedback()
            fb.phase = "inserting"
            fb.progress = (i + 1) / 3.0
            handle.publish_feedback(fb)
        handle.succeed()
        res = Insert.Result()
        res.success = True
        res.message = "closed" if handle.request.closed_loop else "open"
        res.final_tip = Point(x=handle.request.target.x, y=handle.request.target.y, z=0.0)
        res.duration = handle.request.duration
        return res


def main() -> None:
    rclpy.init()
    node = EchoPeer()
    ex = MultiThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


if __name__ == "__main__":
    main()
