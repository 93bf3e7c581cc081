"""The driver and hardware_sim as separate processes over DDS.

Both nodes are started from their installed executables (.venv/lib/<pkg>/<exe>);
the driver's lifecycle is driven through /driver/change_state. Expected step
counts are closed forms: 3 mm at 10 um per step is 300 stage steps; the swim
motor turns 5 full steps.
"""

from __future__ import annotations

import importlib.util
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from needle_core.chunking import is_link_probe_msg
from needle_interfaces.msg import StepPulseTrain
from rosutil import RosGraph, wait_for

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "needle_driver"))
_spec = importlib.util.spec_from_file_location("driver_malformed", _HERE.parent / "needle_driver" / "malformed.py")
assert _spec is not None and _spec.loader is not None
malformed = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(malformed)

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# The CI box is shared by several test processes (load averages of 10 on 2 cores were seen): a
# 0.1 s queue-ahead was overrun there by 50-65 ms stalls of the driver process (the hardware
# reported the deadline misses). The tests run with 0.3 s of lead; the mechanism is the same.
LEAD_S = 0.3


class Rig:
    """The two processes plus what the test node sees of them."""

    def __init__(self, graph: RosGraph, *, driver: dict[str, Any] | None = None, hw: dict[str, Any] | None = None,
                 configure: bool = True, own_publisher: bool = True, hardware: bool = True) -> None:
        self.graph = graph
        node = graph.node
        self.hw = graph.spawn("needle_sim", "hardware_sim", params=hw or {}) if hardware else None
        self.driver = graph.spawn("needle_driver", "driver", params={"lead_s": LEAD_S, **(driver or {})})
        self.events: list[str] = []
        self.pulses: list[StepPulseTrain] = []  # the chunks that command steps
        self.probes: list[StepPulseTrain] = []  # the driver's link probes (needle_driver.link)
        self.diag: dict[str, dict[str, str]] = {}
        self.diag_count = 0
        self.commanded: JointState | None = None
        self.executed: JointState | None = None
        node.create_subscription(String, "/needle/driver_events", lambda m: self.events.append(m.data), 100)
        node.create_subscription(StepPulseTrain, "/needle/step_pulses", self._on_pulses,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        node.create_subscription(JointState, "/needle/motor_states", self._on_commanded, 10)
        node.create_subscription(JointState, "/needle/motor_states_executed", self._on_executed, 10)
        self.traj_pub = node.create_publisher(JointTrajectory, "/needle/joint_trajectory", RELIABLE)
        self.change = graph.wait_for_service(ChangeState, "/driver/change_state", timeout_s=30.0)
        self.get_state = graph.wait_for_service(GetState, "/driver/get_state")
        self.estop = graph.wait_for_service(Trigger, "/needle/estop")
        self.reset = graph.wait_for_service(Trigger, "/needle/reset")
        self.set_params = graph.wait_for_service(SetParameters, "/driver/set_parameters")
        if hardware:
            wait_for(lambda: "hardware_sim" in self.diag, timeout_s=30.0, what="hardware_sim diagnostics")
        if configure:
            assert self.transition(Transition.TRANSITION_CONFIGURE)
            assert self.transition(Transition.TRANSITION_ACTIVATE)
            assert self.state() == "active"
            # hardware_sim and this test both receive the chunks: wait until the driver sees both.
            wait_for(lambda: int(self.diag.get("driver", {}).get("step_pulse_subscribers", "0")) >= 1 + hardware,
                     timeout_s=20.0, what="the driver's step-pulse publisher matched to hardware_sim")
            if own_publisher:
                wait_for(lambda: self.traj_pub.get_subscription_count() > 0, timeout_s=20.0,
                         what="driver subscription")

    def _on_pulses(self, msg: StepPulseTrain) -> None:
        (self.probes if is_link_probe_msg(msg) else self.pulses).append(msg)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diag_count += 1
        for st in msg.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    def _on_commanded(self, msg: JointState) -> None:
        self.commanded = msg

    def _on_executed(self, msg: JointState) -> None:
        self.executed = msg

    def transition(self, tid: int) -> bool:
        return bool(self.graph.call(self.change, ChangeState.Request(transition=Transition(id=tid)), timeout_s=20.0).success)

    def state(self) -> str:
        return str(self.graph.call(self.get_state, GetState.Request()).current_state.label)

    def set_string(self, name: str, value: str) -> Any:
        p = Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))
        return self.graph.call(self.set_params, SetParameters.Request(parameters=[p])).results[0]

    def publish(self, msg: JointTrajectory) -> None:
        self.traj_pub.publish(msg)

    def event(self, fragment: str, *, after: int = 0, timeout_s: float = 10.0) -> str:
        return wait_for(lambda: next((e for e in self.events[after:] if fragment in e), None), timeout_s=timeout_s,
                        what=f"driver event containing {fragment!r}; got {self.events[after:]}")

    def steps(self, which: str) -> list[int] | None:
        msg = self.commanded if which == "commanded" else self.executed
        return None if msg is None else [int(round(x)) for x in msg.position]

    def alive(self) -> bool:
        return self.driver.alive() and (self.hw is None or self.hw.alive())


