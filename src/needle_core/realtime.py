"""Real-time scheduling of a node's threads (Linux ``SCHED_FIFO``).

On a busy machine a control loop waits for the CPU behind whatever else is
runnable: on the rig's 2 cores, five processes of the closed loop at 200 Hz
take about 1.5 cores, and a correction that found both cores taken waited
several milliseconds. A controller manager runs its update loop at a
real-time priority for this reason (ros2_control's ``thread_priority``, 50 by
default, with a warning when the process may not). Every node of the rig takes
``realtime_priority`` (0, the default: the scheduling it was started with; 1..99:
``SCHED_FIFO`` at that priority) and applies it once, when it is built, to every
thread of its process: the executor's and its own at that priority, the
middleware's :data:`MIDDLEWARE_PRIORITY_OFFSET` above it. Threads started later
inherit the policy from the thread that starts them.

The middleware's threads (Fast DDS names them ``dds.*``: its receive threads,
one per transport, its event thread, its asynchronous writers) only move
messages between processes and the readers' queues (tens of microseconds a
message). At the application's priority a delivery waited for a core behind
whichever callbacks held both: a ``SCHED_FIFO`` thread is not preempted by
another of the same priority, and the driver's splice or a simulator's tick
holds a core for 2-7 ms. Above it, a message reaches its reader's queue when it
is sent (the measurements: docs/reliability.md, "The priorities that made the
reach hold"). A process allowed the node's priority but not the middleware's
(``ulimit -r`` between the two) keeps its middleware's threads at the node's.

A CPU that is idle when a real-time thread is woken for it must first leave its idle state:
on a virtual machine an idle virtual CPU halts, and the host may run it again only
milliseconds later. A node at a real-time priority therefore also asks the kernel to keep
idle CPUs polling (:mod:`needle_core.cpu_latency`, PM QoS) for as long as it runs.

A ``SCHED_FIFO`` thread runs until it blocks, ahead of every normal one;
Linux keeps 5 % of each second for the others (``kernel.sched_rt_runtime_us``),
so a node stuck in a loop slows the machine but does not lock it. The price: when a normal
thread has waited, the kernel gives it that share in one piece, tens of milliseconds in which
no real-time thread runs (measured: docs/reliability.md, "RT throttling"). A node at a
real-time priority warns of it at start (:func:`throttling_warning`); a machine dedicated to
the rig turns it off (``sysctl kernel.sched_rt_runtime_us=-1``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, NamedTuple, Protocol

from needle_core.cpu_latency import request_cpu_latency

__all__ = [
    "MIDDLEWARE_PRIORITY_OFFSET",
    "MIDDLEWARE_THREAD_PREFIX",
    "PRIORITY_MAX",
    "PARAMETER_NAME",
    "PARAMETER_TEXT",
    "RT_PERIOD_FILE",
    "RT_RUNTIME_FILE",
    "SchedulingResult",
    "apply_at_start",
    "is_middleware_thread",
    "middleware_priority",
    "priority_problem",
    "rt_period_us",
    "rt_runtime_us",
    "set_process_scheduling",
    "thread_policies",
    "throttling_warning",
]

PRIORITY_MAX = 99
"""Highest ``SCHED_FIFO`` priority on Linux (``sched_get_priority_max``)."""

MIDDLEWARE_PRIORITY_OFFSET = 10
"""How far above the node's priority its middleware's threads run (capped at :data:`PRIORITY_MAX`)."""

MIDDLEWARE_THREAD_PREFIX = "dds."
"""How the middleware's threads are named (Fast DDS 2.13 on: ``dds.udp.<port>``, ``dds.shm.<port>``,
``dds.ev.<n>``, ``dds.asyn.<n>.<n>``, ...): the kernel's ``comm`` of each thread."""

PARAMETER_NAME = "realtime_priority"
PARAMETER_TEXT = (f"SCHED_FIFO priority of every thread of this node's process (its middleware's "
                  f"{MIDDLEWARE_PRIORITY_OFFSET} above), applied once at start (0: the scheduling it was "
                  f"started with; 1..{PRIORITY_MAX}); needs root, CAP_SYS_NICE or ulimit -r, else a warning "
                  f"and normal scheduling; above 0 the node also holds a CPU wake-up latency of 0 us "
                  f"(/dev/cpu_dma_latency: idle CPUs poll) while it runs")
"""Every node's parameter (read-only: a start-up choice, as a controller manager's thread priority)."""

_TASKS = Path("/proc/self/task")

RT_RUNTIME_FILE = Path("/proc/sys/kernel/sched_rt_runtime_us")
"""Linux's limit on real-time threads: microseconds of each ``sched_rt_period_us`` (1 s) they may
run on a CPU before normal threads get the rest of it (950000 by default; -1: no limit)."""

RT_PERIOD_FILE = Path("/proc/sys/kernel/sched_rt_period_us")
"""The period that limit is counted over (1000000 by default)."""


def _read_int(path: Path) -> int | None:
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def rt_runtime_us(*, path: Path = RT_RUNTIME_FILE) -> int | None:
    """``kernel.sched_rt_runtime_us`` (-1: real-time threads are never throttled), None if unreadable."""
    return _read_int(path)


def rt_period_us(*, path: Path = RT_PERIOD_FILE) -> int:
    """``kernel.sched_rt_period_us``, the period the limit is counted over (1000000 if unreadable)."""
    return _read_int(path) or 1_000_000


