"""needle_core.realtime: every thread of a process on SCHED_FIFO, or a clear refusal."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from needle_core.realtime import (
    MIDDLEWARE_PRIORITY_OFFSET,
    PRIORITY_MAX,
    apply_at_start,
    middleware_priority,
    priority_problem,
    set_process_scheduling,
    thread_policies,
)


def _tasks(tmp_path: Path, tids: list[int], comms: dict[int, str] | None = None) -> Path:
    for tid in tids:
        (tmp_path / str(tid)).mkdir()
        (tmp_path / str(tid) / "comm").write_text((comms or {}).get(tid, "python") + "\n")
    return tmp_path


@pytest.mark.parametrize("bad", [-1, 100, 2.0, True, "50", None])
def test_a_priority_outside_0_to_99_or_not_an_integer_names_the_field_the_value_and_the_limit(bad: Any) -> None:
    problem = priority_problem(bad)
    assert problem.startswith(f"realtime_priority: got {bad!r}, expected an integer 0..{PRIORITY_MAX}")
    with pytest.raises(ValueError, match="realtime_priority"):
        set_process_scheduling(bad)


@pytest.mark.parametrize("good", [0, 1, 50, 99])
def test_every_integer_from_0_to_99_is_a_priority(good: int) -> None:
    assert priority_problem(good) == ""


def test_every_thread_listed_is_set_and_one_that_ended_is_skipped(tmp_path: Path) -> None:
    calls: list[tuple[int, int, int]] = []

    def setsched(tid: int, policy: int, param: os.sched_param) -> None:
        if tid == 12:
            raise ProcessLookupError(3, "No such process")
        calls.append((tid, policy, param.sched_priority))

    res = set_process_scheduling(40, task_dir=_tasks(tmp_path, [11, 12, 13]), setscheduler=setsched)
    assert calls == [(11, os.SCHED_FIFO, 40), (13, os.SCHED_FIFO, 40)]
    assert res.applied and res.threads == 2 and res.priority == 40
    assert res.message == "SCHED_FIFO priority 40 on all 2 threads of this process"


def test_the_middlewares_threads_go_ten_above_the_rest_and_no_higher_than_99(tmp_path: Path) -> None:
    """Fast DDS's threads (named dds.*) run above the node's own: a delivery does not wait behind
    a callback of the same priority holding the core."""
    comms = {21: "planner", 22: "dds.udp.7410", 23: "dds.shm.7411", 24: "dds.ev.0", 25: "python"}
    calls: list[tuple[int, int]] = []
    res = set_process_scheduling(50, task_dir=_tasks(tmp_path, list(comms), comms),
                                 setscheduler=lambda t, p, s: calls.append((t, s.sched_priority)))
    assert MIDDLEWARE_PRIORITY_OFFSET == 10
    assert calls == [(21, 50), (22, 60), (23, 60), (24, 60), (25, 50)]
    assert res.middleware_threads == 3
    assert res.message == "SCHED_FIFO priority 50 on all 5 threads of this process (3 of the middleware's at 60)"
    assert [middleware_priority(p) for p in (0, 1, 89, 90, 99)] == [0, 11, 99, 99, 99]


def test_a_limit_between_the_node_and_the_middleware_keeps_the_middleware_at_the_nodes(tmp_path: Path) -> None:
    """`ulimit -r 50` and realtime_priority 50: the node runs at 50, its middleware's threads too
    (refused 60), and the message says so; before the offset this process ran at 50 throughout."""
    comms = {41: "planner", 42: "dds.udp.7410"}
    calls: list[tuple[int, int]] = []

    def limit_50(tid: int, policy: int, param: os.sched_param) -> None:
        if param.sched_priority > 50:
            raise PermissionError(1, "Operation not permitted")
        calls.append((tid, param.sched_priority))

    res = set_process_scheduling(50, task_dir=_tasks(tmp_path, list(comms), comms), setscheduler=limit_50)
    assert res.applied and res.threads == 2 and res.middleware_threads == 0
    assert calls == [(41, 50), (42, 50)]
    assert res.message == ("SCHED_FIFO priority 50 on all 2 threads of this process (1 of the middleware's at 50: "
                           "refused 60 (`ulimit -r` < 60))")


def test_a_thread_without_a_name_is_the_nodes_own(tmp_path: Path) -> None:
    """A thread that ended between the listing and the read of its name keeps the node's priority."""
    task_dir = _tasks(tmp_path, [31, 32], {32: "dds.ev.0"})
    (task_dir / "31" / "comm").unlink()
    calls: list[tuple[int, int]] = []
    set_process_scheduling(20, task_dir=task_dir, setscheduler=lambda t, p, s: calls.append((t, s.sched_priority)))
    assert calls == [(31, 20), (32, 30)]


