"""A test fixture, not part of the rig: a small deterministic sim-time lifecycle
node shaped like the driver, for testing record -> replay -> compare before
(and independently of) the real nodes.

On each /needle/joint_trajectory it queues one StepPulseTrain per motor
("stage" from the first joint, "swim" from the second); a timer on sim time
(``chunk_period_s``) publishes the queued chunks one per tick on
/needle/step_pulses, stamped with the sim time of the tick, so that the outputs
depend on the trajectory, on the clock and on the parameter ``gain`` (which
scales the step offsets), and on nothing else.
"""

from __future__ import annotations

from collections import deque

import rclpy
from builtin_interfaces.msg import Time
from needle_interfaces.msg import StepPulseTrain
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class ReplayPeer(LifecycleNode):
    def __init__(self) -> None:
        super().__init__("replay_peer")
        self.declare_parameter("gain", 1.0)
        self.declare_parameter("chunk_period_s", 0.05)
        self._queue: deque[StepPulseTrain] = deque()
        self._position = {"stage": 0, "swim": 0}
        self._trajectory_id = 0
        self._pub = None
        self._sub = None
        self._timer = None

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self._pub = self.create_lifecycle_publisher(StepPulseTrain, "/needle/step_pulses", qos)
        self._sub = self.create_subscription(JointTrajectory, "/needle/joint_trajectory", self._on_trajectory, qos)
        period = float(self.get_parameter("chunk_period_s").value)
        self._timer = self.create_timer(period, self._tick)
        return TransitionCallbackReturn.SUCCESS

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        self._trajectory_id += 1
        gain = float(self.get_parameter("gain").value)
        start_ns = self.get_clock().now().nanoseconds + 50_000_000
        for j, motor in enumerate(("stage", "swim")):
            chunk = StepPulseTrain(motor=motor, trajectory_id=self._trajectory_id, sequence=0, last=True)
            offsets, dirs = [], []
            prev = 0.0
            for k, pt in enumerate(msg.points):
                t = pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
                offsets.append(gain * t + 1e-4 * k)
                dirs.append(1 if pt.positions[j] >= prev else -1)
                prev = pt.positions[j]
            chunk.step_offsets, chunk.directions = offsets, dirs
            chunk.start_time = _time(start_ns)
            chunk.position_before = self._position[motor]
            self._position[motor] += sum(dirs)
            chunk.position_after = self._position[motor]
            chunk.pulse_width, chunk.min_pulse_width, chunk.min_step_spacing = 5e-6, 2.5e-6, 1e-4
            self._queue.append(chunk)

    def _tick(self) -> None:
        if self._queue and self._pub is not None:
            chunk = self._queue.popleft()
            chunk.header.stamp = self.get_clock().now().to_msg()
            self._pub.publish(chunk)


def main() -> None:
    rclpy.init()
    node = ReplayPeer()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