def throttling_warning(runtime_us: int | None, period_us: int = 1_000_000) -> str:
    """'' if real-time threads run unthrottled (or the setting is unknown), else what the
    setting costs a real-time loop and how a real-time machine sets it (``period_us``:
    ``kernel.sched_rt_period_us``)."""
    if runtime_us is None or runtime_us < 0:
        return ""
    return (f"kernel.sched_rt_runtime_us is {runtime_us}: the kernel keeps {(period_us - runtime_us) / 1000:g} ms "
            f"of each {period_us / 1e6:g} s for normal threads and can take it from SCHED_FIFO ones in one piece (tens of ms "
            f"without a wake-up; docs/reliability.md, \"RT throttling\"); a machine dedicated to the rig sets "
            f"`sysctl kernel.sched_rt_runtime_us=-1`")


class SchedulingResult(NamedTuple):
    """What :func:`set_process_scheduling` did."""

    applied: bool
    priority: int
    threads: int
    message: str
    middleware_threads: int = 0


def priority_problem(value: object, *, name: str = "realtime_priority") -> str:
    """'' if ``value`` is an acceptable priority, else the reason (the field, the value, the limit)."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= PRIORITY_MAX:
        return (f"{name}: got {value!r}, expected an integer 0..{PRIORITY_MAX} "
                f"(0: the scheduling the process was started with; 1..{PRIORITY_MAX}: SCHED_FIFO)")
    return ""


def _thread_ids(task_dir: Path) -> list[int]:
    return sorted(int(p.name) for p in task_dir.iterdir() if p.name.isdigit())


def is_middleware_thread(tid: int, *, task_dir: Path = _TASKS) -> bool:
    """Whether thread ``tid`` is one of the middleware's (its ``comm`` names it so; False if it ended)."""
    try:
        return (task_dir / str(tid) / "comm").read_text().startswith(MIDDLEWARE_THREAD_PREFIX)
    except OSError:
        return False


def middleware_priority(priority: int) -> int:
    """The priority of the middleware's threads in a process at ``priority`` (0 stays 0)."""
    return 0 if priority == 0 else min(priority + MIDDLEWARE_PRIORITY_OFFSET, PRIORITY_MAX)


def set_process_scheduling(
    priority: int,
    *,
    task_dir: Path = _TASKS,
    setscheduler: Callable[[int, int, os.sched_param], None] = os.sched_setscheduler,
) -> SchedulingResult:
    """Every thread of this process at ``SCHED_FIFO`` ``priority`` (the middleware's at
    :func:`middleware_priority`), or back to ``SCHED_OTHER`` for 0.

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
    param, mw_param = os.sched_param(priority), os.sched_param(middleware_priority(priority))
    what = f"SCHED_FIFO priority {priority}" if priority > 0 else "SCHED_OTHER"
    done = mw = held = 0
    for tid in _thread_ids(task_dir):
        # The middleware's threads: above the node's, else (`ulimit -r` between the two) at it.
        wanted = (mw_param, param) if is_middleware_thread(tid, task_dir=task_dir) and mw_param != param else (param,)
        try:
            got = _first_allowed(tid, policy, wanted, setscheduler)
        except ProcessLookupError:
            continue  # the thread ended since the listing
        except PermissionError as exc:
            part = f"; {done} thread(s) changed before the refusal" if done else ""
            return SchedulingResult(False, priority, done, (
                f"realtime_priority {priority} not applied ({exc.strerror or exc}): this process may not "
                f"use SCHED_FIFO (it needs root, CAP_SYS_NICE or `ulimit -r` >= {priority}); "
                f"running with the scheduling it was started with{part}"))
        if len(wanted) > 1:
            mw += got is mw_param
            held += got is param
        done += 1
    notes = []
    if mw:
        notes.append(f"{mw} of the middleware's at {middleware_priority(priority)}")
    if held:
        notes.append(f"{held} of the middleware's at {priority}: refused {middleware_priority(priority)} "
                     f"(`ulimit -r` < {middleware_priority(priority)})")
    extra = f" ({'; '.join(notes)})" if notes else ""
    return SchedulingResult(True, priority, done, f"{what} on all {done} threads of this process{extra}", mw)


def _first_allowed(tid: int, policy: int, params: tuple[os.sched_param, ...],
                   setscheduler: Callable[[int, int, os.sched_param], None]) -> os.sched_param:
    """Thread ``tid`` at the first of ``params`` the process is allowed; the one set (the last
    one's PermissionError if none is)."""
    for param in params[:-1]:
        try:
            setscheduler(tid, policy, param)
            return param
        except PermissionError:
            continue
    setscheduler(tid, policy, params[-1])
    return params[-1]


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
    applied to every thread, the CPUs' wake-up latency is requested for as long as the process
    runs (:func:`needle_core.cpu_latency.request_cpu_latency`), and both outcomes are logged (a
    refusal as a warning: the node runs on); once on ``SCHED_FIFO``, a warning too while the
    kernel throttles real-time threads (:func:`throttling_warning`)."""
    if priority == 0:
        return None
    result = set_process_scheduling(priority)
    (logger.info if result.applied else logger.warning)(result.message)
    latency = request_cpu_latency()
    (logger.info if latency.applied else logger.warning)(latency.message)
    throttled = throttling_warning(rt_runtime_us(), rt_period_us())
    if throttled and result.applied:
        logger.warning(throttled)
    return result