def _settled(rig: Rig, expected: list[int], timeout_s: float = 15.0) -> None:
    wait_for(lambda: rig.steps("executed") == expected and rig.steps("commanded") == expected, timeout_s=timeout_s,
             what=f"executed == commanded == {expected}; executed {rig.steps('executed')}, "
                  f"commanded {rig.steps('commanded')}")


def _books_agree_after_stop(rig: Rig, executed: list[int], *, after: int = 0) -> str:
    """After a stop, the driver's books equal the hardware's count: no drift. Returns the settled event.

    The abort cuts at now + 20 ms; on a loaded box the message can arrive after that, and
    hardware_sim runs steps past the cut (``after_cut``, ``abort_late``). It reports them
    on /needle/step_abort_done and the driver adds them to its count ("stop settled: ...").
    """
    settled = rig.event("stop settled:", after=after)
    wait_for(lambda: rig.steps("commanded") == executed and rig.diag.get("hardware_sim", {}).get(
        "stage.position_steps") == str(executed[0]), timeout_s=15.0,
        what=f"commanded == executed {executed}; commanded {rig.steps('commanded')}")
    hw = rig.diag["hardware_sim"]
    assert hw["violations.total"] == hw["violations.abort_late"], hw
    return settled


def _stable(rig: Rig, which: str, *, hold_s: float = 0.3, timeout_s: float = 10.0) -> list[int]:
    """Wait until the step counts stop changing for ``hold_s`` (no fixed sleep)."""
    import time

    last: dict[str, Any] = {"v": None, "t": time.monotonic()}

    def check() -> list[int] | None:
        v = rig.steps(which)
        now = time.monotonic()
        if v != last["v"]:
            last["v"], last["t"] = v, now
            return None
        return v if now - last["t"] >= hold_s else None

    return wait_for(check, timeout_s=timeout_s, what=f"{which} steps to settle")


