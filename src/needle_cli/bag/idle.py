"""Wait until a process is idle: every thread asleep and no CPU time used for a
short window (Linux ``/proc``).

A node cannot acknowledge a ``/clock`` tick, and its clock subscription keeps
only the last one, so a replayer that publishes the next tick while the node
is still busy (or not yet scheduled) merges two ticks. Waiting after each
input until the node's process is idle is the acknowledgement the middleware
does not give: a runnable thread shows state ``R`` in ``/proc/<pid>/task/*/stat``,
and the per-thread CPU time in ``schedstat`` (ns) grows while it works.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

__all__ = ["process_busy", "wait_idle"]


def _threads(pid: int) -> list[Path]:
    try:
        return list(Path(f"/proc/{pid}/task").iterdir())
    except FileNotFoundError:
        return []


def process_busy(pid: int) -> tuple[bool, int]:
    """(some thread is running or runnable, CPU time of all threads in ns)."""
    running = False
    cpu_ns = 0
    for task in _threads(pid):
        try:
            stat = (task / "stat").read_text()
            sched = (task / "schedstat").read_text().split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        # the state follows the parenthesised command name, which may hold spaces
        state = stat[stat.rindex(")") + 2]
        running = running or state == "R"
        cpu_ns += int(sched[0])
    return running, cpu_ns


def wait_idle(pid: int, *, window_s: float = 0.002, cap_s: float = 0.05) -> bool:
    """Return when ``pid`` has been idle for ``window_s`` (True), or after ``cap_s`` (False)."""
    gate = threading.Event()
    deadline = time.monotonic() + cap_s
    _, last = process_busy(pid)
    quiet_since = time.monotonic()
    while time.monotonic() < deadline:
        gate.wait(window_s / 2)
        running, cpu = process_busy(pid)
        now = time.monotonic()
        if running or cpu != last:
            last, quiet_since = cpu, now
        elif now - quiet_since >= window_s:
            return True
    return False
