"""Every node's realtime_priority: all of its threads on SCHED_FIFO, the CPU wake-up latency request
held, a refusal that leaves it running, a bad value that stops it with one line (needle_core.realtime)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState

from needle_core.cpu_latency import CPU_LATENCY_DEVICE
from needle_core.realtime import is_middleware_thread, rt_runtime_us, thread_policies
from rosutil import VENV, NodeProcess, RosGraph, _param_args, ros_env, wait_for

NODES = (("needle_sim", "hardware_sim"), ("needle_sim", "tissue_sim"), ("needle_planner", "planner"),
         ("needle_driver", "driver"))
APPLIED = "SCHED_FIFO priority 15 on all"


def _fifo_permitted() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=10).returncode == 0


def test_each_node_puts_every_thread_of_its_process_on_sched_fifo(ros_graph: RosGraph) -> None:
    """realtime_priority 15 at start: every thread of each of the four nodes is SCHED_FIFO 15
    (those the executors start after the node is built included), the middleware's (Fast DDS's
    dds.* threads) 25, and the node logs it."""
    procs = [ros_graph.spawn(pkg, exe, params={"realtime_priority": 15}) for pkg, exe in NODES]
    permitted = _fifo_permitted()
    said = APPLIED if permitted else "realtime_priority 15 not applied"
    for p in procs:
        wait_for(lambda: said in p.output(), timeout_s=30.0, what=f"{p.name} to report its scheduling")
    # A spinning node has its executor's threads (and the planner its inputs thread) by now.
    wait_for(lambda: all(len(thread_policies(p.pid)) >= 5 for p in procs), timeout_s=10.0, what="threads")
    for p in procs:
        pol = thread_policies(p.pid)
        if permitted:
            mw = {tid for tid in pol if is_middleware_thread(tid, task_dir=Path(f"/proc/{p.pid}/task"))}
            assert mw, (p.name, "no middleware thread found")
            assert {pol[t] for t in mw} == {(os.SCHED_FIFO, 25)}, (p.name, pol)
            assert {pol[t] for t in pol if t not in mw} == {(os.SCHED_FIFO, 15)}, (p.name, pol)
        else:
            assert set(pol.values()) == {(os.SCHED_OTHER, 0)}, (p.name, pol, p.output())
        assert p.alive(), p.output()


def test_each_real_time_node_holds_the_cpu_wake_up_latency_request_while_it_runs(ros_graph: RosGraph) -> None:
    """realtime_priority above 0: each node has /dev/cpu_dma_latency open (its PM QoS request,
    needle_core.cpu_latency) and says so; where the device may not be written, it warns and runs.
    With the kernel's RT throttling on, each warns of it too."""
    procs = [ros_graph.spawn(pkg, exe, params={"realtime_priority": 15}) for pkg, exe in NODES]
    writable = os.access(CPU_LATENCY_DEVICE, os.W_OK)
    said = "CPU wake-up latency 0 us requested" if writable else "CPU wake-up latency 0 us not requested"
    runtime_us = rt_runtime_us()
    throttled = _fifo_permitted() and runtime_us is not None and runtime_us >= 0
    for p in procs:
        wait_for(lambda: said in p.output(), timeout_s=30.0, what=f"{p.name} to report its wake-up latency")
        assert _holds(p.pid, CPU_LATENCY_DEVICE) == writable, (p.name, p.output())
        # RT throttling on: each node says what it costs and how to lift it (logged right after)
        if throttled:
            wait_for(lambda: "kernel.sched_rt_runtime_us is" in p.output(), timeout_s=10.0,
                     what=f"{p.name} to warn of RT throttling")
        else:
            assert "kernel.sched_rt_runtime_us is" not in p.output(), (p.name, p.output())
        assert p.alive(), p.output()


def _holds(pid: int, path: Path) -> bool:
    """Whether process ``pid`` has ``path`` open (its /proc/<pid>/fd links)."""
    fds = Path(f"/proc/{pid}/fd")
    return any(os.readlink(f) == str(path) for f in fds.iterdir() if f.is_symlink())


@pytest.mark.skipif(shutil.which("setpriv") is None or not _fifo_permitted(),
                    reason="needs setpriv and a machine that grants SCHED_FIFO (to take it away)")
def test_a_node_refused_sched_fifo_warns_and_runs_as_usual(ros_graph: RosGraph) -> None:
    """hardware_sim started without CAP_SYS_NICE: a warning naming what it needs, normal
    scheduling on every thread, and its joint states still come."""
    got: list[JointState] = []
    ros_graph.node.create_subscription(JointState, "/needle/joint_states", got.append, 10)
    exe = VENV / "lib" / "needle_sim" / "hardware_sim"
    proc = NodeProcess(name="hardware_sim", env=ros_env(ros_graph.domain_id),
                       argv=["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice", str(exe),
                             "--ros-args", *_param_args({"realtime_priority": 15})],
                       log_path=ros_graph.tmp_dir / "hardware_sim.nonice.log")
    ros_graph.procs.append(proc.start())
    wait_for(lambda: "not applied" in proc.output(), timeout_s=30.0, what="the refusal")
    assert "realtime_priority 15 not applied (Operation not permitted)" in proc.output()
    assert "CAP_SYS_NICE" in proc.output()
    wait_for(lambda: len(got) >= 5, timeout_s=20.0, what="joint states after the refusal")
    assert set(thread_policies(proc.pid).values()) == {(os.SCHED_OTHER, 0)}
    assert proc.alive()


def test_a_bad_realtime_priority_stops_each_node_with_one_line_naming_it(ros_graph: RosGraph) -> None:
    procs = [ros_graph.spawn(pkg, exe, params={"realtime_priority": 100}) for pkg, exe in NODES]
    for p in procs:
        wait_for(lambda: not p.alive(), timeout_s=30.0, what=f"{p.name} to refuse realtime_priority 100")
        out = p.output()
        assert p.proc is not None and p.proc.returncode == 2, (p.name, out)
        assert "realtime_priority" in out and "100" in out and "Max: 99" in out, (p.name, out)
        assert "Traceback" not in out, (p.name, out)
