"""hardware_sim as its own process: stalls under load, every violation reported, /clock followed.

The test plays the driver: it publishes StepPulseTrain chunks by hand. Numbers:
Table 6.1's 0.53 N read as the thrust (thesis_literal) against Ch 5.3's 0.94 N
post-puncture cutting force stalls the stage; the torque model's
2 pi 0.3 0.53 / 0.002 = 499.5 N does not.
"""

from __future__ import annotations

import math
import signal
import time

import pytest

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from needle_interfaces.msg import StageLoad, StepPulseTrain
from rosutil import RosGraph, wait_for

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def stamp(t_s: float) -> Time:
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def chunk(*, motor="stage", tid=1, seq=0, start_s, offsets, dirs=None, before=0, pw=2e-5) -> StepPulseTrain:
    d = dirs if dirs is not None else [1] * len(offsets)
    m = StepPulseTrain(motor=motor, trajectory_id=tid, sequence=seq, last=False, start_time=stamp(start_s),
                       step_offsets=[float(x) for x in offsets], directions=d, position_before=before,
                       position_after=before + sum(d), pulse_width=pw, min_pulse_width=2e-5,
                       min_step_spacing=2e-5, dir_setup=2e-5, dir_hold=2e-5)
    if motor == "swim":
        m.min_pulse_width, m.min_step_spacing, m.dir_setup, m.dir_hold = 5e-7, 5e-7, 1e-6, 4e-6
    return m


class Hw:
    def __init__(self, graph: RosGraph, params: dict) -> None:
        self.graph = graph
        self.proc = graph.spawn("needle_sim", "hardware_sim", params=params)
        node = graph.node
        self.diag: dict[str, str] = {}
        self.executed: JointState | None = None
        self.joints: JointState | None = None
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 20)
        node.create_subscription(JointState, "/needle/motor_states_executed", self._on_exec, 10)
        node.create_subscription(JointState, "/needle/joint_states", self._on_joints, 10)
        self.pulses = node.create_publisher(StepPulseTrain, "/needle/step_pulses", RELIABLE)
        self.aborts = node.create_publisher(Header, "/needle/step_abort", RELIABLE)
        self.load = node.create_publisher(StageLoad, "/needle/stage_load", 10)
        wait_for(lambda: self.pulses.get_subscription_count() > 0 and self.load.get_subscription_count() > 0,
                 timeout_s=30.0, what="hardware_sim subscribed")
        if not params.get("use_sim_time"):  # under sim time nothing is published before /clock
            wait_for(lambda: self.diag, timeout_s=30.0, what="hardware_sim diagnostics")

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == "hardware_sim":
                self.diag = {kv.key: kv.value for kv in st.values}

    def _on_exec(self, msg: JointState) -> None:
        self.executed = msg

    def _on_joints(self, msg: JointState) -> None:
        self.joints = msg

    def exec_steps(self) -> tuple[int, int, int]:
        e = self.executed
        return (-1, -1, -1) if e is None else (int(e.position[0]), int(e.position[1]), int(e.effort[0]))


def now_s() -> float:
    return time.time()


def test_thesis_literal_thrust_stalls_under_the_cutting_force(ros_graph: RosGraph) -> None:
    hw = Hw(ros_graph, {"thrust_model": "thesis_literal"})
    assert hw.diag["stage.thrust_n"] == "0.53"
    # 100 forward steps at 1 kHz, free; then 0.94 N and 100 more: all lost, while received keeps growing.
    t = now_s() + 0.2
    hw.pulses.publish(chunk(start_s=t, offsets=[k * 1e-3 for k in range(100)]))
    wait_for(lambda: hw.exec_steps()[0] == 100, timeout_s=10.0, what="100 free steps executed")
    hw.load.publish(StageLoad(force=0.94, velocity=0.001))
    wait_for(lambda: hw.diag.get("stage.load_force_n") == "0.94", timeout_s=10.0, what="the load applied")
    t = now_s() + 0.2
    hw.pulses.publish(chunk(seq=1, start_s=t, offsets=[k * 1e-3 for k in range(100)], before=100))
    wait_for(lambda: hw.exec_steps()[2] == 100, timeout_s=10.0, what="100 steps lost")
    assert hw.exec_steps()[0] == 100  # the stage did not advance
    wait_for(lambda: hw.diag.get("stage.lost") == "100" and hw.diag.get("stage.received") == "200",
             timeout_s=10.0, what="the stall in the diagnostics")
    assert hw.diag["stage.stalled"] == "true" and hw.diag["violations.total"] == "0"
    # Backward steps are not opposed by the load.
    t = now_s() + 0.2
    hw.pulses.publish(chunk(seq=2, start_s=t, offsets=[k * 1e-3 for k in range(10)], dirs=[-1] * 10, before=200))
    wait_for(lambda: hw.exec_steps()[0] == 90, timeout_s=10.0, what="backward steps executed")


