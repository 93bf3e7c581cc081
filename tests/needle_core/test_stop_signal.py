"""quiet_sigint: a SIGINT no longer raises KeyboardInterrupt (rclpy's handler does the stop)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"

CHILD = """
import os, signal, sys, time
sys.path.insert(0, {src!r})
from needle_core.stop_signal import quiet_sigint
quiet_sigint()
os.kill(os.getpid(), signal.SIGINT)
x = 0
for i in range(200000):  # bytecodes at which a KeyboardInterrupt would have been raised
    x += i
print("still running", x)
"""


def test_a_sigint_after_quiet_sigint_raises_nothing() -> None:
    out = subprocess.run([sys.executable, "-c", CHILD.format(src=str(SRC))], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 0, out.stderr
    assert "still running" in out.stdout and "KeyboardInterrupt" not in out.stderr


def test_without_it_the_same_sigint_raises_keyboardinterrupt() -> None:
    child = CHILD.format(src=str(SRC)).replace("quiet_sigint()\n", "")
    out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=30)
    assert out.returncode != 0 and "KeyboardInterrupt" in out.stderr
