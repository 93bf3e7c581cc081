"""Whole-graph benchmark: closed-loop latency across processes, the real-time
factor on sim time, and each node's CPU share and resident memory.

``run() -> dict`` brings the rig's graph up (the lead's Launcher, a private
ROS domain) and measures, in one run:

floor
    The raw rclpy round trip of the same shape as the closed loop: this
    process publishes a PoseStamped, an echo process (this file run with
    ``--echo``) answers with a JointTrajectory of 3 joints, received here.
    Two hops, like tissue_sim -> planner -> driver.
closed loop
    During a closed-loop insertion with the planner at its fastest settings
    (``control_rate_hz`` 200, ``replan_period_s`` at its lower limit,
    ``correction_deadband_m`` 0 so that every due correction is sent) and the
    simulators at 250 Hz (hardware_sim's joint states, tissue_sim's tip poses:
    a fresh pose for every 5 ms correction; their side topics at 250 / 3 Hz);
    first at the 50 Hz this graph sustains with the default deadband, then at
    the 200 Hz asked for: for every correction trajectory received
    here (a subscriber beside the driver's, on the same host), the latency
    from the tip pose it was computed from (the newest tip pose received
    before the planner's decision instant ``header.stamp - splice_lead_s``)
    to its arrival: ``e2e`` = arrival - the tip pose's publication (its DDS
    source timestamp: the issue's "from a tip pose published by tissue_sim");
    ``e2e_from_stamp`` = arrival - the tip pose's stamp (the joint state it
    was computed from: it adds the hardware_sim -> tissue_sim hop and the
    tissue step; the figure of earlier rounds); ``decision`` = arrival -
    decision instant. Arrivals are the middleware's reception stamps in this
    process, not when its own executor ran the callback. p50/p99 (ms), the
    ratio of e2e p50 to the floor's p50, and the correction rate sustained vs
    the one configured; the driver's splices per second and the corrections it
    replaced unread (from its answers on /needle/driver_events).
    ``correction_rate_hz`` is the corrections received, less one, over the span
    from the first to the last arrival; the span also holds the difference of
    those two arrivals' latencies (a few ms), which moves the figure by up to
    about 0.3 Hz over a 4 s insertion. The loop's own rate is counted on its
    grid (``_periods_lost``): a correction is due once a period, and each is
    decided at the first tip pose after it falls due, so its lateness against
    the grid varies within a period (tip poses every 4 ms against a 5 ms
    period), and a period no correction served (a stall; a pose late by less
    than a period is made up by the next) puts every later correction a whole
    period further behind. ``periods_lost`` = how many periods the least
    lateness of the last GRID_WINDOW corrections lies behind that of the
    first GRID_WINDOW; ``periods_due`` = corrections + periods lost, and
    ``grid_rate_hz`` = the configured rate times the share of periods kept.
    Where periods go: ``tip_pose_gap_max_ms``, the longest stretch between the
    first and the last decision with no tip pose published (by the poses'
    source stamps), and ``decision_gap_max_ms``, the longest between two
    decisions (5 ms apart on the grid; a period is lost once the grid has
    fallen two behind).
closed loop, real-time
    The 200 Hz run again in a second bring-up on ``SCHED_FIFO``, as
    ``needle up --realtime-priority 50 --driver-realtime-priority 50`` starts
    it (50: ros2_control's default ``thread_priority``): the driver at 50, the
    simulators at 52 and the planner at 55 (the launcher's
    ``LOOP_PRIORITY_OFFSETS``), each process's middleware threads 10 above it
    (``needle_core.realtime``), and this observer at 50 while it measures
    (``closed_loop_200hz_rt``, whose ``priorities`` lists them); then REALTIME_RUNS - 1 times more, each
    in a bring-up of its own (``closed_loop_200hz_rt_runs``: every run's rate,
    periods lost and e2e, the first included), since on a shared 2-core machine
    one run can meet the reach and the next miss it; skipped, with the reason,
    where the machine refuses ``SCHED_FIFO``. The machine as a real-time
    controller runs: every real-time node holds its CPU wake-up latency request
    (``needle_core.cpu_latency``), and RT throttling is off for the run
    (``kernel.sched_rt_runtime_us`` -1, the machine's value restored after;
    ``rt_runtime_us`` says what was done, and where it may not be written the
    run keeps the machine's value): with it on, the kernel gave normal threads
    their 50 ms of each second in one piece, and the loop stood still for 30-110
    ms (docs/reliability.md, "RT throttling"). Beside each run, the machine's
    own wake-up probe (bench/wake_probe.py): ``machine_probe``, and each silence
    of the tip poses over two periods with the probe's longest stall in it
    (``tip_pose_silences``).
real-time factor
    The graph on ``use_sim_time`` driven by tests/faults/peers/sim_clock.py:
    one open-loop insertion at clock speed 1 and one at speed 2 (sim s per
    wall s); RTF = sim duration / wall duration, and whether it succeeded.
cpu / rss
    psutil per node over the closed-loop insertion: CPU time / wall time
    (share of one core) and resident memory (MB).

Reach asked for: a closed loop of at least 200 Hz with p99 under 10 ms (the rate:
``grid_rate_hz``, every period kept); ``reach`` says whether it is met and, if not,
why: by the real-time runs where they ran, met only if every one of them meets it
(``realtime_runs_met`` counts those that did; ``measured_with`` says which runs),
and by the normal-scheduling run (``normal_scheduling_met``).

    .venv/bin/python bench/bench_graph.py        # prints the figures as JSON
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for p in (HERE, ROOT / "tests", ROOT / "tests" / "faults", ROOT / "src"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from wake_probe import WakeProbe, longest_stall_in  # noqa: E402  (from bench/, put on the path above)

N_FLOOR = 1000
TARGET = (0.235, 0.002)


def _pct(values: list[float], q: float) -> float:
    s = sorted(v for v in values if not math.isnan(v))
    if not s:
        return math.nan
    k = min(len(s) - 1, max(0, int(math.ceil(q / 100.0 * len(s))) - 1))
    return s[k]


# ----------------------------------------------------------------------------- echo peer
def _echo_main() -> int:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    rclpy.init()
    node = Node("bench_echo")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointTrajectory, "/bench/traj", qos)

    def echo(msg: PoseStamped) -> None:
        out = JointTrajectory(header=msg.header, joint_names=["insertion", "theta2", "theta3"])
        p = msg.pose.position
        out.points = [JointTrajectoryPoint(positions=[p.x, p.y, 0.0], velocities=[0.0, 0.0, 0.0]) for _ in range(4)]
        pub.publish(out)

    node.create_subscription(PoseStamped, "/bench/pose", echo, qos)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


def _floor(graph: Any) -> dict[str, float]:
    """Round trip pose -> echo process -> trajectory, N_FLOOR times, one at a time."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosutil import NodeProcess, wait_for
    from trajectory_msgs.msg import JointTrajectory

    proc = NodeProcess(name="bench_echo", argv=[sys.executable, str(Path(__file__).resolve()), "--echo"],
                       env=graph.env, log_path=graph.tmp_dir / "bench_echo.log")
    graph.procs.append(proc.start())
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    got = threading.Event()
    arrivals: dict[int, float] = {}

    def back(msg: JointTrajectory) -> None:
        arrivals[msg.header.stamp.nanosec] = time.perf_counter()
        got.set()

    graph.node.create_subscription(JointTrajectory, "/bench/traj", back, qos)
    pub = graph.node.create_publisher(PoseStamped, "/bench/pose", qos)
    wait_for(lambda: pub.get_subscription_count() > 0, timeout_s=20.0, what="the echo peer")

    def ping(k: int) -> float:
        got.clear()
        msg = PoseStamped()
        msg.header.stamp.nanosec = k
        t = time.perf_counter()
        pub.publish(msg)
        got.wait(1.0)
        return arrivals.get(k, math.nan) - t

    # warm-up until the path answers (discovery of the way back)
    wait_for(lambda: not math.isnan(ping(0)), timeout_s=20.0, what="an echo", interval_s=0.05)
    rtt = [ping(k) for k in range(1, N_FLOOR + 1)]
    rtt = [r for r in rtt if not math.isnan(r)]
    proc.stop()
    return {"p50_ms": 1000 * _pct(rtt, 50), "p99_ms": 1000 * _pct(rtt, 99), "n": len(rtt)}


