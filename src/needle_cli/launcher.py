"""Bring the rig's graph up: each node its own process, from its installed executable.

There is no ``launch`` package on these machines, so this is the project's own
small launcher. Each node is started from ``<prefix>/lib/<package>/<exe>`` (the
file ``ros2 run`` starts), in its own process group, with a parent-death signal
so that no node outlives the launcher even if the launcher is killed. A node is
*ready* when what it offers is visible on the graph: its services and actions,
its first message, or (for the lifecycle driver) the state ``active``.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from needle_core.realtime import PARAMETER_NAME, PRIORITY_MAX, priority_problem

from .rosclient import GraphError, RigClient, wait_until
from .shm_clean import clean_stale

__all__ = ["NodeSpec", "RunningNode", "Launcher", "graph_spec", "PREFIX", "param_args"]

PREFIX = Path(sys.prefix)
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    ``ready`` is one of ``service:<name>``, ``action:<name>``, ``topic:<name>``,
    ``lifecycle`` (configure then activate, ready when active) or ``node``
    (its name is on the graph).
    """

    name: str
    package: str
    executable: str
    params: Mapping[str, Any] = field(default_factory=dict)
    ready: tuple[str, ...] = ("node",)
    argv: tuple[str, ...] = ()

    def command(self) -> list[str]:
        if self.argv:
            return list(self.argv)
        exe = PREFIX / "lib" / self.package / self.executable
        return [str(exe), "--ros-args", "-r", f"__node:={self.name}", *param_args(self.params)]


def param_args(params: Mapping[str, Any]) -> list[str]:
    out: list[str] = []
    for key, value in params.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        else:
            text = str(value)
        out += ["-p", f"{key}:={text}"]
    return out


DRIVER_REALTIME_PRIORITY = 60
"""The driver's ``SCHED_FIFO`` priority in a launched graph: above the rest of the graph (which
``realtime_priority`` may raise to ros2_control's 50), so that its e-stop, watchdog and step
stream run when it asks, whatever else is busy. On normal scheduling, under a flood of
trajectories that kept both cores busy, the e-stop took effect 74-148 ms after the call in 4 of
20 runs of ``tests/faults/test_estop_load.py`` (bound 50 ms): the driver's main thread, holding
the interpreter, waited for the CPU, and the e-stop thread waited for it (docs/reliability.md)."""


LOOP_PRIORITY_OFFSETS = {"planner": 5, "hardware_sim": 2, "tissue_sim": 2}
"""How far above ``realtime_priority`` the closed loop's nodes start (capped at 99). The loop's
deadline is the planner's: each correction follows a tip pose within the control period. The
simulators make the poses, the planner turns them into corrections; the driver's handling of a
trajectory has its ``lead_s`` (0.3 s) to spare, so it may wait behind them (it keeps its own
``driver_realtime_priority``). Measured with ``bench/bench_graph.py``'s real-time loop (scratch
A/B in alternating bring-ups, docs/reliability.md): this order kept every period of the 200 Hz
grid in 9 of 10 runs; every node at one priority in 3 of 6, and the simulators above the
planner (the rate-monotonic order, their 250 Hz over its 200) in 2 of 4."""