def test_priority_0_puts_every_thread_back_on_normal_scheduling(tmp_path: Path) -> None:
    calls: list[tuple[int, int, int]] = []
    res = set_process_scheduling(0, task_dir=_tasks(tmp_path, [5, 6], {6: "dds.udp.7400"}),
                                 setscheduler=lambda t, p, s: calls.append((t, p, s.sched_priority)))
    assert calls == [(5, os.SCHED_OTHER, 0), (6, os.SCHED_OTHER, 0)] and res.applied


def test_a_process_that_may_not_use_sched_fifo_is_told_what_it_needs(tmp_path: Path) -> None:
    def refuse(tid: int, policy: int, param: os.sched_param) -> None:
        raise PermissionError(1, "Operation not permitted")

    res = set_process_scheduling(20, task_dir=_tasks(tmp_path, [7, 8]), setscheduler=refuse)
    assert not res.applied and res.threads == 0
    assert res.message.startswith("realtime_priority 20 not applied (Operation not permitted)")
    assert "CAP_SYS_NICE" in res.message and "ulimit -r` >= 20" in res.message


class _Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(("info", message))

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))


def test_priority_0_at_start_leaves_the_scheduling_alone() -> None:
    log = _Log()
    before = thread_policies()
    assert apply_at_start(0, log) is None
    assert log.lines == [] and thread_policies() == before


_CHILD = """
import json, os, threading
from needle_core.realtime import set_process_scheduling, thread_policies
stop = threading.Event()
early = [threading.Thread(target=stop.wait) for _ in range(3)]
for t in early: t.start()
res = set_process_scheduling(7)
late = threading.Thread(target=stop.wait); late.start()  # started by a thread already on SCHED_FIFO
pol = thread_policies()
stop.set()
print(json.dumps({"applied": res.applied, "threads": res.threads, "message": res.message,
                  "policies": sorted(set(pol.values())), "n": len(pol)}))
"""


def test_a_real_process_has_every_thread_on_sched_fifo_and_a_later_one_inherits_it() -> None:
    """In a child process (this one keeps its scheduling): its 4 threads are set, a fifth started
    afterwards by one of them inherits the policy. Where the machine refuses SCHED_FIFO, the
    refusal is the answer and no thread changed."""
    import json

    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=30, check=True)
    got = json.loads(out.stdout)
    if got["applied"]:
        assert got["threads"] == 4 and got["n"] == 5
        assert got["policies"] == [[os.SCHED_FIFO, 7]]
    else:
        assert "not applied" in got["message"] and got["policies"] == [[os.SCHED_OTHER, 0]]


def test_the_kernels_rt_limit_is_read_from_its_file_and_none_when_unreadable(tmp_path: Path) -> None:
    from needle_core.realtime import rt_runtime_us

    f = tmp_path / "sched_rt_runtime_us"
    for text, want in (("950000\n", 950000), ("-1\n", -1), ("junk", None)):
        f.write_text(text)
        assert rt_runtime_us(path=f) == want
    assert rt_runtime_us(path=tmp_path / "missing") is None


def test_the_throttling_warning_says_what_the_limit_keeps_back_and_how_to_lift_it() -> None:
    from needle_core.realtime import throttling_warning

    said = throttling_warning(950000)
    assert said.startswith("kernel.sched_rt_runtime_us is 950000: the kernel keeps 50 ms of each 1 s")
    assert "`sysctl kernel.sched_rt_runtime_us=-1`" in said
    # 2 s periods, 0.9 s of them for real-time threads: 1.1 s kept back
    assert "keeps 1100 ms of each 2 s" in throttling_warning(900000, 2_000_000)
    assert throttling_warning(-1) == "" and throttling_warning(None) == ""


def test_the_period_of_the_limit_is_read_and_one_second_when_unreadable(tmp_path: Path) -> None:
    from needle_core.realtime import rt_period_us

    f = tmp_path / "sched_rt_period_us"
    f.write_text("2000000\n")
    assert rt_period_us(path=f) == 2_000_000
    assert rt_period_us(path=tmp_path / "missing") == 1_000_000