def test_torque_thrust_does_not_stall_at_the_cutting_force(ros_graph: RosGraph) -> None:
    hw = Hw(ros_graph, {"thrust_model": "torque"})
    assert float(hw.diag["stage.thrust_n"]) == pytest.approx(2 * math.pi * 0.3 * 0.53 / 0.002, rel=1e-5)
    hw.load.publish(StageLoad(force=0.94, velocity=0.001))
    wait_for(lambda: hw.diag.get("stage.load_force_n") == "0.94", timeout_s=10.0, what="the load applied")
    hw.pulses.publish(chunk(start_s=now_s() + 0.2, offsets=[k * 1e-3 for k in range(50)]))
    wait_for(lambda: hw.exec_steps() == (50, 0, 0), timeout_s=10.0, what="50 steps executed, none lost")


def test_every_violation_is_counted(ros_graph: RosGraph) -> None:
    hw = Hw(ros_graph, {})
    t = now_s() + 0.3
    # 4 pairs 30 us apart (need 20 + 20 us), then a chunk that skips sequence 1, then a reversal
    # 50 us after the previous step (15 us < 20 us each side of the DIR midpoint: hold and setup),
    # and on the swim motor a chunk whose first step is already 0.2 s overdue.
    hw.pulses.publish(chunk(seq=0, start_s=t, offsets=[k * 30e-6 for k in range(5)]))
    hw.pulses.publish(chunk(seq=2, start_s=t + 0.01, offsets=[0.0], before=5))
    hw.pulses.publish(chunk(seq=3, start_s=t + 0.01 + 50e-6, offsets=[0.0], dirs=[-1], before=6))
    hw.pulses.publish(chunk(motor="swim", seq=0, start_s=now_s() - 0.2, offsets=[0.0]))
    want = {"violations.steps_too_close": "4", "violations.sequence_gap": "1", "violations.deadline_miss": "1",
            "violations.dir_hold": "1", "violations.dir_setup": "1", "violations.total": "8"}
    wait_for(lambda: all(hw.diag.get(k) == v for k, v in want.items()), timeout_s=10.0,
             what=f"the violation counts {want}")
    assert "deadline_miss: swim" in hw.diag["last_violation"]
    assert hw.diag["violations.position_mismatch"] == "0"
    log = hw.proc.output()
    assert "steps_too_close" in log and "sequence_gap" in log and "deadline_miss" in log


def test_abort_drops_queued_steps(ros_graph: RosGraph) -> None:
    hw = Hw(ros_graph, {})
    # The cut must not reach hardware_sim before the chunk it cuts, nor be lost
    # before its subscription is matched: wait for both, then send in order.
    wait_for(lambda: hw.aborts.get_subscription_count() > 0, timeout_s=10.0, what="hardware_sim on /needle/step_abort")
    t = now_s() + 1.0
    hw.pulses.publish(chunk(start_s=t, offsets=[k * 1e-3 for k in range(400)]))
    wait_for(lambda: hw.diag.get("stage.received") == "400", timeout_s=0.8, what="the chunk received")
    # Keep the 100 steps before t + 0.0995 s: a cut between two steps (one at exactly t + 0.1 s
    # fell on either side of it by the stamps' rounding: a kept log shows 299 dropped).
    hw.aborts.publish(Header(stamp=stamp(t + 0.0995), frame_id="1"))
    wait_for(lambda: hw.diag.get("stage.aborted") == "300", timeout_s=10.0, what="300 steps aborted")
    wait_for(lambda: hw.exec_steps()[0] == 100, timeout_s=10.0, what="100 steps executed")


def test_with_sim_time_steps_follow_the_clock(ros_graph: RosGraph) -> None:
    hw = Hw(ros_graph, {"use_sim_time": True})
    clock = ros_graph.node.create_publisher(Clock, "/clock", 10)
    wait_for(lambda: clock.get_subscription_count() > 0, timeout_s=10.0, what="hardware_sim on /clock")
    sim = {"t": 100.0}

    def stamp_s() -> float:
        e = hw.executed
        return -1.0 if e is None else e.header.stamp.sec + 1e-9 * e.header.stamp.nanosec

    def advance_to(t_s: float) -> None:
        # 10 ms of simulated time per /clock message, as a simulator would publish it; the last
        # value is repeated until the node's output carries it (/clock is best effort).
        while sim["t"] < t_s - 1e-9:
            sim["t"] = min(t_s, sim["t"] + 0.01)
            clock.publish(Clock(clock=stamp(sim["t"])))

        def arrived() -> bool:
            clock.publish(Clock(clock=stamp(t_s)))
            return stamp_s() >= t_s - 1e-6

        wait_for(arrived, timeout_s=10.0, what=f"hardware_sim at /clock {t_s} s", interval_s=0.02)

    advance_to(100.0)
    hw.pulses.publish(chunk(start_s=101.0, offsets=[k * 0.1 for k in range(10)]))  # steps at 101.0 .. 101.9 s
    advance_to(100.95)
    assert hw.exec_steps()[0] == 0
    advance_to(101.45)
    assert hw.exec_steps()[0] == 5
    advance_to(102.6)
    wait_for(lambda: hw.exec_steps()[0] == 10 and hw.diag.get("stage.executed") == "10", timeout_s=10.0,
             what="all 10 steps by /clock 102.6 s")
    assert hw.diag["violations.total"] == "0"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_while_ticking_exits_cleanly(ros_graph: RosGraph, sig: signal.Signals) -> None:
    """A ticking hardware_sim stopped by SIGINT or SIGTERM exits 0, twice per signal: a tick that
    publishes as the signal shuts the context down is a normal stop, not a crash (it was exit 1
    with "publisher's context is invalid"). (With the ticks on a second thread's C++ events
    executor, tried and withdrawn, half of the stops ended in "terminate called", exit -6.)"""
    for _ in range(2):
        hw = Hw(ros_graph, {})
        wait_for(lambda: hw.executed is not None, timeout_s=10.0, what="hardware_sim ticking")
        hw.proc.signal(sig)
        assert hw.proc.proc is not None
        code = hw.proc.proc.wait(timeout=10.0)
        out = hw.proc.output()
        assert code == 0 and "terminate called" not in out, f"{sig.name}: exit {code}: {out[-1500:]}"


