"""The reliability tests' harness: the rig's real graph, brought up by the lead's
:class:`needle_cli.launcher.Launcher` on the test's private domain, watched
from the test process.

What the harness adds to ``tests/rosutil.py``:

- :class:`Rig` starts a graph from ``graph_spec`` (or given specs), runs
  ``Launcher.monitor()`` in a thread (so a test sees what the operator would
  see: which node died, the exit code), and gives each node's pid and psutil
  process for kill -9, RSS and CPU;
- :class:`Tap` records every message of a topic with its wall arrival time;
- :class:`StepLedger` rebuilds the step times that are really emitted from
  ``/needle/step_pulses`` chunks and ``/needle/step_abort`` (an abort drops the
  queued steps at or after its stamp of trajectories up to its id), so "when
  did the pulses stop" is measured, not inferred;
- :class:`GoalRun` follows one ``/needle/insert`` goal (feedback, result, times).

All waiting is on conditions with deadlines (``rosutil.wait_for``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Collection, Iterable, Sequence

import psutil

HERE = Path(__file__).resolve().parent
TESTS = HERE.parent
ROOT = TESTS.parent
PEERS = HERE / "peers"
for _p in (str(TESTS), str(ROOT / "src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from rosutil import PYTHON, VENV, RosGraph, ros_env, wait_for  # noqa: E402

__all__ = [
    "PEERS",
    "PYTHON",
    "VENV",
    "TARGET_XY_M",
    "JOINTS",
    "Tap",
    "StepLedger",
    "GoalRun",
    "Rig",
    "exe",
    "with_params",
    "with_remaps",
    "peer_spec",
    "stamp_s",
    "rss_mb",
    "node_param",
    "trajectory_source_qos",
    "planner_param",
    "ros_env",
    "wait_for",
]

TARGET_XY_M = (0.235, 0.002)
"""A reachable target of the prototype profile (tip at x = 0.20 m at zero insertion; the
swim motor reaches |y| <= 2.9 mm there, so the brief's (0.235, 0.003) is just outside)."""
JOINTS = ("insertion", "theta2", "theta3")
NODES = ("hardware_sim", "tissue_sim", "driver", "planner")


MATCH_SETTLE_S = 1.0
_first_matched: dict[int, float] = {}


def _matched_and_settled(entity: Any, matched: Callable[[], bool], *, what: str, timeout_s: float = 10.0) -> None:
    """Wait until ``matched()`` and then until MATCH_SETTLE_S after this entity first matched.

    DDS matches the two ends one at a time: that this side sees the peer does not mean the peer
    sees this side yet, and a volatile reader (or a service) drops what arrives before it does.
    """
    wait_for(matched, timeout_s=timeout_s, what=what)
    t_first = _first_matched.setdefault(id(entity), time.monotonic())
    wait_for(lambda: time.monotonic() >= t_first + MATCH_SETTLE_S, timeout_s=MATCH_SETTLE_S + 1.0,
             what=f"{what}: the match to settle")


def stamp_s(t: Any) -> float:
    """builtin_interfaces Time/Duration -> s."""
    return float(t.sec) + 1e-9 * float(t.nanosec)


def rss_mb(proc: psutil.Process) -> float:
    return proc.memory_info().rss / 1e6


def exe(package: str, executable: str) -> str:
    return str(VENV / "lib" / package / executable)


def with_params(spec: Any, **params: Any) -> Any:
    """The spec with extra ``-p`` parameters (e.g. ``use_sim_time=True``)."""
    return dataclasses.replace(spec, params={**dict(spec.params), **params})


def with_remaps(spec: Any, remaps: Sequence[tuple[str, str]]) -> Any:
    """The spec started with ``-r FROM:=TO`` remaps after its usual arguments."""
    argv = list(spec.command())
    for a, b in remaps:
        argv += ["-r", f"{a}:={b}"]
    return dataclasses.replace(spec, argv=tuple(argv))


def peer_spec(name: str, script: str, *args: str, ready: tuple[str, ...] = ("node",)) -> Any:
    """A fault-injection peer (tests/faults/peers/<script>) as a launcher NodeSpec.

    ``name`` must be the ROS node name the peer creates (readiness is its name on the graph).
    """
    from needle_cli.launcher import NodeSpec

    return NodeSpec(name=name, package="tests", executable=script, ready=ready,
                    argv=(str(PYTHON), str(PEERS / script), *args))


TRAJECTORY_LEASE_S = 0.01
"""Liveliness lease a trajectory source offers. The driver may request one
(``source_lease_s``) and DDS connects only publishers offering a lease no
longer than it, so every test source offers a short one."""


def trajectory_source_qos() -> Any:
    """QoS of a publisher on /needle/joint_trajectory: reliable, AUTOMATIC liveliness, short lease."""
    from rclpy.duration import Duration
    from rclpy.qos import LivelinessPolicy, QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    qos.liveliness = LivelinessPolicy.AUTOMATIC
    qos.liveliness_lease_duration = Duration(seconds=TRAJECTORY_LEASE_S)
    return qos


# ----------------------------------------------------------------------------- taps
class Tap:
    """Every message of one topic, with the wall time it arrived.

    The time is the middleware's reception stamp (system clock, the base of ``time.time()``),
    not the moment this process's executor ran the callback: a busy test process must not be
    taken for a slow graph. ``time.time()`` at the callback where the middleware gives none.
    """

    def __init__(self, node: Any, msg_type: Any, topic: str, *, reliable: bool, depth: int = 2000,
                 stamp_only: bool = False) -> None:
        """``stamp_only``: keep only each message's ``header.stamp``, read from its bytes (a
        benchmark's observer of 8 kB trajectories at 200 Hz need not deserialise them)."""
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        qos = QoSProfile(
            depth=depth,
            history=HistoryPolicy.KEEP_LAST,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        )
        self.topic = topic
        self.items: list[tuple[float, Any]] = []
        self._lock = threading.Lock()
        self._take_lock = threading.Lock()
        self._listeners: list[Callable[[float, Any], None]] = []
        self._stamp_only = stamp_only
        self.sub = node.create_subscription(msg_type, topic, self._put_stamp if stamp_only else self._put, qos,
                                            raw=stamp_only)

    def drain(self) -> int:
        """Take every message queued now; how many. For a tap on a node no executor spins
        (``Rig(polled_taps=...)``): the middleware stamped each on arrival, so the times are
        the same as a callback's, with no executor wake-up per message in this process."""
        sub, put = self.sub, (self._put_stamp if self._stamp_only else self._put)
        n = 0
        with self._take_lock:
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    return n
                put(got[0], got[1])
                n += 1

    def _put_stamp(self, raw: bytes, info: Any) -> None:
        # A header first: after the 4-byte CDR encapsulation, int32 sec and uint32 nanosec.
        sec, nanosec = struct.unpack_from("<iI", raw, 4)
        source_ns = info.get("source_timestamp") if isinstance(info, dict) else None
        self._put(types.SimpleNamespace(header=types.SimpleNamespace(
            stamp=types.SimpleNamespace(sec=sec, nanosec=nanosec)),
            published_s=source_ns * 1e-9 if source_ns else math.nan), info)

    def _put(self, msg: Any, info: Any) -> None:
        received_ns = info.get("received_timestamp") if isinstance(info, dict) else None
        t = received_ns * 1e-9 if received_ns else time.time()
        with self._lock:
            self.items.append((t, msg))
            listeners = list(self._listeners)
        for f in listeners:
            f(t, msg)

    def on_message(self, f: Callable[[float, Any], None]) -> None:
        with self._lock:
            self._listeners.append(f)

    def snapshot(self) -> list[tuple[float, Any]]:
        with self._lock:
            return list(self.items)

    @property
    def count(self) -> int:
        with self._lock:
            return len(self.items)

    def last(self) -> Any:
        with self._lock:
            return self.items[-1][1] if self.items else None

    def since(self, t_wall: float) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.snapshot() if t >= t_wall]