def test_valid_insertion_runs_clean_too_fast_is_refused_lifecycle(ros_graph: RosGraph) -> None:
    rig = Rig(ros_graph, driver={"limit_policy": "reject"})
    rig.publish(malformed.valid(dphi_rad=malformed.swim_angle(5)))
    assert "accepted trajectory 1: 300 stage and 5 swim steps" in rig.event("accepted")
    _settled(rig, [300, 5])
    wait_for(lambda: rig.diag.get("hardware_sim", {}).get("stage.executed") == "300", timeout_s=5.0,
             what="hardware diagnostics after the run")
    hw = rig.diag["hardware_sim"]
    assert hw["violations.total"] == "0", hw
    assert (hw["stage.lost"], hw["swim.executed"], hw["stage.position_steps"]) == ("0", "5", "300")
    assert rig.executed is not None and list(rig.executed.effort) == [0.0, 0.0]
    assert sum(sum(p.directions) for p in rig.pulses if p.motor == "stage") == 300
    # The motion started after hardware_sim answered the driver's link probe (needle_driver.link).
    assert rig.probes and int(rig.diag["driver"]["step_link_probes"]) >= 1, rig.diag["driver"]
    # Too fast (0.075 m/s against 0.02 m/s): refused, nothing sent, node alive.
    n = len(rig.pulses)
    mark = len(rig.events)
    rig.publish(malformed.valid(depth_m=0.02, duration_s=0.5, x0_m=0.003))
    assert "exceeds the limit" in rig.event("rejected", after=mark)
    wait_for(lambda: rig.diag.get("driver", {}).get("trajectories_rejected") == "1", timeout_s=5.0,
             what="driver diagnostics counting the rejection")
    assert len(rig.pulses) == n and rig.alive()
    # Lifecycle: inactive refuses, cleanup unconfigures; the motors stayed where they were.
    assert rig.transition(Transition.TRANSITION_DEACTIVATE) and rig.state() == "inactive"
    mark = len(rig.events)
    rig.publish(malformed.valid(x0_m=0.003))
    assert "not active" in rig.event("rejected", after=mark)
    assert rig.transition(Transition.TRANSITION_CLEANUP) and rig.state() == "unconfigured"
    assert rig.transition(Transition.TRANSITION_CONFIGURE) and rig.transition(Transition.TRANSITION_ACTIVATE)
    rig.diag.pop("driver", None)  # only diagnostics from the new configuration count
    wait_for(lambda: int(rig.diag.get("driver", {}).get("step_pulse_subscribers", "0")) >= 2, timeout_s=20.0,
             what="the new step-pulse publisher matched to hardware_sim")
    mark = len(rig.events)
    rig.publish(malformed.valid(x0_m=0.003, depth_m=-0.001, phi0_rad=malformed.swim_angle(5),
                                dphi_rad=-malformed.swim_angle(5)))
    rig.event("accepted", after=mark)
    _settled(rig, [200, 0])
    assert rig.diag["hardware_sim"]["violations.total"] == "0"



def test_a_motion_from_rest_waits_for_hardware_sim_to_answer_the_link(ros_graph: RosGraph) -> None:
    # Only the driver, and this test reading its chunks without answering: a reader that
    # executes nothing. The subscriber count alone would let the driver stream into it.
    rig = Rig(ros_graph, hardware=False)
    mark = len(rig.events)
    rig.publish(malformed.valid(dphi_rad=malformed.swim_angle(5)))
    refused = rig.event("rejected", after=mark, timeout_s=20.0)
    assert "no answer on /needle/step_link" in refused and "within 3 s" in refused, refused
    assert rig.pulses == [] and len(rig.probes) >= 2 and rig.alive()
    assert all(p.motor == "" and p.trajectory_id == 0 and not p.step_offsets for p in rig.probes)
    # hardware_sim comes up: the next trajectory is accepted once it has answered, and runs clean.
    rig.hw = ros_graph.spawn("needle_sim", "hardware_sim")
    wait_for(lambda: "hardware_sim" in rig.diag, timeout_s=30.0, what="hardware_sim diagnostics")
    mark = len(rig.events)
    rig.publish(malformed.valid(dphi_rad=malformed.swim_angle(5)))
    assert "300 stage and 5 swim steps" in rig.event("accepted", after=mark, timeout_s=20.0)
    _settled(rig, [300, 5])
    wait_for(lambda: rig.diag.get("hardware_sim", {}).get("stage.executed") == "300", timeout_s=5.0,
             what="hardware diagnostics after the run")
    assert rig.diag["hardware_sim"]["violations.total"] == "0", rig.diag["hardware_sim"]