def test_a_link_probe_is_answered_and_moves_nothing(ros_graph: RosGraph) -> None:
    hw = Hw(ros_graph, {})
    answers: list[Header] = []
    ros_graph.node.create_subscription(Header, "/needle/step_link", answers.append, RELIABLE)
    wait_for(lambda: ros_graph.node.count_publishers("/needle/step_link") > 0, timeout_s=10.0,
             what="hardware_sim's /needle/step_link publisher")
    # The driver's probe: no motor, no steps, trajectory id 0; its number in sequence. The
    # answer carries the number back as frame_id and the probe's stamp.
    probe = StepPulseTrain(motor="", trajectory_id=0, sequence=7)
    probe.header.stamp = stamp(12.5)
    # Answers are what prove the match, so the probe is repeated until one comes, as the driver does.
    wait_for(lambda: answers or hw.pulses.publish(probe), timeout_s=10.0, what="an answer to the probe")
    assert answers[0].frame_id == "7" and (answers[0].stamp.sec, answers[0].stamp.nanosec) == (12, 500_000_000)
    # A chunk that commands steps after it: the probe was no chunk of its own (no sequence gap, no motor error).
    hw.pulses.publish(chunk(start_s=now_s() + 0.2, offsets=[k * 1e-3 for k in range(20)]))
    wait_for(lambda: hw.exec_steps() == (20, 0, 0), timeout_s=10.0, what="20 steps executed")
    wait_for(lambda: hw.diag.get("stage.received") == "20", timeout_s=10.0, what="diagnostics after the chunk")
    assert hw.diag["violations.total"] == "0", hw.diag


def test_executed_states_go_out_on_every_nth_tick(ros_graph: RosGraph) -> None:
    hw = Hw(ros_graph, {"executed_decimation": 5})
    counts = {"joints": 0, "executed": 0}
    ros_graph.node.create_subscription(JointState, "/needle/joint_states",
                                       lambda _m: counts.__setitem__("joints", counts["joints"] + 1), 50)
    ros_graph.node.create_subscription(JointState, "/needle/motor_states_executed",
                                       lambda _m: counts.__setitem__("executed", counts["executed"] + 1), 50)
    wait_for(lambda: counts["joints"] >= 500, timeout_s=20.0, what="500 joint states")
    # one executed state per 5 ticks: 100 per 500 joint states (give or take the window's ends)
    assert 0.18 <= counts["executed"] / counts["joints"] <= 0.22, counts
    assert hw.proc.alive()


def test_an_executed_decimation_out_of_range_names_the_limit() -> None:
    from needle_sim.hardware_node import _check

    assert _check("executed_decimation", 5) == ""
    for bad in (0, 1001, 2.5, True):
        assert _check("executed_decimation", bad) == f"executed_decimation: got {bad!r}, expected an integer 1..1000"


@pytest.mark.parametrize(("params", "words"), [
    ({"joint_state_rate_hz": 99999.0}, ("joint_state_rate_hz", "99999.0", "Max: 2000.0")),
    ({"profile": "no_such_rig"}, ("no_such_rig",)),
])
def test_a_bad_start_up_parameter_exits_2_with_one_line_naming_it(ros_graph: RosGraph, params: dict,
                                                                   words: tuple[str, ...]) -> None:
    proc = ros_graph.spawn("needle_sim", "hardware_sim", params=params)
    wait_for(lambda: not proc.alive(), timeout_s=20.0, what="hardware_sim to refuse the parameter")
    out = proc.output()
    assert proc.proc is not None and proc.proc.returncode == 2, out
    assert all(w in out for w in words), out
    assert "Traceback" not in out, out
