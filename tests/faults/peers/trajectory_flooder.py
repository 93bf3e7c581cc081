"""FAULT INJECTION (test fixture, not part of the rig): floods
/needle/joint_trajectory with a seeded mix of malformed, out-of-limit and
plausible trajectories, to load the driver while the tests e-stop it.

Plausible ones start at the latest /needle/joint_states positions and move a
little, so an unlatched driver would accept them; the rest are rejected by the
driver's validation. ``--plausible`` is their fraction (the rest split evenly
between out-of-limit and malformed); ``--rate-hz`` messages per second; the
counts sent are published on /fault/flood_stats (JSON) ten times a second (a test counting
what was sent in a window is then off by at most 0.1 s of it).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import threading

import rclpy
from builtin_interfaces.msg import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.duration import Duration as RosDuration
from rclpy.qos import LivelinessPolicy, QoSProfile, QoSReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

JOINTS = ["insertion", "theta2", "theta3"]


def _dur(t: float) -> Duration:
    sec = int(math.floor(t))
    return Duration(sec=sec, nanosec=int((t - sec) * 1e9))


class Flooder(Node):
    def __init__(self, *, rate_hz: float, seed: int, plausible: float, name: str) -> None:
        super().__init__(name)
        self._plausible = plausible
        self._rng = random.Random(seed)
        # A short liveliness lease: the driver connects only sources offering one no longer than its own.
        qos = QoSProfile(depth=50, reliability=QoSReliabilityPolicy.RELIABLE, liveliness=LivelinessPolicy.AUTOMATIC,
                         liveliness_lease_duration=RosDuration(seconds=0.01))
        self._pub = self.create_publisher(JointTrajectory, "/needle/joint_trajectory", qos)
        self._stats = self.create_publisher(String, "/fault/flood_stats", 10)
        self.create_subscription(JointState, "/needle/joint_states", self._state, qos_profile_sensor_data)
        self._q = [0.0, 0.0, 0.0]
        self.sent = {"plausible": 0, "malformed": 0, "out_of_limit": 0}
        self._lock = threading.Lock()
        self.create_timer(1.0 / rate_hz, self._flood)
        self.create_timer(0.1, lambda: self._stats.publish(String(data=json.dumps({"node": name, **self.sent}))))

    def _state(self, msg: JointState) -> None:
        pos = dict(zip(msg.name, msg.position))
        if all(j in pos for j in JOINTS):
            self._q = [float(pos[j]) for j in JOINTS]

    def _flood(self) -> None:
        r = self._rng.random()
        msg = JointTrajectory()
        if r < self._plausible:
            kind = "plausible"
            msg.joint_names = list(JOINTS)
            q0 = list(self._q)
            q1 = [q0[0] + self._rng.uniform(0.0, 0.002), q0[1] + self._rng.uniform(-0.01, 0.01),
                  q0[2] + self._rng.uniform(-0.02, 0.02)]
            msg.points = [JointTrajectoryPoint(positions=q0, velocities=[0.0] * 3, time_from_start=_dur(0.0)),
                          JointTrajectoryPoint(positions=q1, velocities=[0.0] * 3, time_from_start=_dur(0.5))]
        elif r < self._plausible + 0.5 * (1.0 - self._plausible):
            kind = "out_of_limit"
            msg.joint_names = list(JOINTS)
            q0 = list(self._q)
            q1 = [q0[0] + self._rng.uniform(0.1, 5.0), self._rng.uniform(-50, 50), self._rng.uniform(-50, 50)]
            msg.points = [JointTrajectoryPoint(positions=q0, time_from_start=_dur(0.0)),
                          JointTrajectoryPoint(positions=q1, time_from_start=_dur(self._rng.uniform(0.001, 0.05)))]
        else:
            kind = "malformed"
            choice = self._rng.randrange(5)
            if choice == 0:
                msg.joint_names = ["insertion"]
                msg.points = [JointTrajectoryPoint(positions=[0.0, 1.0, 2.0])]
            elif choice == 1:
                msg.joint_names = list(JOINTS)
                msg.points = []
            elif choice == 2:
                msg.joint_names = list(JOINTS)
                msg.points = [JointTrajectoryPoint(positions=[math.nan, math.inf, -math.inf], time_from_start=_dur(1.0))]
            elif choice == 3:
                msg.joint_names = ["bogus", "theta2", "theta3"]
                msg.points = [JointTrajectoryPoint(positions=[0.0, 0.0, 0.0], time_from_start=_dur(1.0))]
            else:
                msg.joint_names = list(JOINTS)
                msg.points = [JointTrajectoryPoint(positions=list(self._q), time_from_start=_dur(1.0)),
                              JointTrajectoryPoint(positions=list(self._q), time_from_start=_dur(0.5))]
        self._pub.publish(msg)
        self.sent[kind] += 1


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate-hz", type=float, default=200.0)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--plausible", type=float, default=0.3, help="fraction of plausible trajectories")
    ap.add_argument("--name", default="fault_trajectory_flooder")
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = Flooder(rate_hz=args.rate_hz, seed=args.seed, plausible=args.plausible, name=args.name)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print("flood stats:", json.dumps(node.sent), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
