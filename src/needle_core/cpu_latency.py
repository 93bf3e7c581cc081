"""The CPU wake-up latency a real-time node asks the kernel for (Linux PM QoS, ``/dev/cpu_dma_latency``).

``SCHED_FIFO`` decides which thread runs when a CPU is free. How soon an idle CPU starts
running a thread woken for it is another matter: an idle CPU sleeps in an idle state, and
leaving it takes its exit latency. On bare metal that is tens to hundreds of microseconds
for the deep C-states; on a virtual machine an idle virtual CPU halts, the host takes it off
its core, and it runs again when the host schedules it: milliseconds on a shared host. In the
bench's real-time 200 Hz loop, a probe pinned to each CPU at ``SCHED_FIFO`` 90
(bench/wake_probe.py) woke milliseconds late now and then, and each such stall cost the loop
its periods (docs/reliability.md, "The machine's own wake-ups").

Linux's answer is the PM QoS request of ``/dev/cpu_dma_latency``: a process that writes a
latency (a 32-bit integer, microseconds) and keeps the file open keeps every CPU out of idle
states slower to leave than that; closing it (or the process ending, a kill -9 included)
withdraws the request, and the kernel keeps the least of the open requests. With 0 an idle
CPU polls instead of halting. This is what rt-tests' ``cyclictest`` does while it measures,
and what real-time setups do for their control loop. It costs power: an idle CPU spins. A node
with ``realtime_priority`` above 0 asks for :data:`REALTIME_CPU_LATENCY_US` at start
(:func:`needle_core.realtime.apply_at_start`) and holds it until it exits.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import NamedTuple

__all__ = ["CPU_LATENCY_DEVICE", "REALTIME_CPU_LATENCY_US", "LatencyRequest", "held_requests",
           "release_all", "request_cpu_latency"]

CPU_LATENCY_DEVICE = Path("/dev/cpu_dma_latency")
"""The kernel's PM QoS file for the CPUs' wake-up latency."""

REALTIME_CPU_LATENCY_US = 0
"""What a real-time node asks for: no idle state that takes any time to leave (an idle CPU polls)."""

_LATENCY_MAX_US = 2_000_000_000  # the request is a signed 32-bit integer


class LatencyRequest(NamedTuple):
    """What :func:`request_cpu_latency` did."""

    applied: bool
    latency_us: int
    message: str


_held: list[int] = []  # the open file descriptors: each one is a request in force


def request_cpu_latency(latency_us: int = REALTIME_CPU_LATENCY_US, *,
                        device: Path = CPU_LATENCY_DEVICE) -> LatencyRequest:
    """Ask that no CPU take longer than ``latency_us`` (µs) to wake; held until :func:`release_all`
    or the process's end. A machine that refuses (no such file, not permitted) is told in the
    result's message and nothing changes.

    Raises
    ------
    ValueError
        ``latency_us`` not an integer in 0..2e9 (naming the field, the value and the limit).
    """
    if isinstance(latency_us, bool) or not isinstance(latency_us, int) or not 0 <= latency_us <= _LATENCY_MAX_US:
        raise ValueError(f"latency_us: got {latency_us!r}, expected an integer 0..{_LATENCY_MAX_US} (µs)")
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return LatencyRequest(False, latency_us, (
            f"CPU wake-up latency {latency_us} us not requested ({exc.strerror or exc}: {device}): idle CPUs "
            f"may take their idle states' exit latency to wake (milliseconds on a virtual machine); it "
            f"needs root or write access to {device}"))
    try:
        os.write(fd, struct.pack("=i", latency_us))
    except OSError as exc:
        os.close(fd)
        return LatencyRequest(False, latency_us, f"CPU wake-up latency {latency_us} us not requested "
                                                 f"({exc.strerror or exc}: writing {device})")
    _held.append(fd)
    return LatencyRequest(True, latency_us, f"CPU wake-up latency {latency_us} us requested ({device}, PM QoS) "
                                            f"while this process runs: idle CPUs poll instead of sleeping")


def held_requests() -> int:
    """How many requests this process holds."""
    return len(_held)


def release_all() -> None:
    """Withdraw every request this process holds (the process's end does it too)."""
    while _held:
        os.close(_held.pop())
