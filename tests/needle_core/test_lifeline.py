"""Lifelines: a watcher hears at once of a process that ends, killed or not (Linux abstract sockets)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from needle_core.lifeline import SUPPORTED, Lifeline, LifelineWatch, lifeline_name, sender_process_key

pytestmark = pytest.mark.skipif(not SUPPORTED, reason="abstract Unix sockets are Linux-only")

SRC = Path(__file__).resolve().parents[2] / "src"
CHILD = """
import signal, sys
sys.path.insert(0, sys.argv[2])
from needle_core.lifeline import Lifeline
line = Lifeline(sys.argv[1])
print("up" if line.up else line.problem, flush=True)
signal.pause()  # holds the lifeline until the test kills this process
"""


def _unique() -> str:
    return f"needle-lifeline-test/{uuid.uuid4().hex[:12]}"


class _Closed:
    def __init__(self) -> None:
        self.names: list[str] = []
        self.at: list[float] = []
        self.event = threading.Event()

    def __call__(self, name: str) -> None:
        self.names.append(name)
        self.at.append(time.monotonic())
        self.event.set()


def test_the_name_carries_domain_and_the_low_16_bits_of_the_process_id() -> None:
    assert lifeline_name(0x3CD1, domain_id=42) == "needle-lifeline/42/pid-3cd1"
    assert lifeline_name(0x12_3CD1, domain_id=7) == "needle-lifeline/7/pid-3cd1"


def test_the_process_key_is_read_from_a_fast_dds_gid() -> None:
    # A GID as rclpy gave it for a publisher of process 15569 (0x3cd1): vendor 01.0f, host
    # 78.fd, then the process id's low 16 bits little-endian, then the rest of the prefix and entity.
    gid = bytes.fromhex("010f78fdd13cfd980000000000001303")
    assert sender_process_key(gid) == 15569
    assert sender_process_key(bytes.fromhex("0110" + "00" * 14)) is None  # another vendor's GUID
    assert sender_process_key(b"") is None


def test_a_killed_process_is_seen_at_once() -> None:
    name = _unique()
    child = subprocess.Popen([sys.executable, "-c", CHILD, name, str(SRC)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "up"
        closed = _Closed()
        watch = LifelineWatch(closed)
        assert watch.watch(name) == "" and watch.watching(name)
        assert watch.watch(name) == ""  # already watched: no second connection
        t_kill = time.monotonic()
        os.kill(child.pid, signal.SIGKILL)
        assert closed.event.wait(5.0), "the watcher never heard of the kill"
        print(f"lifeline: kill -9 seen after {(closed.at[0] - t_kill) * 1e3:.2f} ms")
        assert closed.names == [name] and not watch.watching(name)
        watch.close()
    finally:
        child.kill()
        child.wait()


def test_a_normal_close_is_seen_and_a_taken_name_is_refused_with_its_reason() -> None:
    name = _unique()
    line = Lifeline(name)
    assert line.up and line.problem == ""
    again = Lifeline(name)
    assert not again.up and name in again.problem and "in use" in again.problem
    closed = _Closed()
    watch = LifelineWatch(closed)
    assert watch.watch(name) == ""
    line.close()
    assert closed.event.wait(5.0) and closed.names == [name]
    # The name is free again once its holder closed it.
    third = Lifeline(name)
    assert third.up
    third.close()
    watch.close()


def test_watching_a_lifeline_nobody_holds_says_why() -> None:
    watch = LifelineWatch(_Closed())
    name = _unique()
    problem = watch.watch(name)
    assert name in problem and "refused" in problem.lower()
    assert not watch.watching(name)
    watch.close()
