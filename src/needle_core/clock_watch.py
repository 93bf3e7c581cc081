"""Watching a node's ROS clock against the host's steady clock (ROS-free).

Under ``use_sim_time`` a node's time is whatever ``/clock`` says. A node that
only reads that clock cannot tell a simulator that jumped back or stopped
from one that runs: :class:`ClockWatch` compares it with a steady clock that
neither can move. A node samples both at a fixed steady rate and acts on the
events returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

__all__ = ["ClockEvent", "ClockWatch"]


@dataclass(frozen=True)
class ClockEvent:
    """``kind``: backwards (by ``amount_s``), stalled (for ``amount_s``), resumed (after ``amount_s``)."""

    kind: Literal["backwards", "stalled", "resumed"]
    amount_s: float
    message: str


class ClockWatch:
    """Detects the ROS clock going backwards or standing still.

    Parameters
    ----------
    backward_tolerance_s : float
        A step back larger than this is a jump (smaller ones are jitter).
    stall_after_s : float
        Steady seconds without the ROS clock advancing that make a stall. No
        stall is reported before the clock has advanced once (a node that
        waits for its first /clock message is not stalled).
    """

    def __init__(self, *, backward_tolerance_s: float = 0.01, stall_after_s: float = 0.5) -> None:
        if not (math.isfinite(backward_tolerance_s) and backward_tolerance_s >= 0.0):
            raise ValueError(f"backward_tolerance_s: got {backward_tolerance_s!r}, must be finite and >= 0")
        if not (math.isfinite(stall_after_s) and stall_after_s > 0.0):
            raise ValueError(f"stall_after_s: got {stall_after_s!r}, must be finite and > 0")
        self.backward_tolerance_s = backward_tolerance_s
        self.stall_after_s = stall_after_s
        # (ROS time of the last advance or jump, steady time it happened); None before any sample.
        self._last: tuple[float, float] | None = None
        self._advanced_once = False
        self.stalled = False

    def sample(self, ros_s: float, steady_s: float) -> ClockEvent | None:
        """Record one reading of both clocks; the event it reveals, if any."""
        if self._last is None:
            self._last = (ros_s, steady_s)
            return None
        last_ros_s, since_s = self._last
        if ros_s < last_ros_s - self.backward_tolerance_s:
            self._last = (ros_s, steady_s)
            back = last_ros_s - ros_s
            return ClockEvent("backwards", back, f"clock jumped backwards by {back:.3g} s "
                                                 f"(from {last_ros_s:.6f} s to {ros_s:.6f} s)")
        still = steady_s - since_s
        if ros_s > last_ros_s:
            self._last = (ros_s, steady_s)
            self._advanced_once = True
            if self.stalled:
                self.stalled = False
                return ClockEvent("resumed", still, f"clock resumed after standing still for {still:.3g} s")
            return None
        if self._advanced_once and not self.stalled and still > self.stall_after_s:
            self.stalled = True
            return ClockEvent("stalled", still, f"clock stalled: no advance for {still:.3g} s of steady time "
                                                f"(stall_after_s {self.stall_after_s:g} s) at {ros_s:.6f} s")
        return None
