"""The machine's own wake-up latency beside a real-time run: a cyclictest-like probe per CPU.

A real-time loop can only be as punctual as the machine lets its threads wake. rt-tests'
``cyclictest`` measures that on a real-time Linux; this is the same idea in the bench's own
terms, run *during* the loop so that a period the loop lost can be told apart from a moment
the machine itself stalled (on a virtual machine, a virtual CPU the host does not run for a
while: the guest sees its task "running" on it the whole time, and a task woken for it waits).

One probe process per CPU, pinned to it, on ``SCHED_FIFO`` PROBE_PRIORITY (above the loop and
its middleware, as cyclictest's default of 99 is), sleeps to an absolute deadline every
PROBE_PERIOD_S and records how late it woke. Its work is a few microseconds a wake: against
a loop that wakes thousands of times a second it adds a few hundred.

    with WakeProbe() as probe:
        ...                      # the run
    probe.result                 # per CPU: wakes, lateness max / p99 (ms), the stalls over STALL_S

Where ``SCHED_FIFO`` or the affinity is refused, the probe says so in ``result["skipped"]``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from typing import Any

__all__ = ["PROBE_PERIOD_S", "PROBE_PRIORITY", "STALL_S", "WakeProbe", "longest_stall_in", "summarise"]

PROBE_PERIOD_S = 0.004  # between wakes (s): a stall of a loop period (5 ms) or more meets at least one
PROBE_PRIORITY = 90  # SCHED_FIFO: above the loop (50-55) and its middleware threads (60-65)
STALL_S = 0.002  # a wake this late (s) is listed with its time

_PROBE = r"""
import json, os, select, sys, time
cpu, period, prio, stall = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
try:
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
except (OSError, PermissionError) as exc:
    print(json.dumps({"cpu": cpu, "skipped": f"{type(exc).__name__}: {exc}"}), flush=True)
    sys.exit(0)
print(json.dumps({"cpu": cpu, "ready": True}), flush=True)
late, stalls = [], []
deadline = time.monotonic() + period
while True:
    ready, _, _ = select.select([sys.stdin], [], [], max(0.0, deadline - time.monotonic()))
    now = time.monotonic()
    if ready:
        break  # the parent closed stdin: stop
    d = now - deadline
    late.append(d)
    if d >= stall:
        stalls.append((time.time() - d, d))  # wall time of the deadline missed, lateness (s)
    deadline += period
    if deadline <= now:  # asleep past the next deadline too: start the grid again from now
        deadline = now + period
print(json.dumps({"cpu": cpu, "late_s": late, "stalls": stalls}), flush=True)
"""


def summarise(cpu: int, late_s: list[float], stalls: list[tuple[float, float]]) -> dict[str, Any]:
    """One CPU's figures from its wakes' lateness (s) and its stalls (wall time, lateness s)."""
    ordered = sorted(late_s)
    p99 = ordered[min(len(ordered) - 1, math.ceil(0.99 * len(ordered)) - 1)] if ordered else math.nan
    return {
        "cpu": cpu,
        "wakes": len(late_s),
        "late_max_ms": 1000 * ordered[-1] if ordered else math.nan,
        "late_p99_ms": 1000 * p99,
        "stalls": [(t, 1000 * d) for t, d in stalls],
    }


def longest_stall_in(stalls: list[tuple[float, float]], start_s: float, end_s: float) -> float:
    """The longest stall (ms) that overlaps [start_s, end_s] (wall times): a probe's deadline
    at t missed by d covers [t, t + d]. 0.0 if none does."""
    return max((d for t, d in stalls if t <= end_s and t + d / 1000 >= start_s), default=0.0)


class WakeProbe:
    """One probe process per CPU the observer may run on, from ``__enter__`` to ``__exit__``."""

    def __init__(self, *, period_s: float = PROBE_PERIOD_S, priority: int = PROBE_PRIORITY,
                 stall_s: float = STALL_S, cpus: list[int] | None = None) -> None:
        """Raises ValueError naming the argument, its value and the limit."""
        for name, value, ok, limit in (
            ("period_s", period_s, isinstance(period_s, (int, float)) and 0.0005 <= period_s <= 1.0, "0.0005..1 s"),
            ("priority", priority, isinstance(priority, int) and not isinstance(priority, bool) and 1 <= priority <= 99,
             "an integer 1..99 (SCHED_FIFO)"),
            ("stall_s", stall_s, isinstance(stall_s, (int, float)) and 0.0 < stall_s <= 10.0, "0..10 s, above 0"),
        ):
            if not ok:
                raise ValueError(f"{name}: got {value!r}, expected {limit}")
        self.period_s, self.priority, self.stall_s = float(period_s), priority, float(stall_s)
        self.cpus = sorted(os.sched_getaffinity(0)) if cpus is None else cpus
        self._procs: list[subprocess.Popen[str]] = []
        self.result: dict[str, Any] = {}

    def __enter__(self) -> WakeProbe:
        args = [str(self.period_s), str(self.priority), str(self.stall_s)]
        self._procs = [subprocess.Popen([sys.executable, "-c", _PROBE, str(c), *args], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, text=True) for c in self.cpus]
        refused = []
        for p in self._procs:
            first = json.loads(p.stdout.readline() or '{"skipped": "the probe exited at start"}') if p.stdout else {}
            if "skipped" in first:
                refused.append(f"cpu{first.get('cpu', '?')}: {first['skipped']}")
        if refused:
            self.result = {"skipped": "; ".join(refused)}
        return self

    def __exit__(self, *exc: object) -> None:
        per_cpu = []
        for p in self._procs:  # all at once: a closed stdin stops a probe, which then reports
            if p.stdin:
                p.stdin.close()
        for p in self._procs:
            out = p.stdout.read() if p.stdout else ""
            p.wait(timeout=30)
            lines = [json.loads(line) for line in out.splitlines() if line.strip()]
            if lines and "late_s" in lines[-1]:
                last = lines[-1]
                per_cpu.append(summarise(last["cpu"], last["late_s"], [tuple(s) for s in last["stalls"]]))
        if "skipped" in self.result:
            return
        stalls = sorted(s for c in per_cpu for s in c["stalls"])
        self.result = {
            "period_ms": 1000 * self.period_s,
            "priority": self.priority,
            "per_cpu": per_cpu,
            "late_max_ms": max((c["late_max_ms"] for c in per_cpu), default=math.nan),
            "stalls": stalls,  # (wall time of the missed deadline, lateness ms), over all CPUs
        }