def test_the_wait_for_the_link_keeps_the_motor_states_coming_and_an_estop_ends_it(ros_graph: RosGraph) -> None:
    """The wait for hardware_sim's answer holds the driver's main thread for up to 3 s. Its
    /needle/motor_states go on at their 50 Hz meanwhile (the planner takes a 1 s silence for a
    dead driver: after a hardware_sim restart in the fault suite it aborted a goal so), and an
    e-stop is answered at once and ends the wait, naming itself, instead of it running out."""
    rig = Rig(ros_graph, hardware=False)
    arrivals: list[float] = []
    ros_graph.node.create_subscription(JointState, "/needle/motor_states", lambda _m: arrivals.append(time.monotonic()), 10)
    wait_for(lambda: len(arrivals) >= 5, timeout_s=10.0, what="the driver's motor states")
    mark = len(rig.events)
    rig.publish(malformed.valid(dphi_rad=malformed.swim_angle(5)))
    wait_for(lambda: len(rig.probes) >= 2, timeout_s=10.0, what="the driver's link probes")
    waiting_since = time.monotonic()
    # 40 probes at 25 ms: about a second of waiting for an answer that never comes
    wait_for(lambda: len(rig.probes) >= 40, timeout_s=10.0, what="a second of link probes")
    during = [t for t in arrivals if t >= waiting_since]
    gaps = np.diff([waiting_since, *during, time.monotonic()])
    assert len(during) >= 20 and gaps.max() < 0.25, (len(during), gaps.max())
    t0 = time.monotonic()
    answer = ros_graph.call(rig.estop, Trigger.Request(), timeout_s=5.0)
    answered_s = time.monotonic() - t0
    assert answer.success and answered_s < 1.0, (answer.message, answered_s)
    refused = rig.event("rejected", after=mark, timeout_s=5.0)
    assert "e-stop latched while waiting for hardware_sim's answer on /needle/step_link" in refused, refused
    assert time.monotonic() - t0 < 1.5  # refused when the latch was seen, not after the 3 s
    assert rig.pulses == [] and rig.alive()


def test_a_restarted_hardware_sim_is_asked_again_before_the_next_motion(ros_graph: RosGraph) -> None:
    rig = Rig(ros_graph)
    swim5 = malformed.swim_angle(5)
    rig.publish(malformed.valid(dphi_rad=swim5))
    rig.event("accepted trajectory 1")
    _settled(rig, [300, 5])
    rig.publish(malformed.valid(x0_m=0.003, depth_m=-0.003, phi0_rad=swim5, dphi_rad=-swim5))
    rig.event("accepted trajectory 2")
    _settled(rig, [0, 0])  # home: a new hardware_sim starts there
    asked = len(rig.probes)
    # hardware_sim replaced by a new process: the same number of readers once it is up, but a
    # reader that must match the driver's writer afresh.
    assert rig.hw is not None
    rig.hw.stop()
    rig.diag.pop("hardware_sim", None)
    rig.hw = ros_graph.spawn("needle_sim", "hardware_sim")
    wait_for(lambda: "hardware_sim" in rig.diag, timeout_s=30.0, what="the new hardware_sim's diagnostics")
    wait_for(lambda: int(rig.diag.get("driver", {}).get("step_pulse_subscribers", "0")) >= 2, timeout_s=20.0,
             what="the driver's step-pulse publisher matched to the new hardware_sim")
    mark = len(rig.events)
    rig.publish(malformed.valid(dphi_rad=swim5))
    assert "300 stage and 5 swim steps" in rig.event("accepted", after=mark, timeout_s=20.0)
    assert len(rig.probes) > asked  # the driver asked the new reader before it streamed
    _settled(rig, [300, 5])
    wait_for(lambda: rig.diag.get("hardware_sim", {}).get("stage.executed") == "300", timeout_s=5.0,
             what="the new hardware_sim's diagnostics after the run")
    assert rig.diag["hardware_sim"]["violations.total"] == "0", rig.diag["hardware_sim"]

def test_time_scale_policy_slows_and_reports(ros_graph: RosGraph) -> None:
    rig = Rig(ros_graph, driver={"limit_policy": "time_scale"})
    # 20 mm in 0.5 s: min-jerk peaks at 1.875 * 0.02 / 0.5 = 0.075 m/s against 0.02 m/s (factor 3.75),
    # at a knot; the acceleration needs only sqrt(5.7735 * 0.02 / 0.25 / 0.05) = 3.04.
    rig.publish(malformed.valid(depth_m=0.02, duration_s=0.5))
    ev = rig.event("accepted")
    assert "time-scaled by 3.75" in ev, ev
    wait_for(lambda: rig.diag.get("driver", {}).get("time_scale", "1").startswith("3.75"), timeout_s=5.0,
             what="time_scale in the driver diagnostics")
    _settled(rig, [2000, 0])
    assert rig.diag["hardware_sim"]["violations.total"] == "0"


