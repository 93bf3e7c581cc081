"""LOAD GENERATOR (test fixture, not part of the rig): publishes std_msgs/Header
messages at a fixed rate for a fixed time, numbered in ``frame_id`` (0, 1, ...),
so that a recorder's bag can be checked message by message.

It waits until ``--subscribers`` subscriptions have matched before the first
message, paces on absolute deadlines (no drift), then publishes the count sent
as JSON on /fault/load_stats (reliable, transient local) and stays alive (so
reliable retransmissions can complete) until it is stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header, String


class RatePublisher(Node):
    def __init__(self, *, topic: str, rate_hz: float, duration_s: float, subscribers: int) -> None:
        super().__init__("fault_rate_publisher")
        self._pub = self.create_publisher(Header, topic, QoSProfile(
            depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
        self._stats = self.create_publisher(String, "/fault/load_stats", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._rate_hz, self._duration_s, self._subscribers = rate_hz, duration_s, subscribers
        self.sent = 0
        self.late = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        gate = threading.Event()
        while self._pub.get_subscription_count() < self._subscribers:
            gate.wait(0.01)
        n = int(round(self._rate_hz * self._duration_s))
        period = 1.0 / self._rate_hz
        t0 = time.monotonic()
        for k in range(n):
            due = t0 + k * period
            wait = due - time.monotonic()
            if wait > 0:
                gate.wait(wait)
            elif wait < -period:
                self.late += 1
            msg = Header(frame_id=str(k))
            msg.stamp = self.get_clock().now().to_msg()
            self._pub.publish(msg)
            self.sent += 1
        elapsed = time.monotonic() - t0
        self._stats.publish(String(data=json.dumps({"sent": self.sent, "elapsed_s": elapsed, "late": self.late})))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--topic", default="/needle/soak_load")
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--subscribers", type=int, default=1)
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = RatePublisher(topic=args.topic, rate_hz=args.rate_hz, duration_s=args.duration, subscribers=args.subscribers)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
