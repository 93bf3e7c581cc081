"""needle_core.cpu_latency: the PM QoS request of a real-time node, on a file standing in for the
device and, where this machine allows it, on the kernel's own (whose value reads back)."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from needle_core import cpu_latency
from needle_core.cpu_latency import CPU_LATENCY_DEVICE, held_requests, release_all, request_cpu_latency


def test_a_request_writes_the_latency_as_a_32_bit_integer_and_holds_the_file_until_released(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    before = held_requests()
    got = request_cpu_latency(0, device=device)
    assert got.applied and got.latency_us == 0 and str(device) in got.message
    assert device.read_bytes() == struct.pack("=i", 0)
    assert held_requests() == before + 1
    fd = cpu_latency._held[-1]
    os.fstat(fd)  # open
    release_all()
    assert held_requests() == 0
    with pytest.raises(OSError):
        os.fstat(fd)


def test_a_machine_without_the_device_is_told_what_is_needed_and_nothing_is_held(tmp_path: Path) -> None:
    missing = tmp_path / "no_such_device"
    got = request_cpu_latency(0, device=missing)
    assert not got.applied
    assert got.message.startswith("CPU wake-up latency 0 us not requested (No such file or directory")
    assert str(missing) in got.message and "needs root" in got.message
    assert held_requests() == 0


@pytest.mark.parametrize("bad", [-1, 2**31, True, 1.5, "0"])
def test_a_latency_outside_the_kernels_range_is_refused_naming_the_field_and_the_limit(bad: object) -> None:
    with pytest.raises(ValueError, match=r"latency_us: got .*, expected an integer 0\.\.2000000000 \(µs\)"):
        request_cpu_latency(bad)  # type: ignore[arg-type]


_CHILD = """
import struct, sys
from needle_core.cpu_latency import request_cpu_latency, release_all
read = lambda: struct.unpack("=i", open("/dev/cpu_dma_latency", "rb").read(4))[0]
got = request_cpu_latency(0)
held = read()
release_all()
print(got.applied, held, read())
"""


def test_the_kernel_keeps_the_request_while_it_is_held_and_drops_it_after() -> None:
    """In a child process, on the real device: the kernel's aggregate reads 0 while the request is
    held and goes back above it after (to its default, 2e9 us, unless something else holds one)."""
    if not os.access(CPU_LATENCY_DEVICE, os.R_OK | os.W_OK):
        pytest.skip(f"{CPU_LATENCY_DEVICE} is not readable and writable here")
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=30, check=True)
    applied, held, after = out.stdout.split()
    assert applied == "True" and int(held) == 0
    assert int(after) > 0 or _held_by_others()


def _held_by_others() -> bool:
    """Whether another process holds the device open (then its request may be 0 too)."""
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            if any(os.readlink(f) == str(CPU_LATENCY_DEVICE) for f in fd_dir.iterdir()):
                return True
        except OSError:
            continue
    return False
