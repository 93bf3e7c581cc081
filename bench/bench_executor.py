"""Executor benchmark: CPU of one 500 Hz subscriber, rclpy's Python executor vs its C++ one
and vs the nodes' NodeSpinner.

The rig's 500 Hz topics (hardware_sim's ticks, tissue_sim, the planner's inputs) cost
most of the CPU the graph uses. ``rclpy.experimental.EventsExecutor`` was tried on them
and withdrawn (the README says why); this measures what it would save, in one run:

baseline
    A subscriber process on rclpy's ``SingleThreadedExecutor`` receiving a 500 Hz
    ``sensor_msgs/JointState`` (the hardware_sim tick's message) from a publisher process,
    for ``WINDOW_S``: its CPU time / wall time (share of one core) and messages per second.
events
    The same subscriber on the ``EventsExecutor``, spun as the nodes spin it (bounded
    ``spin_once(timeout_sec=0.5)`` waits).

spinner
    The same subscriber on ``needle_ros.spinner.NodeSpinner`` (one rcl wait
    set, each message taken straight into its callback), spun the same way: what the
    planner's inputs node, the driver's node and hardware_sim run on.
timer
    A node with a 500 Hz timer that publishes that message (hardware_sim's tick), on
    ``SingleThreadedExecutor`` (baseline: its timer path also reads the callback's
    signature on every call) and on the ``NodeSpinner``.

``events_cpu_over_baseline``, ``spinner_cpu_over_baseline`` and
``timer_spinner_cpu_over_baseline`` are the ratios of the CPU shares (below 1: cheaper).

    .venv/bin/python bench/bench_executor.py
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for p in (ROOT / "tests", ROOT / "src"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

RATE_HZ = 500.0
WINDOW_S = 5.0

_PUB = """
import sys
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("bench_executor_pub")
pub = node.create_publisher(JointState, "/bench/joint_states", 10)
msg = JointState(name=["insertion", "theta2", "theta3"], position=[0.0] * 3, velocity=[0.0] * 3)
node.create_timer(1.0 / float(sys.argv[1]), lambda: pub.publish(msg))
ex = SingleThreadedExecutor()
ex.add_node(node)
try:
    ex.spin()
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""

_SUB = """
import json, resource, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
sys.path.insert(0, sys.argv[3])
from needle_ros.spinner import NodeSpinner
rclpy.init()
quiet = [Parameter("start_type_description_service", Parameter.Type.BOOL, False)]
node = rclpy.create_node("bench_executor_sub", start_parameter_services=False, parameter_overrides=quiet)
got = {"n": 0, "t0": None}
def on_msg(_msg):
    got["n"] += 1
if sys.argv[1].startswith("timer_"):  # the tick: a timer that publishes, no subscription
    pub = node.create_publisher(JointState, "/bench/ticks", 10)
    tick_msg = JointState(name=["insertion", "theta2", "theta3"], position=[0.0] * 3, velocity=[0.0] * 3)
    def tick():
        pub.publish(tick_msg)
        on_msg(None)
    node.create_timer(1.0 / float(sys.argv[4]), tick)
else:
    node.create_subscription(JointState, "/bench/joint_states", on_msg, 10)
if sys.argv[1] in ("spinner", "timer_spinner"):
    ex = NodeSpinner(node)
else:
    ex = EventsExecutor() if sys.argv[1] == "events" else SingleThreadedExecutor()
    ex.add_node(node)
deadline = time.monotonic() + 30.0
while got["n"] == 0 and time.monotonic() < deadline:  # until the publisher is matched
    ex.spin_once(timeout_sec=0.1)
n0, t0, r0 = got["n"], time.monotonic(), resource.getrusage(resource.RUSAGE_SELF)
end = t0 + float(sys.argv[2])
while time.monotonic() < end:
    ex.spin_once(timeout_sec=min(0.5, max(0.0, end - time.monotonic())))
r1, wall = resource.getrusage(resource.RUSAGE_SELF), time.monotonic() - t0
cpu = (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime) / wall
print(json.dumps({"cpu_share": cpu, "msgs_per_s": (got["n"] - n0) / wall}), flush=True)
"""


def _subscriber(mode: str, env: dict[str, str]) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", _SUB, mode, str(WINDOW_S), str(ROOT / "src"), str(RATE_HZ)], env=env,
                         capture_output=True,
                         text=True, timeout=WINDOW_S + 60.0, check=True)
    return {k: float(v) for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items()}


def run() -> dict[str, Any]:
    from rosutil import allocate_domain_id, ros_env

    env = ros_env(allocate_domain_id())
    pub = subprocess.Popen([sys.executable, "-c", _PUB, str(RATE_HZ)], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        base = _subscriber("single_threaded", env)
        events = _subscriber("events", env)
        spinner = _subscriber("spinner", env)
        timer_base = _subscriber("timer_single_threaded", env)
        timer_spinner = _subscriber("timer_spinner", env)
    finally:
        pub.terminate()
        pub.wait(timeout=10.0)
    return {
        "rate_hz": RATE_HZ,
        "baseline_single_threaded_cpu_share": base["cpu_share"],
        "baseline_msgs_per_s": base["msgs_per_s"],
        "events_cpu_share": events["cpu_share"],
        "events_msgs_per_s": events["msgs_per_s"],
        "events_cpu_over_baseline": events["cpu_share"] / base["cpu_share"],
        "spinner_cpu_share": spinner["cpu_share"],
        "spinner_msgs_per_s": spinner["msgs_per_s"],
        "spinner_cpu_over_baseline": spinner["cpu_share"] / base["cpu_share"],
        "timer_baseline_cpu_share": timer_base["cpu_share"],
        "timer_baseline_ticks_per_s": timer_base["msgs_per_s"],
        "timer_spinner_cpu_share": timer_spinner["cpu_share"],
        "timer_spinner_ticks_per_s": timer_spinner["msgs_per_s"],
        "timer_spinner_cpu_over_baseline": timer_spinner["cpu_share"] / timer_base["cpu_share"],
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
