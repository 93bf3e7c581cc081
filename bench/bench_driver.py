"""E-stop latency of the driver: from the /needle/estop call to the last step pulse emitted.

The driver and hardware_sim run as their own processes on a private ROS domain.
Each round: a 20 mm, 4 s insertion starts; once the stage moves, ``/needle/estop``
is called. The last pulse emitted is the last step time in the chunks the
driver published (``/needle/step_pulses``) that the abort (``/needle/step_abort``,
its stamp is the cut) leaves standing; the latency is that time minus the
moment of the call (same host clock). The baseline, measured in the same
process, is the round trip of a Trigger call to the same node (``/needle/reset``);
figures are reported as ratios against it.

A second figure: the watchdog after ``kill -9`` of the trajectory's publisher.
A peer process publishes the insertion and is killed mid-way; the latency is the
last pulse left standing minus the moment of the kill. The peer offers the
launcher's DDS liveliness lease (50 ms) and the driver requests the launcher's
``source_lease_s`` (150 ms). Two cases, three kills each: ``kill9_lifeline`` with
the peer holding a lifeline (``needle_core.lifeline``, as the planner does: a
death on this host is seen at once), ``kill9_lease`` without (a publisher on
another host: only the lease sees it).

Run: ``.venv/bin/python bench/bench_driver.py`` (prints the figures as JSON).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "needle_driver"))

__all__ = ["run"]

LEASE_S = 0.05  # offered by the trajectory publisher (the launcher's liveliness_lease_s)
REQUESTED_LEASE_S = 0.15  # requested by the driver (the launcher's source_lease_s)
PEER = """
import os
import sys
import time
sys.path.insert(0, {tests!r})
import rclpy
from needle_core.lifeline import Lifeline, lifeline_name
from rclpy.duration import Duration
from rclpy.qos import LivelinessPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from malformed import valid

rclpy.init()
node = rclpy.create_node("bench_peer")
line = Lifeline(lifeline_name(os.getpid(), domain_id=node.context.get_domain_id())) \
    if sys.argv[2] == "lifeline" else None
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, liveliness=LivelinessPolicy.AUTOMATIC,
                 liveliness_lease_duration=Duration(seconds={lease}))
pub = node.create_publisher(JointTrajectory, "/needle/joint_trajectory", qos)
msg = valid(depth_m=0.02, duration_s=4.0, x0_m=float(sys.argv[1]))
state = {{"sent_at": None, "answered": False}}
# DDS matches the two sides one at a time: a reader that has not yet matched this writer drops
# what it sends. Sent again if the driver has not answered within a second.
node.create_subscription(String, "/needle/driver_events",
                         lambda m: state.__setitem__("answered", state["answered"] or m.data.startswith("accepted")), 10)

def tick():
    now = time.monotonic()
    if state["answered"] or pub.get_subscription_count() == 0:
        return
    if state["sent_at"] is None or now - state["sent_at"] > 1.0:
        pub.publish(msg)
        state["sent_at"] = now

