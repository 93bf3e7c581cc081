"""TEST FIXTURE, not a rig model: an ideal joint-trajectory executor with FK tip sensing.

It stands in for the driver and the tip camera so the planner can be tested on
its own:

* it executes /needle/joint_trajectory exactly, by the planner's splice rule
  (a trajectory replaces the running one from its header.stamp; each segment
  is the cubic Hermite through its end positions and velocities, as
  ros2_control rebuilds it), and publishes the result on /needle/joint_states;
* it publishes /needle/tip_pose as FK(joint_states) plus a deliberate offset
  (parameters offset_x_m, offset_y_m), modelling a tip that deviates from the
  kinematic model by a fixed amount; that offset tip is the fixture's "true" tip;
* it publishes nothing until its /needle/joint_trajectory subscription has matched a
  publisher and each of its publishers has matched ``min_subscribers`` readers (the
  planner and the test), so a test that has seen its output knows the graph is wired;
* with tip_dropout_after_s >= 0 it stops publishing the tip pose that long
  after the first trajectory arrives (to exercise stale-pose handling).

Parameters: profile (prototype), rate_hz (100), offset_x_m, offset_y_m (0),
tip_dropout_after_s (-1 = never), min_subscribers (2).
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "needle_planner"))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from needle_core.kinematics import tip_position  # noqa: E402
from needle_core.profiles import load_profile  # noqa: E402
from needle_planner import conversions as cv  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, QoSReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402


class FkTipFixture(Node):
    def __init__(self) -> None:
        super().__init__("fk_tip_fixture")
        self.declare_parameter("profile", "prototype")
        self.declare_parameter("rate_hz", 100.0)
        self.declare_parameter("offset_x_m", 0.0)
        self.declare_parameter("offset_y_m", 0.0)
        self.declare_parameter("tip_dropout_after_s", -1.0)
        self.declare_parameter("min_subscribers", 2)
        self.profile = load_profile(self.get_parameter("profile").value)
        self.names = self.profile.joint_names
        self.lengths = self.profile.geometry.lengths_m
        self.offset = np.array([self.get_parameter("offset_x_m").value, self.get_parameter("offset_y_m").value])
        self.dropout_s = float(self.get_parameter("tip_dropout_after_s").value)
        self.min_subs = int(self.get_parameter("min_subscribers").value)
        self.wired = False
        self.q0 = np.clip(np.zeros(self.profile.n_joints), self.profile.limits.position_min, self.profile.limits.position_max)
        self.lock = threading.Lock()
        self.running: list[tuple[int, object]] = []
        self.first_ns: int | None = None
        self.sub = self.create_subscription(JointTrajectory, "/needle/joint_trajectory", self.on_trajectory,
                                            QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE))
        self.js_pub = self.create_publisher(JointState, "/needle/joint_states", 10)
        self.tip_pub = self.create_publisher(PoseStamped, "/needle/tip_pose", 10)
        self.create_timer(1.0 / float(self.get_parameter("rate_hz").value), self.tick)

    def on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            stamp_ns, traj = cv.msg_to_hermite(msg, names=self.names)
        except Exception as exc:  # a fixture logs bad input and carries on, like a real consumer
            self.get_logger().error(f"rejected trajectory: {exc}")
            return
        with self.lock:
            self.running.append((stamp_ns, traj))
            if self.first_ns is None:
                self.first_ns = int(self.get_clock().now().nanoseconds)

    def state(self, now_ns: int) -> tuple[np.ndarray, np.ndarray]:
        with self.lock:
            live = [(s, t) for s, t in self.running if s <= now_ns]
            if len(live) > 1:  # older ones can never run again
                self.running = [r for r in self.running if r[0] >= live[-1][0]]
        if not live:
            return self.q0.copy(), np.zeros_like(self.q0)
        stamp_ns, traj = live[-1]
        s = traj.sample((now_ns - stamp_ns) * 1e-9)  # type: ignore[attr-defined]
        return np.asarray(s.q), np.asarray(s.qd)

    def tick(self) -> None:
        if not self.wired:
            self.wired = (self.sub.get_publisher_count() > 0 and self.js_pub.get_subscription_count() >= self.min_subs
                          and self.tip_pub.get_subscription_count() >= self.min_subs)
            if not self.wired:
                return
        now_ns = int(self.get_clock().now().nanoseconds)
        q, qd = self.state(now_ns)
        header = Header(stamp=cv.ns_to_time(now_ns), frame_id=cv.FRAME_ID)
        self.js_pub.publish(JointState(header=header, name=list(self.names), position=q.tolist(), velocity=qd.tolist()))
        if self.dropout_s >= 0.0 and self.first_ns is not None and (now_ns - self.first_ns) * 1e-9 > self.dropout_s:
            return
        tip = tip_position(self.lengths, q) + self.offset
        pose = PoseStamped(header=header, pose=cv.xy_to_pose(tip, float(np.sum(q[1:]))))
        self.tip_pub.publish(pose)


def main() -> None:
    rclpy.init(args=sys.argv)
    node = FkTipFixture()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