def graph_spec(
    *,
    profile: str,
    backend: str,
    tissue_profile: str | None = None,
    record: str | None = None,
    thrust_model: str | None = None,
    noise_sigma_m: float | None = None,
    seed: int | None = None,
    source_lease_s: float = 0.15,
    liveliness_lease_s: float = 0.05,
    lead_s: float = 0.3,
    realtime_priority: int = 0,
    driver_realtime_priority: int = DRIVER_REALTIME_PRIORITY,
) -> list[NodeSpec]:
    """The rig's nodes in start order. With ``backend='sim'`` the simulated
    hardware and the tissue simulation are included. ``realtime_priority`` > 0
    starts every node of the graph but the driver (and the recorder) on ``SCHED_FIFO``
    at that priority, the loop's nodes :data:`LOOP_PRIORITY_OFFSETS` above it
    (``needle_core.realtime``); ``driver_realtime_priority`` > 0 starts the driver so
    (0: normal scheduling)."""
    for name, value in (("realtime_priority", realtime_priority), ("driver_realtime_priority", driver_realtime_priority)):
        problem = priority_problem(value, name=name)
        if problem:
            raise ValueError(problem)
    specs: list[NodeSpec] = []
    if record:
        needle = PREFIX / "bin" / "needle"
        specs.append(
            NodeSpec(
                name="recorder",
                package="needle_cli",
                executable="needle",
                ready=("node",),
                argv=(str(needle), "record", record, "--node-name", "recorder"),
            )
        )
    if backend == "sim":
        hw: dict[str, Any] = {"profile": profile}
        if thrust_model:
            hw["thrust_model"] = thrust_model
        specs.append(NodeSpec("hardware_sim", "needle_sim", "hardware_sim", hw, ("topic:/needle/joint_states",)))
        ts: dict[str, Any] = {"profile": profile}
        if tissue_profile:
            ts["tissue_profile"] = tissue_profile
        if noise_sigma_m is not None:
            ts["noise_sigma_m"] = noise_sigma_m
        if seed is not None:
            ts["seed"] = seed
        specs.append(NodeSpec("tissue_sim", "needle_sim", "tissue_sim", ts, ("topic:/needle/tip_pose",)))
    # Two watches on the planner. On this host its lifeline (needle_core.lifeline): the kernel
    # closes it the moment the process ends, kill -9 included, and the driver stops the pulses
    # then. Across hosts, or for a planner alive but frozen, the DDS liveliness lease: the
    # planner offers liveliness_lease_s and the driver requests source_lease_s >= it. Fast DDS
    # reports a loss when no assertion came for the lease the *reader* requests; the writer
    # asserts every 2/3 of the lease it *offers* (rmw_fastrtps). 50 ms offered (an assertion
    # every 33 ms) and 150 ms requested: a living planner is taken for dead only if its
    # assertions pause for 117 ms. With both at 40 ms a 13 ms pause was enough, which happened
    # several times per insertion under make bench, and 20 / 60 ms still expired 3 times in
    # make soak's 100 motions. Such an expiry stops the needle in the tissue and the planner
    # re-plans from rest (max_watchdog_resumes); the lifeline, not the lease, meets the 50 ms
    # bound for a killed planner.
    # Chunks go out lead_s ahead: 0.3 s rides out the stalls of a busy 2-core machine.
    specs.append(
        NodeSpec(
            "driver",
            "needle_driver",
            "driver",
            {"profile": profile, "backend": backend, "source_lease_s": source_lease_s, "lead_s": lead_s},
            ("lifecycle",),
        )
    )
    specs.append(
        NodeSpec(
            "planner",
            "needle_planner",
            "planner",
            # A goal waits until its trajectory has every consumer: the driver,
            # and the recorder when recording (a message before a match is lost).
            # Its trajectories start splice_lead_s after they are computed: no earlier than the
            # driver's lead, or a correction (or a stop) would begin inside steps already sent.
            {"profile": profile, "min_trajectory_subscribers": 2 if record else 1, "trajectory_consumer": "driver",
             "liveliness_lease_s": liveliness_lease_s, "splice_lead_s": round(lead_s + 0.05, 6)},
            ("service:/needle/plan", "action:/needle/insert"),
        )
    )
    prio = {s.name: min(realtime_priority + LOOP_PRIORITY_OFFSETS.get(s.name, 0), PRIORITY_MAX) if realtime_priority
            else 0 for s in specs if s.name != "recorder"}
    prio["driver"] = driver_realtime_priority
    return [replace(s, params={**s.params, PARAMETER_NAME: prio[s.name]}) if prio.get(s.name) else s for s in specs]


def _pdeathsig() -> None:
    # Runs in the child between fork and exec: die with the launcher.
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


