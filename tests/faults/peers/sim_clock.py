"""FAULT INJECTION (test fixture, not part of the rig): a /clock publisher for
nodes started with ``use_sim_time:=true``, which can be told to misbehave.

Sim time starts at ``--start`` s and advances at ``--speed`` times wall time,
published every ``1/--rate-hz`` s. Commands on ``/fault/clock_command``
(std_msgs/String):

``jump <dt_s>``   add dt to sim time at once (negative: the clock goes backwards)
``stall <s>``     publish nothing for s wall seconds, then resume from the time it stopped at
``freeze <s>``    keep publishing the same time for s wall seconds, then resume from it
``speed <k>``     change the rate of sim time to k times wall time

Each command, when it takes effect, is echoed as JSON on ``/fault/clock_events``
with the wall time (``time.time()``) and the sim time before and after.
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
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String


class SimClock(Node):
    def __init__(self, *, start_s: float, speed: float, rate_hz: float) -> None:
        super().__init__("fault_sim_clock")
        # /clock is best effort in ROS 2 (rclpy's time source subscribes with depth 1).
        self._pub = self.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT))
        self._events = self.create_publisher(String, "/fault/clock_events", 10)
        self.create_subscription(String, "/fault/clock_command", self._command, 10)
        self._lock = threading.Lock()
        self._sim_s = start_s
        self._speed = speed
        self._period_s = 1.0 / rate_hz
        self._mute_until = 0.0
        self._freeze_until = 0.0
        self._stop = threading.Event()
        self.published = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _emit_event(self, cmd: str, before: float, after: float) -> None:
        self._events.publish(String(data=json.dumps({"cmd": cmd, "wall": time.time(), "sim_before": before, "sim_after": after})))

    def _command(self, msg: String) -> None:
        parts = msg.data.split()
        if len(parts) != 2:
            self.get_logger().error(f"bad command {msg.data!r}")
            return
        verb, value = parts[0], float(parts[1])
        with self._lock:
            before = self._sim_s
            now = time.monotonic()
            if verb == "jump":
                self._sim_s += value
            elif verb == "stall":
                self._mute_until = now + value
            elif verb == "freeze":
                self._freeze_until = now + value
            elif verb == "speed":
                self._speed = value
            else:
                self.get_logger().error(f"unknown command {verb!r}")
                return
            after = self._sim_s
        self._emit_event(msg.data, before, after)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            self._stop.wait(self._period_s)
            now = time.monotonic()
            with self._lock:
                held = now < self._mute_until or now < self._freeze_until
                if not held:
                    self._sim_s += (now - last) * self._speed
                last = now
                publish = now >= self._mute_until
                t = self._sim_s
            if publish:
                sec = int(t // 1)
                msg = Clock()
                msg.clock.sec = sec
                msg.clock.nanosec = int(round((t - sec) * 1e9)) % 1_000_000_000
                self._pub.publish(msg)
                self.published += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--start", type=float, default=1000.0)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = SimClock(start_s=args.start, speed=args.speed, rate_hz=args.rate_hz)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