def test_estop_stops_pulses_latches_and_reset_clears(ros_graph: RosGraph) -> None:
    rig = Rig(ros_graph)
    rig.publish(malformed.valid(depth_m=0.02, duration_s=4.0))  # 2000 steps over 4 s
    rig.event("accepted")
    wait_for(lambda: (rig.steps("executed") or [0])[0] > 100, timeout_s=10.0, what="the stage moving")
    resp = ros_graph.call(rig.estop, Trigger.Request())
    answered_s = ros_graph.node.get_clock().now().nanoseconds * 1e-9
    assert resp.success and "latched" in resp.message
    stopped = _stable(rig, "executed")
    assert 100 < stopped[0] < 2000
    _books_agree_after_stop(rig, stopped)
    # No chunk was built after the e-stop was answered (header.stamp is when the driver built it).
    late = [p for p in rig.pulses if p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec > answered_s]
    assert late == []
    stopped = rig.steps("commanded") or stopped  # where the driver's books say the stage is
    mark = len(rig.events)
    rig.publish(malformed.valid(x0_m=stopped[0] * 1e-5, depth_m=0.001))
    assert "e-stop latched" in rig.event("rejected", after=mark)
    assert ros_graph.call(rig.reset, Trigger.Request()).message == "e-stop latch cleared"
    mark = len(rig.events)
    rig.publish(malformed.valid(x0_m=stopped[0] * 1e-5, depth_m=0.001))
    rig.event("accepted", after=mark)
    wait_for(lambda: rig.steps("commanded") == [stopped[0] + 100, 0]
             and rig.steps("executed") == [stopped[0] + 100, 0], timeout_s=15.0,
             what="the second trajectory run from the e-stop position")


def test_an_estop_that_reaches_a_frozen_hardware_late_joins_the_count(ros_graph: RosGraph) -> None:
    # hardware_sim is frozen (SIGSTOP) across the e-stop's cut, so the abort reaches it after the
    # steps it cuts were due: the hardware runs them on waking, says so, and the driver counts them.
    import signal

    rig = Rig(ros_graph)
    rig.publish(malformed.valid(depth_m=0.02, duration_s=4.0))  # 2000 steps over 4 s
    rig.event("accepted")
    wait_for(lambda: (rig.steps("executed") or [0])[0] > 100, timeout_s=10.0, what="the stage moving")
    clock = ros_graph.node.get_clock()
    mark = len(rig.events)
    rig.hw.signal(signal.SIGSTOP)
    try:
        assert ros_graph.call(rig.estop, Trigger.Request()).success
        cut_passed = clock.now().nanoseconds * 1e-9 + 0.1  # 5 x ABORT_MARGIN_S past the answer
        wait_for(lambda: clock.now().nanoseconds * 1e-9 > cut_passed, timeout_s=5.0, what="the cut to pass")
    finally:
        rig.hw.signal(signal.SIGCONT)
    stopped = _stable(rig, "executed")
    settled = _books_agree_after_stop(rig, stopped, after=mark)
    late = int(rig.diag["hardware_sim"]["stage.after_cut"])
    print(f"settled: {settled} (after_cut {late})")
    assert ("past the cut" in settled) == (late > 0), (settled, late)
    assert ros_graph.call(rig.reset, Trigger.Request()).success
    mark = len(rig.events)
    rig.publish(malformed.valid(x0_m=stopped[0] * 1e-5, depth_m=0.001))
    rig.event("accepted", after=mark)
    wait_for(lambda: rig.steps("commanded") == rig.steps("executed") == [stopped[0] + 100, 0], timeout_s=15.0,
             what=f"the next trajectory run from where the motors stopped ({stopped[0]} + 100 steps)")
    hw = rig.diag["hardware_sim"]
    assert hw["violations.position_mismatch"] == "0", hw


def test_watchdog_holds_when_the_trajectory_publisher_disappears(ros_graph: RosGraph) -> None:
    rig = Rig(ros_graph)
    rig.publish(malformed.valid(depth_m=0.02, duration_s=4.0))
    rig.event("accepted")
    wait_for(lambda: (rig.steps("executed") or [0])[0] > 100, timeout_s=10.0, what="the stage moving")
    ros_graph.node.destroy_publisher(rig.traj_pub)
    assert "watchdog" in rig.event("watchdog")
    held = _stable(rig, "executed")
    assert 100 < held[0] < 2000
    _books_agree_after_stop(rig, held)
    wait_for(lambda: rig.diag.get("driver", {}).get("watchdog_trips") == "1", timeout_s=5.0,
             what=f"the watchdog trip in the diagnostics: {rig.diag.get('driver')} {rig.diag_count}")