class StepLedger:
    """The steps the simulated hardware is told to emit, after every abort.

    Built from the driver's ``/needle/step_pulses`` chunks and
    ``/needle/step_abort`` headers (stamp: abort time; frame_id: the highest
    trajectory id it applies to). Times are on the driver's clock (s).
    """

    def __init__(self, chunks: Tap, aborts: Tap) -> None:
        self.chunks, self.aborts = chunks, aborts

    def abort_list(self) -> list[tuple[float, int, float]]:
        """(abort time on the node clock, trajectory id, wall arrival) of every abort."""
        out = []
        for t_wall, h in self.aborts.snapshot():
            out.append((stamp_s(h.stamp), int(h.frame_id), t_wall))
        return out

    def effective_steps(self) -> list[tuple[float, str, int]]:
        """(time, motor, direction) of every step not dropped by an abort, sorted."""
        aborts = self.abort_list()
        steps: list[tuple[float, str, int]] = []
        for _, c in self.chunks.snapshot():
            start = stamp_s(c.start_time)
            cut = min((at for at, tid, _ in aborts if tid >= c.trajectory_id), default=math.inf)
            for off, d in zip(c.step_offsets, c.directions):
                t = start + float(off)
                if t < cut:
                    steps.append((t, str(c.motor), int(d)))
        steps.sort()
        return steps

    def last_step_s(self) -> float:
        steps = self.effective_steps()
        return steps[-1][0] if steps else -math.inf

    def steps_after(self, t_s: float) -> int:
        return sum(1 for t, _, _ in self.effective_steps() if t > t_s)

    def last_chunk_start_s(self) -> float:
        snap = self.chunks.snapshot()
        return max((stamp_s(c.start_time) for _, c in snap), default=-math.inf)

    def net_steps(self, motor: str) -> int:
        return sum(d for _, m, d in self.effective_steps() if m == motor)


