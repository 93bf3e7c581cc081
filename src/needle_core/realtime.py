"""Real-time scheduling of a node's threads (Linux ``SCHED_FIFO``).

On a busy machine a control loop waits for the CPU behind whatever else is
runnable: on the rig's 2 cores, five processes of the closed loop at 200 Hz
take about 1.5 cores, and a correction that found both cores taken waited
several milliseconds. A controller manager runs its update loop at a
real-time priority for this reason (ros2_control's ``thread_priority``, 50 by
default, with a warning when the process may not). Every node of the rig takes
``realtime_priority`` (0, the default: the scheduling it was started with; 1..99:
``SCHED_FIFO`` at that priority) and applies it once, when it is built, to every
thread of its process: the executor's, its own and the middleware's. Threads
started later inherit the policy from the thread that starts them.

A ``SCHED_FIFO`` thread runs until it blocks, ahead of every normal one;
Linux keeps 5 % of each second for the others (``kernel.sched_rt_runtime_us``),
so a node stuck in a loop slows the machine but does not lock it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, NamedTuple, Protocol

__all__ = [
    "PRIORITY_MAX",
    "PARAMETER_NAME",
    "PARAMETER_TEXT",
    "SchedulingResult",
    "apply_at_start",
    "priority_problem",
    "set_process_scheduling",
    "thread_policies",
]

PRIORITY_MAX = 99
"""Highest ``SCHED_FIFO`` priority on Linux (``sched_get_priority_max``)."""

PARAMETER_NAME = "realtime_priority"
PARAMETER_TEXT = (f"SCHED_FIFO priority of every thread of this node's process, applied once at start "
                  f"(0: the scheduling it was started with; 1..{PRIORITY_MAX}); needs root, CAP_SYS_NICE "
                  f"or ulimit -r, else a warning and normal scheduling")
"""Every node's parameter (read-only: a start-up choice, as a controller manager's thread priority)."""

_TASKS = Path("/proc/self/task")


class SchedulingResult(NamedTuple):
    """What :func:`set_process_scheduling` did."""

    applied: bool
    priority: int
    threads: int
    message: str


def priority_problem(value: object, *, name: str = "realtime_priority") -> str:
    """'' if ``value`` is an acceptable priority, else the reason (the field, the value, the limit)."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= PRIORITY_MAX:
        return (f"{name}: got {value!r}, expected an integer 0..{PRIORITY_MAX} "
                f"(0: the scheduling the process was started with; 1..{PRIORITY_MAX}: SCHED_FIFO)")
    return ""


def _thread_ids(task_dir: Path) -> list[int]:
    return sorted(int(p.name) for p in task_dir.iterdir() if p.name.isdigit())


def set_process_scheduling(
    priority: int,
    *,
    task_dir: Path = _TASKS,
    setscheduler: Callable[[int, int, os.sched_param], None] = os.sched_setscheduler,
) -> SchedulingResult:
    """Every thread of this process at ``SCHED_FIFO`` ``priority``, or back to ``SCHED_OTHER`` for 0.

    Parameters
    ----------
    priority : int
        0..:data:`PRIORITY_MAX` (checked: ValueError naming the limit).
    task_dir : Path
        The process's threads (``/proc/self/task``).
    setscheduler : callable
        ``os.sched_setscheduler`` (a test passes its own).

    Returns
    -------
    SchedulingResult
        ``applied`` False when the process may not use ``SCHED_FIFO`` (no root,
        ``CAP_SYS_NICE`` or ``ulimit -r``): ``message`` says what is needed (the
        first refusal ends the call; a process refused once is refused for every
        thread). A thread that ends during the call is skipped.
    """
    problem = priority_problem(priority)
    if problem:
        raise ValueError(problem)
    policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
    param = os.sched_param(priority)
    what = f"SCHED_FIFO priority {priority}" if priority > 0 else "SCHED_OTHER"
    done = 0
    for tid in _thread_ids(task_dir):
        try:
            setscheduler(tid, policy, param)
        except ProcessLookupError:
            continue  # the thread ended since the listing
        except PermissionError as exc:
            part = f"; {done} thread(s) changed before the refusal" if done else ""
            return SchedulingResult(False, priority, done, (
                f"realtime_priority {priority} not applied ({exc.strerror or exc}): this process may not "
                f"use SCHED_FIFO (it needs root, CAP_SYS_NICE or `ulimit -r` >= {priority}); "
                f"running with the scheduling it was started with{part}"))
        done += 1
    return SchedulingResult(True, priority, done, f"{what} on all {done} threads of this process")


def thread_policies(pid: int | str = "self", *, proc_root: Path = Path("/proc")) -> dict[int, tuple[int, int]]:
    """Each thread of process ``pid``: (policy, priority), as ``os.sched_getscheduler`` and
    ``os.sched_getparam`` read them. Threads that end during the call are left out."""
    out: dict[int, tuple[int, int]] = {}
    for tid in _thread_ids(proc_root / str(pid) / "task"):
        try:
            out[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
        except ProcessLookupError:
            continue
    return out


class _Logger(Protocol):
    def info(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...


def apply_at_start(priority: int, logger: _Logger) -> SchedulingResult | None:
    """A node's ``realtime_priority`` at start: 0 leaves the scheduling alone (None); else it is
    applied to every thread and the outcome logged (a refusal as a warning: the node runs on)."""
    if priority == 0:
        return None
    result = set_process_scheduling(priority)
    (logger.info if result.applied else logger.warning)(result.message)
    return result