_LEASE_PEER = """
import signal
import sys
sys.path.insert(0, {tests!r})
import rclpy
from rclpy.duration import Duration
from rclpy.qos import LivelinessPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory
from malformed import valid

rclpy.init()
node = rclpy.create_node("lease_peer")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, liveliness=LivelinessPolicy.AUTOMATIC,
                 liveliness_lease_duration=Duration(seconds={lease}))
pub = node.create_publisher(JointTrajectory, "/needle/joint_trajectory", qos)
msg = valid(depth_m=0.02, duration_s=4.0)
state = {{"sent": False}}

def tick():
    if not state["sent"] and pub.get_subscription_count() > 0:
        pub.publish(msg)
        state["sent"] = True

node.create_timer(0.05, tick)
rclpy.spin(node)
"""


def test_watchdog_with_liveliness_catches_a_killed_publisher(ros_graph: RosGraph, tmp_path: Path) -> None:
    # kill -9 leaves the publisher in the graph (count 1) until the participant's lease runs out; a
    # liveliness lease offered by the publisher and requested by the driver catches it. The leases are
    # 0.1 s / 0.25 s here, not the 20 ms / 30 ms of bench/bench_driver.py: on this shared CI box (load
    # ~11 on 2 cores) a 20 ms lease was seen to expire while the publisher was alive.
    import signal

    # The test's own publisher offers no lease: incompatible with the driver's request, so unused.
    rig = Rig(ros_graph, driver={"source_lease_s": 0.25}, own_publisher=False)
    script = tmp_path / "lease_peer.py"
    script.write_text(_LEASE_PEER.format(tests=str(_HERE.parent / "needle_driver"), lease=0.1))
    peer = ros_graph.spawn_python(script, name="lease_peer")
    rig.event("accepted", timeout_s=20.0)
    wait_for(lambda: (rig.steps("executed") or [0])[0] > 100, timeout_s=10.0, what="the stage moving")
    peer.signal(signal.SIGKILL)
    assert "liveliness lease expired" in rig.event("watchdog")
    held = _stable(rig, "executed")
    assert 100 < held[0] < 2000
    _books_agree_after_stop(rig, held)