node.create_timer(0.05, tick)
rclpy.spin(node)
"""


def _t(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def run(rounds: int = 5) -> dict[str, float]:
    """Measure e-stop latency over ``rounds`` insertions; returns the figures (s and ratios)."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory

    from malformed import valid
    from needle_interfaces.msg import StepPulseTrain
    from rosutil import RosGraph, wait_for

    with tempfile.TemporaryDirectory() as tmp, RosGraph(tmp_dir=Path(tmp)) as g:
        node = g.node
        pulses: list[StepPulseTrain] = []
        aborts: list[Header] = []
        executed: dict[str, Any] = {"msg": None}
        events: list[str] = []
        from std_msgs.msg import String

        node.create_subscription(String, "/needle/driver_events", lambda m: events.append(m.data), 100)
        rel = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(StepPulseTrain, "/needle/step_pulses", pulses.append, rel)
        node.create_subscription(Header, "/needle/step_abort", aborts.append, rel)
        node.create_subscription(JointState, "/needle/motor_states_executed",
                                 lambda m: executed.__setitem__("msg", m), 10)
        from diagnostic_msgs.msg import DiagnosticArray

        diag: dict[str, str] = {}

        def on_diag(m: Any) -> None:
            for st in m.status:
                if st.name == "driver":
                    diag.clear()
                    diag.update({kv.key: kv.value for kv in st.values})

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 20)
        commanded: dict[str, Any] = {"msg": None}
        node.create_subscription(JointState, "/needle/motor_states", lambda m: commanded.__setitem__("msg", m), 10)
        g.spawn("needle_sim", "hardware_sim")
        g.spawn("needle_driver", "driver")
        change = g.wait_for_service(ChangeState, "/driver/change_state", timeout_s=30.0)
        for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            assert g.call(change, ChangeState.Request(transition=Transition(id=tid))).success
        estop = g.wait_for_service(Trigger, "/needle/estop")
        reset = g.wait_for_service(Trigger, "/needle/reset")
        pub = node.create_publisher(JointTrajectory, "/needle/joint_trajectory",
                                    QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=20.0, what="driver subscription")

        def stage_steps() -> int:
            m = executed["msg"]
            return -1 if m is None else int(round(m.position[0]))

        def commanded_steps() -> int:
            # A new trajectory starts where the driver's books say (an abort that reached the
            # hardware late leaves it a step or two further, reported as after_cut).
            m = commanded["msg"]
            return 0 if m is None else int(round(m.position[0]))

        wait_for(lambda: stage_steps() >= 0, timeout_s=20.0, what="hardware_sim output")
        latencies, rtts, cuts = [], [], []
        for _ in range(rounds):
            t0 = time.time()
            rtts.append(_timed_call(g, reset))
            start = stage_steps()
            pub.publish(valid(depth_m=0.02, duration_s=4.0, x0_m=commanded_steps() * 1e-5))
            try:
                wait_for(lambda: stage_steps() > start + 100, timeout_s=10.0, what="the stage moving")
            except TimeoutError as exc:
                raise TimeoutError(f"{exc}; driver events: {events[-4:]}") from None
            n_abort = len(aborts)
            t_call = time.time()
            resp = g.call(estop, Trigger.Request())
            assert resp.success, resp.message
            wait_for(lambda: len(aborts) > n_abort, timeout_s=5.0, what="the abort on /needle/step_abort")
            cut = _t(aborts[-1].stamp)
            # Chunks in flight when the abort went out still arrive; wait for the stream to go quiet.
            _quiet(pulses, wait_for)
            steps = [_t(p.start_time) + off for p in pulses if _t(p.header.stamp) >= t0 - 1.0
                     for off in p.step_offsets]
            emitted = [s for s in steps if s < cut]
            latencies.append(max(emitted) - t_call if emitted else math.nan)
            cuts.append(cut - t_call)
            wait_for(lambda: _settled(executed), timeout_s=5.0, what="the stage at rest")
        node.destroy_publisher(pub)
        # Reconfigure with the liveliness watchdog (parameters are frozen while configured).
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        for tid in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP):
            assert g.call(change, ChangeState.Request(transition=Transition(id=tid))).success
        setp = g.wait_for_service(SetParameters, "/driver/set_parameters")
        lease = Parameter(name="source_lease_s", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=REQUESTED_LEASE_S))
        assert g.call(setp, SetParameters.Request(parameters=[lease])).results[0].successful
        for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            assert g.call(change, ChangeState.Request(transition=Transition(id=tid))).success
        diag.clear()
        # The new step-pulse publisher must reach hardware_sim (and this process) before streaming.
        wait_for(lambda: int(diag.get("step_pulse_subscribers", "0")) >= 2, timeout_s=20.0,
                 what="the reconfigured driver's pulses matched")
        script = Path(tmp) / "bench_peer.py"
        script.write_text(PEER.format(tests=str(ROOT / "tests" / "needle_driver"), lease=LEASE_S))
        kills: dict[str, list[float]] = {"lifeline": [], "lease": []}
        spurious = 0
        for mode, got in kills.items():
            attempts = 0
            while len(got) < 3 and attempts < 8:
                attempts += 1
                _timed_call(g, reset)
                start = stage_steps()
                n_events = len(events)
                peer = g.spawn_python(script, f"{commanded_steps() * 1e-5:.9f}", mode, name=f"bench_peer_{mode}")

                def moving_or_tripped() -> str:
                    if any("watchdog" in e for e in events[n_events:]):
                        return "tripped"
                    return "moving" if stage_steps() > start + 100 else ""

                try:
                    state = wait_for(moving_or_tripped, timeout_s=20.0, what="the stage moving (peer)")
                except TimeoutError as exc:
                    raise TimeoutError(f"{exc}; driver events: {events[n_events:][-4:]}") from None
                if state == "tripped":
                    # The lease expired while the peer was alive (a loaded host): count it, retry.
                    spurious += 1
                    peer.stop()
                    wait_for(lambda: _settled(executed), timeout_s=5.0, what="the stage at rest")
                    continue
                n_abort = len(aborts)
                t_kill = time.time()
                peer.signal(9)
                wait_for(lambda: len(aborts) > n_abort, timeout_s=5.0, what="the watchdog's abort")
                cut = _t(aborts[-1].stamp)
                _quiet(pulses, wait_for)
                steps = [_t(p.start_time) + off for p in pulses for off in p.step_offsets]
                emitted = [x for x in steps if x < cut]
                got.append(max(emitted) - t_kill)
                peer.stop()
                wait_for(lambda: _settled(executed), timeout_s=5.0, what="the stage at rest")
        base = statistics.median(rtts)
        lat = [x for x in latencies if math.isfinite(x)]
        return {
            "rounds": float(rounds),
            "baseline_trigger_rtt_s": base,
            "estop_to_last_pulse_median_s": statistics.median(lat),
            "estop_to_last_pulse_max_s": max(lat),
            "estop_to_abort_cut_median_s": statistics.median(cuts),
            "ratio_median_latency_to_rtt": statistics.median(lat) / base,
            "ratio_max_latency_to_rtt": max(lat) / base,
            "kill9_lifeline_to_last_pulse_median_s": statistics.median(kills["lifeline"]),
            "kill9_lifeline_to_last_pulse_max_s": max(kills["lifeline"]),
            "ratio_kill9_lifeline_median_to_rtt": statistics.median(kills["lifeline"]) / base,
            "kill9_lease_to_last_pulse_median_s": statistics.median(kills["lease"]),
            "kill9_lease_to_last_pulse_max_s": max(kills["lease"]),
            "ratio_kill9_lease_median_to_rtt": statistics.median(kills["lease"]) / base,
            "kill9_rounds": float(len(kills["lifeline"]) + len(kills["lease"])),
            "spurious_lease_trips": float(spurious),
        }


def _timed_call(g: Any, client: Any) -> float:
    from std_srvs.srv import Trigger

    t = time.perf_counter()
    g.call(client, Trigger.Request())
    return time.perf_counter() - t


def _quiet(pulses: list, wait_for: Any, hold_s: float = 0.3) -> int:
    state = {"n": len(pulses), "t": time.monotonic()}

    def check() -> bool:
        if len(pulses) != state["n"]:
            state["n"], state["t"] = len(pulses), time.monotonic()
        return time.monotonic() - state["t"] >= hold_s

    wait_for(check, timeout_s=5.0, what="the pulse stream to go quiet")
    return state["n"]


def _settled(executed: dict[str, Any]) -> bool:
    m = executed["msg"]
    return m is not None and abs(m.velocity[0]) == 0.0


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