@dataclass
class RunningNode:
    spec: NodeSpec
    proc: subprocess.Popen[bytes]
    log_path: Path
    started_s: float
    ready_s: float = 0.0

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class Launcher:
    """Starts, watches and stops a graph of node processes."""

    def __init__(
        self,
        specs: Sequence[NodeSpec],
        *,
        log_dir: Path,
        env: Mapping[str, str] | None = None,
        client: RigClient | None = None,
        out: Callable[[str], None] = print,
        ready_timeout_s: float = 30.0,
    ) -> None:
        self.specs = list(specs)
        self.log_dir = log_dir
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault("AMENT_PREFIX_PATH", str(PREFIX))
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        self.env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
        # A killed node's ghost endpoints clear after 2 s instead of 20 s (see the file).
        self.env.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", str(Path(__file__).resolve().parent / "fastdds_rig.xml"))
        self._client = client
        self._own_client = client is None
        self.out = out
        self.ready_timeout_s = ready_timeout_s
        self.nodes: list[RunningNode] = []
        self._starts: dict[str, int] = {}
        self._stop = threading.Event()

    @property
    def client(self) -> RigClient:
        if self._client is None:
            did = self.env.get("ROS_DOMAIN_ID")
            self._client = RigClient("needle_up", domain_id=int(did) if did else None)
        return self._client

    # ------------------------------------------------------------------ start
    def start(self) -> None:
        """Start every node in order and wait until each is ready.

        Raises GraphError naming the node that died or did not become ready;
        everything already started is stopped first.
        """
        self.log_dir.mkdir(parents=True, exist_ok=True)
        # What earlier nodes killed without a goodbye left in /dev/shm: a port left behind holds up
        # the next participant that opens it by up to a second (see needle_cli.shm_clean).
        stale = clean_stale()
        if stale.removed:
            self.out(f"  fastdds shm: {stale.summary()}")
        try:
            for spec in self.specs:
                node = self._spawn(spec)
                self._wait_ready(node)
                node.ready_s = time.monotonic()
                self.out(
                    f"  {spec.name:<13} ready   pid {node.proc.pid:<7} "
                    f"{node.ready_s - node.started_s:5.2f} s   {self._what(spec)}"
                )
        except BaseException:
            self.shutdown()
            raise

    def _what(self, spec: NodeSpec) -> str:
        return ", ".join(r.split(":", 1)[-1] if ":" in r else r for r in spec.ready)

    def _spawn(self, spec: NodeSpec) -> RunningNode:
        log_path = self.log_dir / f"{spec.name}.log"
        # A node started again keeps its earlier run's log as name.1.log, name.2.log, ...
        # (the current run is always name.log), so a restart does not erase the evidence.
        earlier = self._starts.get(spec.name, 0)
        if earlier and log_path.exists():
            log_path.replace(self.log_dir / f"{spec.name}.{earlier}.log")
        self._starts[spec.name] = earlier + 1
        log = open(log_path, "wb")
        proc = subprocess.Popen(
            spec.command(),
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=_pdeathsig,
        )
        log.close()
        node = RunningNode(spec=spec, proc=proc, log_path=log_path, started_s=time.monotonic())
        self.nodes.append(node)
        return node

    def _wait_ready(self, node: RunningNode) -> None:
        client = self.client
        deadline = time.monotonic() + self.ready_timeout_s

        def alive_or_raise() -> None:
            if not node.alive():
                raise GraphError(
                    f"node {node.spec.name} exited with code {node.proc.returncode} during start-up; "
                    f"last lines of {node.log_path}:\n{node.tail()}"
                )

        def remaining() -> float:
            return max(0.1, deadline - time.monotonic())

        for check in node.spec.ready:
            kind, _, arg = check.partition(":")
            if kind == "lifecycle":
                self._bring_up_lifecycle(node, remaining, alive_or_raise)
                continue
            probe, release = self._probe(kind, arg, node.spec.name)

            def ok() -> bool:
                alive_or_raise()
                return probe()

            try:
                wait_until(ok, timeout_s=remaining(), what=f"{node.spec.name}: {check}", interval_s=0.02)
            finally:
                release()

    def _probe(self, kind: str, arg: str, name: str) -> tuple[Callable[[], bool], Callable[[], None]]:
        """A readiness check and what releases it once answered.

        A probe is released at once: a topic probe left subscribed would have this process
        take every message of a 500 Hz simulator topic for the whole session (0.16 of a core
        of the 2 measured in bench_graph), and it is one more reader its publisher pays for.
        """
        client = self.client
        if kind == "service":
            from needle_interfaces.srv import PlanInsertion

            types = {"/needle/plan": PlanInsertion}
            srv = client.node.create_client(types.get(arg, PlanInsertion), arg)
            return (lambda: bool(srv.service_is_ready())), (lambda: client.node.destroy_client(srv))
        if kind == "action":
            from needle_interfaces.action import Insert

            # The action's goal service, as a plain client: rclpy's ActionClient joins the node's
            # waitables before it has its lock, and the client's executor, spinning meanwhile,
            # can read it half-made ("'ActionClient' object has no attribute '_lock'", which
            # ended the launcher client's spin thread once in make soak).
            goals = client.node.create_client(Insert.Impl.SendGoalService, f"{arg}/_action/send_goal")
            return (lambda: bool(goals.service_is_ready())), (lambda: client.node.destroy_client(goals))
        if kind == "topic":
            latest = client.latest(arg)
            return (lambda: latest.count > 0), (lambda: client.node.destroy_subscription(latest.subscription))
        return (lambda: name in client.node_names()), (lambda: None)

    def _bring_up_lifecycle(
        self, node: RunningNode, remaining: Callable[[], float], alive_or_raise: Callable[[], None]
    ) -> None:
        from lifecycle_msgs.srv import GetState

        client = self.client
        name = node.spec.name
        srv = client.node.create_client(GetState, f"/{name}/get_state")

        def ok() -> bool:
            alive_or_raise()
            return bool(srv.service_is_ready())

        wait_until(ok, timeout_s=remaining(), what=f"{name}: lifecycle services")
        for transition, target in (("configure", "inactive"), ("activate", "active")):
            if client.lifecycle_state(name, timeout_s=remaining()) == target:
                continue
            if not client.lifecycle_transition(name, transition, timeout_s=remaining()):
                alive_or_raise()
                # A request resent after 0.3 s without an answer (RigClient.call) finds the
                # transition already made and fails: what counts is the state it left.
                if client.lifecycle_state(name, timeout_s=remaining()) == target:
                    continue
                raise GraphError(f"node {name}: lifecycle {transition} failed; last lines:\n{node.tail()}")
        state = client.lifecycle_state(name, timeout_s=remaining())
        if state != "active":
            raise GraphError(f"node {name}: lifecycle state is {state}, expected active")

    # ---------------------------------------------------------------- monitor
    def request_stop(self, *_: Any) -> None:
        self._stop.set()

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGINT, self.request_stop)
        signal.signal(signal.SIGTERM, self.request_stop)

    def dead(self) -> list[RunningNode]:
        return [n for n in self.nodes if not n.alive()]

    def monitor(self, *, until: Callable[[], bool] | None = None) -> int:
        """Watch the nodes until a stop is requested, ``until()`` is true or one dies.

        Returns 0 on a requested stop, 1 when a node died (named on stdout).
        """
        while not self._stop.is_set():
            dead = self.dead()
            if dead:
                for n in dead:
                    self.out(f"needle up: node {n.spec.name} died (exit code {n.proc.returncode}); see {n.log_path}")
                return 1
            if until is not None and until():
                return 0
            self._stop.wait(0.05)
        return 0

    # --------------------------------------------------------------- shutdown
    def shutdown(self, timeout_s: float = 8.0) -> None:
        """SIGINT every node (last started first), then SIGKILL any that remain."""
        for n in reversed(self.nodes):
            if n.alive():
                try:
                    os.killpg(n.proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for n in reversed(self.nodes):
            try:
                n.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for n in self.nodes:
            try:
                os.killpg(n.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            n.proc.wait()
        if self._own_client and self._client is not None:
            # The nodes' participants are leaving the graph: let them go before this client's
            # writers are destroyed (a Fast DDS deadlock otherwise, see RigClient.close).
            self._client.close(wait_gone=[n.spec.name for n in self.nodes])
            self._client = None