def test_with_sim_time_driver_and_hardware_follow_the_clock(ros_graph: RosGraph) -> None:
    from rclpy.qos import qos_profile_system_default
    from rosgraph_msgs.msg import Clock

    from builtin_interfaces.msg import Time as TimeMsg

    clock = ros_graph.node.create_publisher(Clock, "/clock", qos_profile_system_default)
    sim = {"ns": 1000 * 10**9}

    def tick() -> None:
        # A simulator's clock starting at t = 1000 s, 5 ms of simulated time per 5 ms timer period.
        sim["ns"] += 5_000_000
        clock.publish(Clock(clock=TimeMsg(sec=sim["ns"] // 10**9, nanosec=sim["ns"] % 10**9)))

    ros_graph.node.create_timer(0.005, tick)
    rig = Rig(ros_graph, driver={"use_sim_time": True}, hw={"use_sim_time": True})
    rig.publish(malformed.valid(dphi_rad=malformed.swim_angle(5)))
    ev = rig.event("accepted")
    t0 = float(ev.split("from t = ")[1].split(" s")[0])
    assert 1000.0 < t0 < sim["ns"] * 1e-9 + 1.0  # the driver planned on /clock, not on the wall clock
    _settled(rig, [300, 5])
    assert rig.commanded is not None and 1000 <= rig.commanded.header.stamp.sec < 2000
    assert rig.executed is not None and 1000 <= rig.executed.header.stamp.sec < 2000
    starts = [p.start_time.sec + 1e-9 * p.start_time.nanosec for p in rig.pulses]
    assert starts and all(1000.0 < t < 2000.0 for t in starts)
    wait_for(lambda: rig.diag.get("hardware_sim", {}).get("stage.executed") == "300", timeout_s=10.0,
             what="hardware diagnostics after the run")
    assert rig.diag["hardware_sim"]["violations.total"] == "0"


def _corrections(names: Any, q: Any, qd: Any, *, at_s: float, n: int) -> list[JointTrajectory]:
    """``n`` corrections splicing at ``at_s`` from the state (q, qd), the k-th ending at rest at
    3 mm + (k + 1) * 0.1 mm 2 s later: each valid alone, the newest ends 10 * n steps past 3 mm."""
    out = []
    for k in range(n):
        end = np.array(q, dtype=float)
        end[0] = 0.003 + 0.0001 * (k + 1)
        msg = malformed.to_msg(names, np.array([0.0, 2.0]), np.vstack((q, end)), np.vstack((qd, np.zeros_like(end))))
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(at_s), int(round((at_s - int(at_s)) * 1e9))
        out.append(msg)
    return out


def test_a_burst_of_splices_runs_the_newest_and_answers_or_counts_every_one(ros_graph: RosGraph) -> None:
    # A closed loop that the driver falls behind: eight corrections, all splicing at the same
    # instant, published at once. Each alone is valid; they end 0.1 mm apart. Whether the
    # driver reads them one by one or finds several queued (needle_driver.supersede), the
    # motors end where the newest one ends, and every one is answered or counted as replaced.
    import re

    from needle_core.trajectory import HermiteTrajectory

    rig = Rig(ros_graph)
    names, t, pos, vel = malformed.insertion(depth_m=0.003, duration_s=3.0, n=11)
    rig.publish(malformed.to_msg(names, t, pos, vel))
    first = rig.event("accepted trajectory 1")
    t0 = float(re.search(r"from t = ([0-9.]+) s", first).group(1))
    at = t0 + 1.2
    s = HermiteTrajectory(t, pos, vel).sample(np.array([at - t0]))
    assert s.qd[0][0] > 0.0  # moving at the splice
    mark = len(rig.events)
    n = 8
    for msg in _corrections(names, s.q[0], s.qd[0], at_s=at, n=n):
        rig.publish(msg)
    _settled(rig, [300 + 10 * n, 0])

    def accounted() -> int:
        spliced = [e for e in rig.events[mark:] if e.startswith("accepted trajectory") and "spliced" in e]
        return len(spliced) + sum(int(x) for e in spliced for x in re.findall(r"\((\d+) older correction", e))

    wait_for(lambda: accounted() == n, timeout_s=5.0, what=f"{n} splices answered or counted; got {rig.events[mark:]}")
    assert not [e for e in rig.events[mark:] if e.startswith("rejected")]
    assert rig.diag["hardware_sim"]["violations.total"] == "0"


def test_a_driver_frozen_while_the_plan_and_its_corrections_queue_runs_the_plan_then_the_newest(
        ros_graph: RosGraph) -> None:
    # A driver that gets no CPU for a while (a loaded machine, a lower priority than the loop)
    # finds the plan and every correction after it queued. The plan from rest must not be
    # dropped for them: with a queue of 10, 30 corrections pushed it out, and the driver refused
    # each correction as "the trajectory must start at rest" while the planner waited for a
    # motion that never began.
    import re

    from needle_core.trajectory import HermiteTrajectory

    rig = Rig(ros_graph)
    deep = ros_graph.node.create_publisher(JointTrajectory, "/needle/joint_trajectory",
                                           QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
    wait_for(lambda: deep.get_subscription_count() > 0, timeout_s=20.0, what="the driver matched to this publisher")
    names, t, pos, vel = malformed.insertion(depth_m=0.003, duration_s=3.0, n=11)
    t0 = time.time() + 1.5  # the plan starts at its stamp, after the thaw
    plan = malformed.to_msg(names, t, pos, vel)
    plan.header.stamp.sec, plan.header.stamp.nanosec = int(t0), int(round((t0 - int(t0)) * 1e9))
    at = t0 + 1.2
    s = HermiteTrajectory(t, pos, vel).sample(np.array([at - t0]))
    n = 30
    corrections = _corrections(names, s.q[0], s.qd[0], at_s=at, n=n)
    mark = len(rig.events)
    rig.driver.signal(signal.SIGSTOP)
    try:
        deep.publish(plan)
        for msg in corrections:
            deep.publish(msg)
    finally:
        rig.driver.signal(signal.SIGCONT)
    first = rig.event("accepted trajectory 1", after=mark)
    assert abs(float(re.search(r"from t = ([0-9.]+) s", first).group(1)) - t0) < 0.05, first
    _settled(rig, [300 + 10 * n, 0], timeout_s=20.0)
    assert not [e for e in rig.events[mark:] if e.startswith("rejected")], rig.events[mark:]
    assert rig.diag["hardware_sim"]["violations.total"] == "0"


def test_malformed_trajectories_rejected_node_alive_and_backend_failures(ros_graph: RosGraph) -> None:
    rig = Rig(ros_graph, configure=False)
    # Hardware backends fail at configure, with the reason, and the node stays up.
    for backend, fragment in (("daqmx", "backend 'daqmx'"), ("gpiod", "backend 'gpiod'")):
        assert rig.set_string("backend", backend).successful
        mark = len(rig.events)
        assert not rig.transition(Transition.TRANSITION_CONFIGURE)
        assert fragment in rig.event("configure failed", after=mark)
        assert rig.state() == "unconfigured" and rig.driver.alive()
    bad = rig.set_string("backend", "serial")
    assert not bad.successful and "expected one of sim, daqmx, gpiod" in bad.reason
    assert rig.set_string("backend", "sim").successful
    assert rig.transition(Transition.TRANSITION_CONFIGURE) and rig.transition(Transition.TRANSITION_ACTIVATE)
    rig.diag.pop("driver", None)
    wait_for(lambda: int(rig.diag.get("driver", {}).get("step_pulse_subscribers", "0")) >= 2, timeout_s=20.0,
             what="the driver's step-pulse publisher matched to hardware_sim")
    frozen = rig.set_string("limit_policy", "time_scale")
    assert not frozen.successful and "frozen" in frozen.reason
    wait_for(lambda: rig.traj_pub.get_subscription_count() > 0, timeout_s=20.0, what="driver subscription")
    for i, case in enumerate(malformed.CASES):
        mark = len(rig.events)
        rig.publish(case.build())
        got = rig.event("rejected", after=mark)
        assert case.matches(got), f"{case.name}: {got}"
        assert rig.driver.alive(), case.name
    # Bytes that are no JointTrajectory (a DDS writer that is not rclpy could send them): the
    # driver reads its subscription raw, so they reach it; each is refused with the reason.
    whole = serialize_message(malformed.valid())
    raw_cases = [whole[:len(whole) // 2], b"\x00\x01\x00\x00" + bytes(range(7, 47))]
    for raw in raw_cases:
        mark = len(rig.events)
        rig.traj_pub.publish(raw)
        got = rig.event("rejected", after=mark)
        assert got.startswith("rejected: malformed JointTrajectory ("), got
        assert rig.driver.alive()
    wait_for(lambda: rig.diag.get("driver", {}).get("trajectories_rejected") == str(len(malformed.CASES) + len(raw_cases)),
             timeout_s=5.0, what="every rejection counted")
    assert rig.pulses == []
    rig.publish(malformed.valid())
    rig.event("accepted")
    _settled(rig, [300, 0])


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_while_streaming_exits_cleanly(ros_graph: RosGraph, sig: signal.Signals) -> None:
    """The driver stopped by SIGINT or SIGTERM in the middle of a motion exits 0 without a
    traceback (its Ctrl-C comes through rclpy's handler only: needle_core.stop_signal)."""
    rig = Rig(ros_graph)
    rig.publish(malformed.valid(depth_m=0.003, duration_s=2.0))
    rig.event("accepted trajectory 1")
    n = len(rig.pulses)
    wait_for(lambda: len(rig.pulses) > n + 3, timeout_s=10.0, what="the driver streaming")
    rig.driver.signal(sig)
    assert rig.driver.proc is not None
    code = rig.driver.proc.wait(timeout=15.0)
    out = rig.driver.output()
    assert code == 0 and "Traceback" not in out, f"{sig.name}: exit {code}: {out[-1500:]}"