# ----------------------------------------------------------------------------- closed loop
GRID_WINDOW = 20  # corrections (0.1 s at 200 Hz): several cycles of the poses' 4 ms against the 5 ms period


def _periods_lost(decisions_s: list[float], period_s: float, window: int = GRID_WINDOW) -> int:
    """Periods of the loop's grid that no correction served, from the corrections' decision instants.

    The k-th correction lies ``(t_k - t_0) - k * period_s`` behind a grid started at the first.
    That lateness moves within a period from one correction to the next, and grows by a whole
    period for each period lost and not made up. The least lateness over a window of
    corrections is where the grid lies behind; its growth from the first window to the last,
    in periods, is the count. (The span from the first arrival to the last, in periods and
    rounded, also counted the first and the last corrections' own lateness: a last correction
    half a period late counted as a period lost, a first one half a period late hid one.) A
    period lost in the last window and not made up is counted only as far as it moves that
    window's least lateness.
    """
    n = len(decisions_s)
    if n < 2:
        return 0
    w = max(1, min(window, n // 2))
    late = [t - decisions_s[0] - k * period_s for k, t in enumerate(decisions_s)]
    return max(0, round((min(late[-w:]) - min(late[:w])) / period_s))


def _silences(times_s: list[float], start_s: float, end_s: float, over_s: float) -> list[tuple[float, float]]:
    """Every stretch (start, end) of [start_s, end_s] longer than ``over_s`` with none of
    ``times_s`` in it, in order (the window's edges count as bounds)."""
    if not end_s > start_s:
        return []
    inside = sorted(t for t in times_s if start_s <= t <= end_s)
    edges = [start_s, *inside, end_s]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b - a > over_s]


def _largest_gap(times_s: list[float], start_s: float, end_s: float) -> float:
    """The longest stretch (s) of [start_s, end_s] with none of ``times_s`` in it (NaN for an
    empty window): where a stage of the loop fell silent (the tip poses a correction waits for;
    the corrections themselves)."""
    return max((b - a for a, b in _silences(times_s, start_s, end_s, over_s=-math.inf)), default=math.nan)


def _machine_figures(probe: dict[str, Any], silences: list[tuple[float, float]], origin_s: float) -> dict[str, Any]:
    """What the wake-up probe saw beside the loop, and each silence of the tip poses with the
    longest stall of the machine's own (the probe woken that late) that overlaps it."""
    if "skipped" in probe:
        return {"machine_probe": probe}
    return {
        "machine_probe": {
            "period_ms": probe["period_ms"],
            "priority": probe["priority"],
            "wake_late_max_ms": probe["late_max_ms"],
            "wake_late_p99_ms": max((c["late_p99_ms"] for c in probe["per_cpu"]), default=math.nan),
            "stalls_over_5ms": sum(1 for _, d in probe["stalls"] if d >= 5.0),
        },
        # [s after the first decision, silence ms, the machine's longest stall in it ms]
        "tip_pose_silences": [[round(a - origin_s, 3), round(1000 * (b - a), 1),
                               round(longest_stall_in(probe["stalls"], a, b), 1)] for a, b in silences],
    }


def _closed_loop(rig: Any, *, probe: bool = False) -> dict[str, Any]:
    """One closed-loop insertion and its figures; ``probe``: with the machine's wake-up probe
    (wake_probe.WakeProbe) beside it, and each silence of the tip poses set against it."""
    import psutil
    from rig_harness import node_param, stamp_s

    splice_lead_s = float(node_param(rig, "planner", "splice_lead_s", 0.05))
    replan_s = float(node_param(rig, "planner", "replan_period_s", 0.2))
    control_hz = float(node_param(rig, "planner", "control_rate_hz", 20.0))
    procs = {n.spec.name: psutil.Process(n.proc.pid) for n in rig.launcher.nodes}
    cpu0 = {n: p.cpu_times() for n, p in procs.items()}
    me = psutil.Process()
    me0 = sum(me.cpu_times()[:2])
    with WakeProbe() if probe else contextlib.nullcontext() as machine:
        t0 = time.time()
        run = rig.insert(TARGET, duration_s=4.0, closed_loop=True)
        res = run.wait(timeout_s=30.0)
        wall = time.time() - t0
    cpu = {n: (sum(p.cpu_times()[:2]) - sum(cpu0[n][:2])) / wall for n, p in procs.items()}
    observer = (sum(me.cpu_times()[:2]) - me0) / wall
    rss = rig.rss()

    rig.drain_taps()
    poses = rig.taps["/needle/tip_pose"].since(t0)
    trajs = rig.taps["/needle/joint_trajectory"].since(t0)[1:]  # the first is the plan, not a correction
    pose_t = [(t, stamp_s(m.header.stamp), m.published_s) for t, m in poses]
    e2e, e2e_stamp, decision = [], [], []
    decided = [stamp_s(m.header.stamp) - splice_lead_s for _, m in trajs]
    j = 0
    for (t_arr, m), t_dec in zip(trajs, decided):
        while j + 1 < len(pose_t) and pose_t[j + 1][0] <= t_dec:
            j += 1
        if pose_t and pose_t[j][0] <= t_dec:
            e2e.append(t_arr - pose_t[j][2])
            e2e_stamp.append(t_arr - pose_t[j][1])
            decision.append(t_arr - t_dec)
    span = (trajs[-1][0] - trajs[0][0]) if len(trajs) > 1 else math.nan
    lost = _periods_lost(decided, replan_s)
    # Over the corrections' decisions: the longest silence of the tip poses (by their source
    # stamps) and of the decisions. A run that loses periods shows where (docs/reliability.md).
    window = (decided[0], decided[-1]) if len(decided) > 1 else (math.nan, math.nan)
    pose_gap = _largest_gap([p for _, _, p in pose_t], *window)
    decision_gap = _largest_gap(decided, *window)
    due = len(trajs) + lost
    # Each silence of over two periods (a period lost, unless made up) against the machine's stalls.
    beside = _machine_figures(machine.result, _silences([p for _, _, p in pose_t], *window, over_s=2 * replan_s),
                              window[0]) if machine is not None else {}
    # What the driver did with them: each splice is answered on /needle/driver_events, with the
    # corrections it replaced unread counted in the answer (needle_driver.supersede).
    spliced = [m.data for _, m in rig.taps["/needle/driver_events"].since(t0)
               if m.data.startswith("accepted trajectory") and "spliced" in m.data]
    replaced = sum(int(n) for e in spliced for n in re.findall(r"\((\d+) older correction", e))
    fb = [t for t, _ in run.feedback]
    fb_span = fb[-1] - fb[0] if len(fb) > 1 else math.nan
    return {
        "insert_success": bool(res.success),
        "insert_message": str(res.message),
        "configured_replan_hz": 1.0 / replan_s,
        "configured_control_hz": control_hz,
        "corrections": len(trajs),
        "correction_rate_hz": (len(trajs) - 1) / span if span and span > 0 else math.nan,
        "periods_due": due,
        "periods_lost": lost if due else math.nan,
        "grid_rate_hz": len(trajs) / due / replan_s if due else math.nan,
        "driver_splices_per_s": len(spliced) / span if span and span > 0 else math.nan,
        "driver_replaced_unread": replaced,
        "feedback_rate_hz": (len(fb) - 1) / fb_span if fb_span and fb_span > 0 else math.nan,
        "tip_pose_rate_hz": len(poses) / wall,
        "tip_pose_gap_max_ms": 1000 * pose_gap,
        "decision_gap_max_ms": 1000 * decision_gap,
        "e2e_p50_ms": 1000 * _pct(e2e, 50),
        "e2e_p99_ms": 1000 * _pct(e2e, 99),
        "e2e_from_stamp_p50_ms": 1000 * _pct(e2e_stamp, 50),
        "e2e_from_stamp_p99_ms": 1000 * _pct(e2e_stamp, 99),
        "decision_p50_ms": 1000 * _pct(decision, 50),
        "decision_p99_ms": 1000 * _pct(decision, 99),
        "cpu_share": {n: round(v, 3) for n, v in cpu.items()},
        "observer_cpu_share": round(observer, 3),  # this process: taps, action client, the launcher's client
        "rss_mb": {n: round(v, 1) for n, v in rss.items()},
        "insertion_wall_s": wall,
        **beside,
    }


# ----------------------------------------------------------------------------- real-time factor
def _rtf(graph: Any) -> dict[str, Any]:
    from needle_cli.launcher import graph_spec
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rig_harness import Rig, Tap, peer_spec, wait_for, with_params
    from std_msgs.msg import String

    specs = [peer_spec("fault_sim_clock", "sim_clock.py", "--start", "1000", "--rate-hz", "1000")]
    specs += [with_params(s, use_sim_time=True) for s in graph_spec(profile="prototype", backend="sim")]
    rig = Rig(graph, specs=specs, log_dir=graph.tmp_dir / "rtf_logs")
    events = Tap(rig.node, String, "/fault/clock_events", reliable=True)
    cmd = rig.node.create_publisher(String, "/fault/clock_command", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    out: dict[str, Any] = {}
    try:
        rig.start()
        for speed in (1.0, 2.0):
            n = events.count
            wait_for(lambda: cmd.get_subscription_count() > 0, timeout_s=5.0, what="the clock peer")
            cmd.publish(String(data=f"speed {speed}"))
            wait_for(lambda: events.count > n, timeout_s=5.0, what="the clock speed change")
            t0 = time.time()
            run = rig.insert(TARGET, duration_s=3.0, closed_loop=False)
            res = run.wait(timeout_s=40.0)
            wall = time.time() - t0
            out[f"speed_{speed:g}"] = {"rtf": float(res.duration) / wall if wall > 0 else math.nan,
                                       "sim_s": float(res.duration), "wall_s": wall,
                                       "success": bool(res.success), "message": str(res.message)}
            try:
                rig.retract()
            except AssertionError as exc:  # reported as a figure: the next speed cannot start from zero
                out["stopped"] = f"after speed {speed:g}: {exc}"
                break
    finally:
        rig.close()
    return out


LOOP_TAPS = ("/needle/tip_pose", "/needle/joint_trajectory", "/needle/driver_events", "/needle/motor_states",
             "/needle/motor_states_executed")
SIM_RATE_HZ = 250.0  # joint states and tip poses: above the 200 Hz loop, so each correction has a fresh pose
LOOP_DECIMATION = 3  # the simulators' side topics at 250 / 3 = 83 Hz
SUSTAINED_REPLAN_S = 0.02  # 50 Hz corrections: what this graph keeps up with on 2 cores
REALTIME_PRIORITY = 50  # the real-time run's SCHED_FIFO priority: ros2_control's default thread_priority
REALTIME_RUNS = 3  # real-time bring-ups measured: the reach must hold in each


def _set_planner(graph: Any, name: str, value: float) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = graph.wait_for_service(SetParameters, "/planner/set_parameters", timeout_s=10.0)
    p = Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
    res = graph.call(client, SetParameters.Request(parameters=[p]), timeout_s=5.0).results[0]
    if not res.successful:
        raise RuntimeError(f"planner refused {name} = {value}: {res.reason}")


def _loop_rig(graph: Any, log_dir: Path, *, replan_period_s: float, realtime_priority: int = 0,
              **planner: Any) -> Any:
    """The graph of the closed-loop runs (not started)."""
    from needle_cli.launcher import graph_spec
    from rig_harness import Rig, with_params

    specs = []
    # The driver at the same priority as the rest (the launcher puts it above them by default):
    # the normal-scheduling run is then the graph on normal scheduling only.
    for s in graph_spec(profile="prototype", backend="sim", realtime_priority=realtime_priority,
                        driver_realtime_priority=realtime_priority):
        if s.name == "planner":
            s = with_params(s, control_rate_hz=200.0, replan_period_s=replan_period_s, **planner)
        elif s.name == "tissue_sim":
            # tip poses close the loop at SIM_RATE_HZ; wrench, tissue state and stage load slower
            s = with_params(s, publish_rate_hz=SIM_RATE_HZ, state_decimation=LOOP_DECIMATION)
        elif s.name == "hardware_sim":
            # joint states at its tick; the executed counts (read only by this observer) slower
            s = with_params(s, joint_state_rate_hz=SIM_RATE_HZ, executed_decimation=LOOP_DECIMATION)
        specs.append(s)
    # The observer taps only what is measured (and what retract() waits on): each tap is a
    # subscriber the nodes publish to and a callback in this process, on the same 2 cores.
    return Rig(graph, specs=specs, log_dir=log_dir, taps=LOOP_TAPS,
               stamp_only_taps=("/needle/joint_trajectory", "/needle/tip_pose"), own_tap_node=True,
               polled_taps=("/needle/joint_trajectory", "/needle/tip_pose", "/needle/motor_states",
                            "/needle/motor_states_executed"))


def _stalls_said(loop: dict[str, Any]) -> str:
    """The silences of the tip poses over two periods, each with the machine's own longest
    stall in it (a real-time run's probe), as a clause of the reach's reason; "" without a probe."""
    silences = loop.get("tip_pose_silences")
    probe = loop.get("machine_probe", {})
    if silences is None:
        return f" (the machine's wake-up probe: {probe['skipped']})" if "skipped" in probe else ""
    said = ", ".join(f"{ms:.1f} ms at {at:.2f} s (the probe {stall:.1f} ms late in it)" for at, ms, stall in silences)
    rt = loop.get("rt_runtime_us", {})
    throttling = f"; kernel.sched_rt_runtime_us {rt.get('during_run')} during the run ({rt.get('note')})" if rt else ""
    return (f"; silences of the tip poses over two periods: {said or 'none'}; the machine's own wake-up "
            f"probe (SCHED_FIFO {probe.get('priority')}, every {probe.get('period_ms')} ms on each CPU) woke "
            f"{probe.get('wake_late_max_ms', math.nan):.1f} ms late at most{throttling}")


def _reach(loop: dict[str, Any]) -> tuple[bool, str]:
    """Whether one 200 Hz run meets the reach (200 Hz sustained: every period of the grid kept;
    e2e p99 < 10 ms), and if not why."""
    if "failed" in loop:
        return False, f"the run failed: {loop['failed']}"
    rate = loop["grid_rate_hz"]
    why = []
    if not rate >= 200.0 - 1e-9:
        cpu = sum(loop["cpu_share"].values())
        obs = loop["observer_cpu_share"]
        why.append(f"asked for 200 Hz (replan_period_s 0.005), the graph sustained {rate:.1f} Hz on its grid "
                   f"({loop['periods_lost']} of {loop['periods_due']} periods without a correction; "
                   f"{loop['correction_rate_hz']:.1f} Hz over the arrivals' span): the four nodes "
                   f"use {cpu:.2f} of the 2 cores and this observer {obs:.2f}; what one correction costs the "
                   f"planner and the driver is in the planner.correction and splice rows (bench_planner, "
                   f"bench_splice); the longest silence of the tip poses was "
                   f"{loop.get('tip_pose_gap_max_ms', math.nan):.1f} ms, of the corrections "
                   f"{loop.get('decision_gap_max_ms', math.nan):.1f} ms{_stalls_said(loop)}")
    if not loop["e2e_p99_ms"] < 10.0:
        cpu = sum(loop["cpu_share"].values()) + loop["observer_cpu_share"]
        why.append(f"e2e p99 {loop['e2e_p99_ms']:.2f} ms >= 10 ms (the five processes use {cpu:.2f} of the 2 "
                   f"cores: corrections wait for the CPU)")
    return not why, "; ".join(why)


@contextlib.contextmanager
def _rt_throttling_off(path: Path | None = None) -> Any:
    """RT throttling off for the block (``kernel.sched_rt_runtime_us`` -1, as a machine dedicated
    to a real-time loop runs; ``path``: needle_core.realtime.RT_RUNTIME_FILE), the machine's
    value restored after; yields what was done. Where the setting may not be written, the block
    runs with the machine's value and says so."""
    from needle_core.realtime import RT_RUNTIME_FILE

    path = RT_RUNTIME_FILE if path is None else path
    try:
        before = path.read_text().strip()
    except OSError as exc:
        yield {"machine": None, "during_run": None, "note": f"unreadable: {exc}"}
        return
    try:
        path.write_text("-1")
    except OSError as exc:
        yield {"machine": int(before), "during_run": int(before), "note": f"left as it is ({exc.strerror or exc})"}
        return
    try:
        yield {"machine": int(before), "during_run": -1, "note": f"off for the run, {before} restored after"}
    finally:
        path.write_text(before)


def _closed_loop_realtime(graph: Any, tmp: str, run: int = 1) -> dict[str, Any]:
    """The 200 Hz loop again, in a graph brought up on SCHED_FIFO (``realtime_priority``
    REALTIME_PRIORITY, as a controller manager runs its loop; the driver at it too, the loop's
    nodes LOOP_PRIORITY_OFFSETS above), this observer at REALTIME_PRIORITY while it measures: it stands in for the driver's
    subscriber, and a normal-priority process behind four real-time ones would see every
    message late. Where the machine refuses SCHED_FIFO, the reason instead of figures."""
    from needle_core.realtime import MIDDLEWARE_PRIORITY_OFFSET, set_process_scheduling

    me = set_process_scheduling(REALTIME_PRIORITY)
    if not me.applied:
        return {"realtime_priority": REALTIME_PRIORITY, "skipped": me.message}
    try:
        rig = _loop_rig(graph, Path(tmp) / f"loop_rt{run}_logs", replan_period_s=0.005,
                        realtime_priority=REALTIME_PRIORITY, correction_deadband_m=0.0)
        with _rt_throttling_off() as throttling:
            try:
                rig.start()
                res = _closed_loop(rig, probe=True)
            finally:
                rig.close()
    finally:
        set_process_scheduling(0)
    res["rt_runtime_us"] = throttling
    priorities = {s.name: int(s.params.get("realtime_priority", 0)) for s in rig.specs} | {"observer": REALTIME_PRIORITY}
    return {"realtime_priority": REALTIME_PRIORITY, "priorities": priorities,
            "middleware_priority_offset": MIDDLEWARE_PRIORITY_OFFSET, **res}


def _realtime_run(graph: Any, tmp: str, run: int) -> dict[str, Any]:
    """One real-time run; a run that fails is reported with its error (and fails the reach)."""
    try:
        return _closed_loop_realtime(graph, tmp, run)
    except Exception as exc:  # reported as a figure: the other runs still count
        return {"realtime_priority": REALTIME_PRIORITY, "failed": f"{type(exc).__name__}: {exc}"}


def run() -> dict[str, Any]:
    import os

    os.environ.setdefault("AMENT_PREFIX_PATH", str(ROOT / ".venv"))
    import tempfile

    from rosutil import RosGraph

    figures: dict[str, Any] = {}
    keep = os.environ.get("BENCH_LOG_DIR")  # keep the nodes' logs there (else a temporary directory)
    with (contextlib.nullcontext(keep) if keep else tempfile.TemporaryDirectory(prefix="bench_graph_")) as tmp:
        Path(tmp).mkdir(parents=True, exist_ok=True)
        with RosGraph(tmp_dir=Path(tmp)) as graph:
            figures["floor_roundtrip"] = _floor(graph)
            rig = _loop_rig(graph, Path(tmp) / "loop_logs", replan_period_s=SUSTAINED_REPLAN_S)
            try:
                rig.start()
                # The loop at a rate this graph sustains, then (from rest again) at the 200 Hz asked for.
                figures["closed_loop"] = _closed_loop(rig)
                rig.retract()
                _set_planner(graph, "replan_period_s", 0.005)
                # Every due correction sent: the rate counted is then the loop's, and every
                # iteration's latency is measured (with the 1 um default, corrections whose aim
                # moved less are skipped).
                _set_planner(graph, "correction_deadband_m", 0.0)
                figures["closed_loop_200hz"] = _closed_loop(rig)
            finally:
                rig.close()
            rt_runs = [_realtime_run(graph, tmp, run) for run in range(1, REALTIME_RUNS + 1)]
            figures["closed_loop_200hz_rt"] = rt_runs[0]
        with RosGraph(tmp_dir=Path(tmp)) as graph2:
            figures["sim_time"] = _rtf(graph2)
    floor = figures["floor_roundtrip"]
    for k in ("closed_loop", "closed_loop_200hz", "closed_loop_200hz_rt"):
        if "e2e_p50_ms" in figures[k]:
            figures[k]["e2e_p50_over_floor_p50"] = figures[k]["e2e_p50_ms"] / floor["p50_ms"]
    normal_met, normal_why = _reach(figures["closed_loop_200hz"])
    rt = figures["closed_loop_200hz_rt"]
    if "skipped" in rt:
        met, why, how = normal_met, normal_why, f"normal scheduling (the real-time run was skipped: {rt['skipped']})"
        runs_met = "skipped"
    else:
        judged = [_reach(r) for r in rt_runs]
        figures["closed_loop_200hz_rt_runs"] = {
            f"run{i}": {k: r[k] for k in ("grid_rate_hz", "periods_lost", "periods_due", "e2e_p50_ms",
                                          "e2e_p99_ms", "tip_pose_rate_hz", "tip_pose_gap_max_ms",
                                          "decision_gap_max_ms", "tip_pose_silences", "failed") if k in r}
                      | {"machine_wake_late_max_ms": r.get("machine_probe", {}).get("wake_late_max_ms", math.nan),
                         "rt_runtime_us_during_run": r.get("rt_runtime_us", {}).get("during_run"),
                         "reach_met": ok}
            for i, (r, (ok, _)) in enumerate(zip(rt_runs, judged), start=1)}
        met = all(ok for ok, _ in judged)
        why = "; ".join(f"run {i}: {w}" for i, (ok, w) in enumerate(judged, start=1) if not ok)
        runs_met = f"{sum(ok for ok, _ in judged)} of {len(judged)}"
        prio = ", ".join(f"{n} {p}" for n, p in sorted(rt.get("priorities", {}).items(), key=lambda kv: -kv[1]))
        how = (f"SCHED_FIFO ({prio}; middleware threads {rt.get('middleware_priority_offset', 0)} above each), "
               f"in each of {len(rt_runs)} bring-ups (closed_loop_200hz_rt, closed_loop_200hz_rt_runs)")
    figures["reach"] = {"closed_loop_200hz_p99_10ms": met, "realtime_runs_met": runs_met, "measured_with": how,
                        "why_not": why, "normal_scheduling_met": normal_met, "normal_scheduling_why_not": normal_why}
    return figures


if __name__ == "__main__":
    if "--echo" in sys.argv:
        sys.exit(_echo_main())
    print(json.dumps(run(), indent=2, default=str))
