"""FAULT INJECTION (test fixture, not part of the rig): a seeded relay that drops
a fraction of the messages of best-effort state topics.

The publisher under test is started remapped (``-r /needle/tip_pose:=/needle/tip_pose_raw``);
this relay subscribes ``<topic>_raw`` and republishes on ``<topic>``, dropping each
message with probability ``--drop`` from a ``random.Random(seed)`` per topic, so
the same run drops the same messages. Raw CDR bytes are forwarded unchanged.
Counts (received, forwarded, per topic) are published as JSON on
``/fault/relay_stats`` twice a second and printed at exit.

    lossy_relay.py --topic /needle/tip_pose=geometry_msgs/msg/PoseStamped --drop 0.1 --seed 7
"""

from __future__ import annotations

import argparse
import importlib
import json
import random
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String


def _type(name: str):  # type: ignore[no-untyped-def]
    pkg, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


class LossyRelay(Node):
    def __init__(self, topics: list[tuple[str, str]], *, drop: float, seed: int, name: str) -> None:
        super().__init__(name)
        # In: best effort (matches any publisher). Out: reliable, which matches
        # reliable and best-effort subscribers alike; the loss is ours, seeded.
        qos_in = QoSProfile(depth=10, history=QoSHistoryPolicy.KEEP_LAST,
                            reliability=QoSReliabilityPolicy.BEST_EFFORT, durability=QoSDurabilityPolicy.VOLATILE)
        qos_out = QoSProfile(depth=10, history=QoSHistoryPolicy.KEEP_LAST,
                             reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)
        self.stats: dict[str, dict[str, int]] = {}
        self._lock = threading.Lock()
        for k, (topic, type_name) in enumerate(topics):
            msg_type = _type(type_name)
            pub = self.create_publisher(msg_type, topic, qos_out)
            rng = random.Random(seed * 1000 + k)
            self.stats[topic] = {"received": 0, "forwarded": 0}
            self.create_subscription(msg_type, topic + "_raw", self._forwarder(topic, pub, rng, drop), qos_in, raw=True)
        self._stats_pub = self.create_publisher(String, "/fault/relay_stats", 10)
        self.create_timer(0.5, self._publish_stats)

    def _forwarder(self, topic: str, pub, rng: random.Random, drop: float):  # type: ignore[no-untyped-def]
        counts = self.stats[topic]

        def forward(data: bytes) -> None:
            with self._lock:
                counts["received"] += 1
                if rng.random() < drop:
                    return
                counts["forwarded"] += 1
            pub.publish(data)

        return forward

    def _publish_stats(self) -> None:
        with self._lock:
            text = json.dumps(self.stats)
        self._stats_pub.publish(String(data=text))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--topic", action="append", required=True, help="TOPIC=pkg/msg/Type")
    ap.add_argument("--drop", type=float, required=True)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--name", default="fault_lossy_relay")
    args, ros_args = ap.parse_known_args()
    topics = [tuple(t.split("=", 1)) for t in args.topic]
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = LossyRelay(topics, drop=args.drop, seed=args.seed, name=args.name)  # type: ignore[arg-type]
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    signal.signal(signal.SIGTERM, lambda *_: ex.shutdown(timeout_sec=0.1))
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print("relay stats:", json.dumps(node.stats), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