# ----------------------------------------------------------------------------- goals
@dataclass
class GoalRun:
    """One /needle/insert goal, followed from the test process."""

    target_xy_m: tuple[float, float]
    t_sent: float
    handle: Any = None
    accepted: bool = False
    result_future: Any = None
    feedback: list[tuple[float, Any]] = field(default_factory=list)
    t_result: float = math.nan

    def done(self) -> bool:
        finished = self.result_future is not None and self.result_future.done()
        if finished and math.isnan(self.t_result):
            self.t_result = time.time()
        return finished

    def result(self) -> Any:
        return self.result_future.result().result

    def status(self) -> int:
        return int(self.result_future.result().status)

    def wait(self, timeout_s: float) -> Any:
        wait_for(self.done, timeout_s=timeout_s, what=f"the Insert result for target {self.target_xy_m}")
        if math.isnan(self.t_result):
            self.t_result = time.time()
        return self.result()


def _spin_apart(ros_graph: RosGraph, name: str) -> tuple[Any, Any, threading.Thread]:
    """A node in ``ros_graph``'s context (no parameter services) spun by its own
    single-threaded executor in a daemon thread: (node, executor, thread)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    context = ros_graph.node.context
    node = rclpy.create_node(name, context=context, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin() -> None:
        with contextlib.suppress(ExternalShutdownException):
            executor.spin()

    thread = threading.Thread(target=spin, name=name, daemon=True)
    thread.start()
    return node, executor, thread


# ----------------------------------------------------------------------------- the rig
class Rig:
    """The rig's graph, started by the Launcher on ``ros_graph``'s private domain.

    ``ros_graph.node`` (spun in the background) is the observer: taps of the
    rig's topics are created before the graph starts so that nothing is missed.
    """

    def __init__(
        self,
        ros_graph: RosGraph,
        *,
        specs: Sequence[Any] | None = None,
        profile: str = "prototype",
        log_dir: Path | None = None,
        env_extra: dict[str, str] | None = None,
        ready_timeout_s: float = 40.0,
        taps: bool | Collection[str] = True,
        stamp_only_taps: Collection[str] = (),
        own_tap_node: bool = False,
        polled_taps: Collection[str] = (),
    ) -> None:
        """``own_tap_node``: the taps on a node of their own, spun by its own executor thread
        (a benchmark's observer: rclpy's Python executor rebuilds its wait set from every entity
        of its node at each message, and the graph's node has many). ``polled_taps``: those
        taps on a node no executor spins, drained every ``POLL_S`` by a thread of their own
        and by :meth:`drain_taps` (the 200+ Hz topics a benchmark times: no wake-up per message)."""
        from needle_cli.launcher import Launcher, graph_spec

        self.graph = ros_graph
        self.node = ros_graph.node
        self.specs = list(specs) if specs is not None else graph_spec(profile=profile, backend="sim")
        self.log_dir = log_dir or (ros_graph.tmp_dir / "rig_logs")
        self.lines: list[str] = []
        self.env = ros_env(ros_graph.domain_id, env_extra)
        self.launcher = Launcher(self.specs, log_dir=self.log_dir, env=self.env, out=self.lines.append,
                                 ready_timeout_s=ready_timeout_s)
        self.monitor_code: int | None = None
        self._monitor_thread: threading.Thread | None = None
        self._action_client: Any = None
        self._trigger_clients: dict[str, Any] = {}
        self.taps: dict[str, Tap] = {}
        self._tap_spinner: tuple[Any, Any, threading.Thread] | None = None
        if own_tap_node:
            self._tap_spinner = _spin_apart(ros_graph, f"taps_{os.getpid()}")
        self._polled = set(polled_taps)
        self._poll_node: Any = None
        self._poll_stop = threading.Event()
        self._poll_thread: threading.Thread | None = None
        if self._polled:
            import rclpy

            self._poll_node = rclpy.create_node(f"polled_taps_{os.getpid()}", context=ros_graph.node.context,
                                                start_parameter_services=False)
        if taps:
            self._make_taps(None if taps is True else set(taps), set(stamp_only_taps))
        if self._polled:
            self._poll_thread = threading.Thread(target=self._poll, name="polled_taps", daemon=True)
            self._poll_thread.start()

    POLL_S = 0.02

    def _poll(self) -> None:
        while not self._poll_stop.wait(self.POLL_S):
            self.drain_taps()

    def drain_taps(self) -> None:
        """Take what is queued on the polled taps now (before reading them)."""
        for topic in self._polled:
            tap = self.taps.get(topic)
            if tap is not None:
                tap.drain()

    # --------------------------------------------------------------- topics
    def _make_taps(self, only: set[str] | None = None, stamp_only: Collection[str] = ()) -> None:
        """Tap the rig's topics (``only`` those, if given; the step ledger's two always).

        Every tap is a subscriber its publisher pays for and a callback in this process: a
        benchmark taps only what it measures, so the observer does not load the graph it times.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from needle_interfaces.msg import StepPulseTrain
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Header, String
        from trajectory_msgs.msg import JointTrajectory

        spun = self.node if self._tap_spinner is None else self._tap_spinner[0]
        kinds: dict[str, tuple[Any, bool, int]] = {
            "/needle/step_pulses": (StepPulseTrain, True, 5000),
            "/needle/step_abort": (Header, True, 2000),
            "/needle/driver_events": (String, True, 5000),
            "/needle/joint_trajectory": (JointTrajectory, True, 5000),
            "/needle/motor_states": (JointState, False, 2000),
            "/needle/motor_states_executed": (JointState, False, 2000),
            "/needle/joint_states": (JointState, False, 2000),
            "/needle/tip_pose": (PoseStamped, False, 2000),
            "/diagnostics": (DiagnosticArray, False, 2000),
        }
        if only is not None:
            unknown = only - set(kinds)
            if unknown:
                raise ValueError(f"taps: no such rig topic {sorted(unknown)} (known: {sorted(kinds)})")
            only |= {"/needle/step_pulses", "/needle/step_abort"}
        unknown = self._polled - set(kinds)
        if unknown:
            raise ValueError(f"polled_taps: no such rig topic {sorted(unknown)} (known: {sorted(kinds)})")
        self.taps = {topic: Tap(self._poll_node if topic in self._polled else spun, kind, topic, reliable=reliable,
                                depth=depth, stamp_only=topic in stamp_only)
                     for topic, (kind, reliable, depth) in kinds.items() if only is None or topic in only}
        self.ledger = StepLedger(self.taps["/needle/step_pulses"], self.taps["/needle/step_abort"])

    def tap(self, topic: str) -> Tap:
        return self.taps[topic]

    def events(self, since_wall: float = 0.0) -> list[str]:
        return [m.data for t, m in self.taps["/needle/driver_events"].snapshot() if t >= since_wall]

    # --------------------------------------------------------------- lifecycle
    def start(self) -> "Rig":
        self.launcher.start()
        return self

    def start_monitor(self) -> None:
        def run() -> None:
            self.monitor_code = self.launcher.monitor()

        self._monitor_thread = threading.Thread(target=run, daemon=True)
        self._monitor_thread.start()

    def wait_monitor(self, timeout_s: float) -> int:
        wait_for(lambda: self.monitor_code is not None, timeout_s=timeout_s, what="Launcher.monitor() to return")
        assert self.monitor_code is not None
        return self.monitor_code

    def close(self) -> None:
        self.launcher.request_stop()
        if self._monitor_thread is not None:
            self._monitor_thread.join(timeout=2.0)
        self.launcher.shutdown()
        if self._poll_thread is not None:
            self._poll_stop.set()
            self._poll_thread.join(timeout=2.0)
            self._poll_thread = None
        if self._poll_node is not None:
            self._poll_node.destroy_node()
            self._poll_node = None
        if self._tap_spinner is not None:
            node, executor, thread = self._tap_spinner
            self._tap_spinner = None
            executor.shutdown(timeout_sec=2.0)
            node.destroy_node()
            thread.join(timeout=2.0)

    def __enter__(self) -> "Rig":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --------------------------------------------------------------- processes
    def running(self, name: str) -> Any:
        for n in reversed(self.launcher.nodes):
            if n.spec.name == name:
                return n
        raise KeyError(name)

    def pid(self, name: str) -> int:
        return int(self.running(name).proc.pid)

    def process(self, name: str) -> psutil.Process:
        return psutil.Process(self.pid(name))

    def alive(self) -> dict[str, bool]:
        return {n.spec.name: n.alive() for n in self.launcher.nodes}

    def kill(self, name: str, sig: int = signal.SIGKILL) -> float:
        """Send ``sig`` to the node's process; returns the wall time just before the kill."""
        pid = self.pid(name)
        t = time.time()
        os.kill(pid, sig)
        return t

    def restart(self, name: str) -> Any:
        """Start a (dead) node again from its spec and wait until it is ready, like start() does."""
        old = self.running(name)
        assert not old.alive(), f"{name} is still running"
        # A killed node's endpoints stay on the graph until its DDS lease runs out (2 s with the
        # launcher's profile): a readiness check against that ghost would pass and the first
        # request go nowhere, so the new process starts once the old one is gone from the graph.
        wait_for(lambda: name not in self.node.get_node_names(), timeout_s=25.0,
                 what=f"the killed {name} to leave the ROS graph")
        self.launcher.nodes.remove(old)
        return self.add(old.spec)

    def add(self, spec: Any) -> Any:
        """Start one more process (a peer) under the launcher and wait until it is ready."""
        node = self.launcher._spawn(spec)
        try:
            self.launcher._wait_ready(node)
        except BaseException:
            self.stop_node(spec.name)
            raise
        node.ready_s = time.monotonic()
        return node

    def stop_node(self, name: str, timeout_s: float = 5.0) -> int:
        """SIGINT one process, SIGKILL it if it has not exited after ``timeout_s``; its exit code."""
        n = self.running(name)
        if n.alive():
            os.kill(n.proc.pid, signal.SIGINT)
            try:
                n.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.kill(n.proc.pid, signal.SIGKILL)
        return int(n.proc.wait(timeout=timeout_s))

    def log(self, name: str) -> str:
        try:
            return self.running(name).log_path.read_text(errors="replace")
        except (OSError, KeyError):
            return ""

    def rss(self) -> dict[str, float]:
        """Resident memory of each node (MB)."""
        out = {}
        for n in self.launcher.nodes:
            if n.alive():
                out[n.spec.name] = rss_mb(psutil.Process(n.proc.pid))
        return out

    # --------------------------------------------------------------- operations
    def action_client(self) -> Any:
        if self._action_client is None:
            from needle_cli.rosclient import action_client
            from needle_interfaces.action import Insert

            self._action_client = action_client(self.node, Insert, "/needle/insert")
        _matched_and_settled(self._action_client, self._action_client.server_is_ready,
                             what="the /needle/insert action server", timeout_s=20.0)
        return self._action_client

    def insert(self, target_xy_m: tuple[float, float] = TARGET_XY_M, *, duration_s: float = 3.0,
               closed_loop: bool = True, accept_timeout_s: float = 10.0) -> GoalRun:
        """Send an Insert goal and wait until it is accepted (or refused)."""
        from geometry_msgs.msg import Point
        from needle_interfaces.action import Insert

        ac = self.action_client()
        run = GoalRun(target_xy_m=target_xy_m, t_sent=time.time())
        goal = Insert.Goal(target=Point(x=float(target_xy_m[0]), y=float(target_xy_m[1]), z=0.0),
                           duration=float(duration_s), closed_loop=bool(closed_loop))
        received = self.log("planner").count("insert goal received")
        send = ac.send_goal_async(goal, feedback_callback=lambda fb: run.feedback.append((time.time(), fb.feedback)))
        try:
            wait_for(send.done, timeout_s=accept_timeout_s, what="goal acceptance")
        except TimeoutError as exc:
            # Say which side lost it: the planner logs every goal request it receives.
            arrived = self.log("planner").count("insert goal received") > received
            raise TimeoutError(f"{exc}; the planner {'logged' if arrived else 'did not log'} the request "
                               f"({'the acceptance was lost on the way back' if arrived else 'the request was lost'}); "
                               f"action server ready: {ac.server_is_ready()}") from exc
        run.handle = send.result()
        run.accepted = bool(run.handle.accepted)
        if run.accepted:
            run.result_future = run.handle.get_result_async()

            def stamp(_: Any) -> None:
                if math.isnan(run.t_result):
                    run.t_result = time.time()

            run.result_future.add_done_callback(stamp)
        return run

    def wait_moving(self, run: GoalRun, *, min_steps: int = 300, timeout_s: float = 15.0) -> None:
        """The precondition of a fault test: the insertion is under way (the stage has executed
        ``min_steps`` and the goal is still running). Fails saying what the graph did instead."""

        def moving() -> bool:
            pos = self.executed_positions()
            return pos is not None and pos["stage"] >= min_steps

        give_up = time.monotonic() + timeout_s
        wait_for(lambda: moving() or run.done() or time.monotonic() > give_up, timeout_s=timeout_s + 1.0,
                 what="the needle moving")
        if moving() and not run.done():
            return
        first = self.taps["/needle/joint_trajectory"].snapshot()[:1]
        stamp = f"{first[0][1].header.stamp.sec}.{first[0][1].header.stamp.nanosec:09d}" if first else "none"
        raise AssertionError(
            f"precondition: no insertion under way after {timeout_s:g} s: executed {self.executed_positions()}; goal "
            f"{'ended: ' + repr(run.result().message) if run.done() else 'still running'}; first trajectory "
            f"stamped {stamp} s; driver events {[e[:160] for e in self.events()][:8]}"
        )

    def trigger_client(self, name: str) -> Any:
        """This observer's std_srvs/Trigger client for ``name``, created once and kept.

        A client created at the moment of the call first has to be discovered by the server,
        which on a loaded host takes tens of ms (85 ms measured under the e-stop test's flood)
        before the request is delivered. An operator's e-stop is a client that is already
        connected; tests that time a call create theirs ahead with this.
        """
        from std_srvs.srv import Trigger

        client = self._trigger_clients.get(name)
        if client is None:
            client = self._trigger_clients[name] = self.node.create_client(Trigger, name)
        return client

    def trigger(self, name: str, timeout_s: float = 5.0) -> tuple[bool, str, float]:
        """Call a std_srvs/Trigger service; returns (success, message, wall time of the call)."""
        from std_srvs.srv import Trigger

        client = self.trigger_client(name)
        wait_for(client.service_is_ready, timeout_s=timeout_s, what=f"service {name}")
        t = time.time()
        resp = self.graph.call(client, Trigger.Request(), timeout_s=timeout_s)
        return bool(resp.success), str(resp.message), t

    # --------------------------------------------------------------- motion
    def executed_positions(self) -> dict[str, float] | None:
        msg = self.taps["/needle/motor_states_executed"].last()
        return None if msg is None else dict(zip(msg.name, msg.position))

    def commanded_positions(self) -> dict[str, float] | None:
        msg = self.taps["/needle/motor_states"].last()
        return None if msg is None else dict(zip(msg.name, msg.position))

    def last_motion_wall(self) -> float:
        """Wall arrival time of the last /needle/motor_states_executed message whose positions changed."""
        last_pos: tuple[float, ...] | None = None
        t_change = -math.inf
        for t, m in self.taps["/needle/motor_states_executed"].snapshot():
            pos = tuple(m.position)
            if last_pos is not None and pos != last_pos:
                t_change = t
            last_pos = pos
        return t_change

    def wait_still(self, *, quiet_s: float = 0.4, timeout_s: float = 10.0) -> dict[str, float]:
        """Wait until every step the driver sent is due (on the nodes' clock, wall or sim) and the
        executed motor positions have not changed for ``quiet_s`` (wall)."""
        tap = self.taps["/needle/motor_states_executed"]
        wait_for(lambda: tap.count > 0, timeout_s=timeout_s, what="/needle/motor_states_executed")

        def still() -> bool:
            snap = tap.snapshot()
            node_now_s = stamp_s(snap[-1][1].header.stamp)
            if self.ledger.last_step_s() > node_now_s:
                return False
            return time.time() - max(self.last_motion_wall(), snap[0][0]) >= quiet_s

        wait_for(still, timeout_s=timeout_s, what=f"the motors at rest for {quiet_s} s")
        pos = self.executed_positions()
        assert pos is not None
        return pos

    def publish_trajectory_msg(self, msg: Any) -> None:
        """Publish a JointTrajectory message on /needle/joint_trajectory (reliable), as a planner would."""
        from trajectory_msgs.msg import JointTrajectory

        if not hasattr(self, "_traj_pub"):
            self._traj_pub = self.node.create_publisher(JointTrajectory, "/needle/joint_trajectory",
                                                        trajectory_source_qos())
        _matched_and_settled(self._traj_pub, lambda: self._traj_pub.get_subscription_count() > 0,
                             what="the driver subscribed to /needle/joint_trajectory")
        self._traj_pub.publish(msg)

    def publish_trajectory(self, points: Iterable[tuple[Sequence[float], float]]) -> None:
        """Publish a JointTrajectory (positions, time_from_start s; zero velocities) on /needle/joint_trajectory."""
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory(joint_names=list(JOINTS))
        for q, t in points:
            sec = int(math.floor(t))
            msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q], velocities=[0.0] * len(q),
                                                   time_from_start=Duration(sec=sec, nanosec=int((t - sec) * 1e9))))
        self.publish_trajectory_msg(msg)

    def retract(self, *, duration_s: float = 3.0, timeout_s: float = 12.0) -> None:
        """Drive the needle back to the zero position with one rest-to-rest trajectory to the driver.

        Waits for the motors at rest first and after; raises if the driver refuses it.
        """
        self.wait_still(quiet_s=0.3, timeout_s=timeout_s)
        q = self.commanded_q()
        if max(abs(v) for v in q) < 1e-9:
            return
        t = time.time()
        self.publish_trajectory([(q, 0.0), ([0.0, 0.0, 0.0], duration_s)])

        def answered() -> str:
            for e in self.events(t):
                if e.startswith("accepted") or e.startswith("rejected"):
                    return e
            return ""

        answer = wait_for(answered, timeout_s=5.0, what="the driver's answer to the retraction")
        assert answer.startswith("accepted"), f"driver refused the retraction from {q}: {answer}"
        wait_for(lambda: time.time() > t + duration_s + 0.3, timeout_s=duration_s + 2.0, what="the retraction")
        self.wait_still(quiet_s=0.3, timeout_s=timeout_s)

    def commanded_q(self, profile: str = "prototype") -> list[float]:
        """The driver's commanded joint position (m, rad): /needle/motor_states steps through the
        profile's mechanism, as the driver computes where a new trajectory must start."""
        wait_for(lambda: self.commanded_positions() is not None, timeout_s=5.0, what="/needle/motor_states")
        steps = self.commanded_positions()
        assert steps is not None
        prof, mech = _profile_and_mechanism(profile)
        theta = [float(v) for v in mech.joint_angles(steps["swim"] * prof.swim.units_per_step)]
        return [steps["stage"] * prof.stage.units_per_step, *theta]

    def joint_positions(self) -> list[float]:
        msg = self.taps["/needle/joint_states"].last()
        assert msg is not None, "no /needle/joint_states received"
        pos = dict(zip(msg.name, msg.position))
        return [float(pos[j]) for j in JOINTS]


@functools.lru_cache(maxsize=4)
def _profile_and_mechanism(profile: str) -> tuple[Any, Any]:
    from needle_core.mechanism import BarMechanism
    from needle_core.profiles import load_profile

    prof = load_profile(profile)
    return prof, BarMechanism.from_profile(prof)


# ----------------------------------------------------------------------------- parameters
def node_param(rig: Rig, node: str, name: str, default: Any) -> Any:
    """A live node's parameter value (via /<node>/get_parameters); ``default`` if it has none by that name."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = rig.graph.wait_for_service(GetParameters, f"/{node}/get_parameters", timeout_s=10.0)
    # A client is ready once the service's request reader has matched it; the reply writer may
    # match its reply reader later, and a reply sent before then is lost. Reading is idempotent:
    # the request goes again.
    for attempt in range(3):
        try:
            resp = rig.graph.call(client, GetParameters.Request(names=[name]), timeout_s=3.0)
            break
        except TimeoutError:
            if attempt == 2:
                raise
    if not resp.values or resp.values[0].type == ParameterType.PARAMETER_NOT_SET:
        return default
    return parameter_value_to_python(resp.values[0])


def planner_param(rig: Rig, name: str, default: Any) -> Any:
    return node_param(rig, "planner", name, default)
