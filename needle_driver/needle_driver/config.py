"""The driver's configuration, states and results, and its soft travel limits (ROS-free)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Mapping, NamedTuple

import numpy as np

from needle_core.mechanism import BarMechanism
from needle_core.profiles import RigProfile

__all__ = [
    "LIMIT_POLICIES",
    "DriverConfig",
    "DriverPhase",
    "SubmitResult",
    "StopReport",
    "MotorReading",
    "DriverStatus",
    "soft_limits_steps",
]

LIMIT_POLICIES = ("reject", "time_scale")


@dataclass(frozen=True)
class DriverConfig:
    """The driver's parameters, validated once (see the node's parameter descriptors).

    Attributes
    ----------
    profile : str
        Profile name or path (``prototype``).
    backend : str
        ``sim`` | ``daqmx`` | ``gpiod``.
    limit_policy : str
        ``reject`` a trajectory beyond the motors' rate/acceleration, or ``time_scale`` it.
    lead_s : float
        How long before its start a chunk is handed to the backend (s).
    max_steps_per_chunk : int
    chunk_duration_s : float
    watchdog_timeout_s : float
        How long the trajectory topic may have no publisher while a trajectory runs (s).
    start_tolerance : float
        Largest difference between a trajectory's first point and the commanded
        position, per joint (m for insertion, rad for the revolute joints).
    pulse_width_s : float
    motor_state_rate_hz : float
    device : str
        Backend device (``Dev1``, ``/dev/gpiochip0``); empty for the default.
    sample_rate_hz : float
        Sample clock of the daqmx/gpiod waveform.
    source_lease_s : float
        0: the watchdog sees only the publisher count. > 0: the trajectory
        subscription requests DDS liveliness (AUTOMATIC) with this lease, so a
        publisher process that dies without unregistering (kill -9) counts as
        gone once its lease expires; the publisher must offer a lease <= this.
    """

    profile: str = "prototype"
    backend: str = "sim"
    limit_policy: str = "reject"
    lead_s: float = 0.1
    max_steps_per_chunk: int = 200
    chunk_duration_s: float = 0.05
    watchdog_timeout_s: float = 0.02
    start_tolerance: float = 1e-3
    pulse_width_s: float = 2e-5
    motor_state_rate_hz: float = 50.0
    device: str = ""
    sample_rate_hz: float = 100_000.0
    source_lease_s: float = 0.0


class DriverPhase(Enum):
    """What the core is doing."""

    STOPPED = "stopped"   # not streaming (lifecycle inactive)
    IDLE = "idle"         # streaming, no trajectory
    RUNNING = "running"   # chunks left to send or steps still due


class SubmitResult(NamedTuple):
    """The answer to one trajectory."""

    accepted: bool
    message: str
    trajectory_id: int
    time_scale: float
    spliced: bool = False  # accepted as a replacement of the running trajectory


class StopReport(NamedTuple):
    """The hardware's account of one abort: the cut it was asked for and what ran past it.

    Attributes
    ----------
    at_s : float
        The cut (s, node clock), as the abort gave it.
    trajectory_id : int
        The abort's last trajectory id.
    late_net_steps : mapping of motor to int
        Net displacement (steps, sum of directions) of the steps the hardware executed at
        or after the cut because the abort reached it late; 0 for an abort in time.
    late_steps : mapping of motor to int
        How many steps that was.
    """

    at_s: float
    trajectory_id: int
    late_net_steps: Mapping[str, int]
    late_steps: Mapping[str, int]


class MotorReading(NamedTuple):
    """Commanded state of one motor at a time: steps emitted so far and their rate."""

    position_steps: int
    velocity_steps_per_s: float


class DriverStatus(NamedTuple):
    """What the diagnostics report."""

    phase: DriverPhase
    estop_latched: bool
    accepted: int
    rejected: int
    last_rejection: str
    time_scale: float
    trajectory_id: int
    steps_commanded: dict[str, int]
    chunks_sent: int
    watchdog_trips: int
    late_chunks: int = 0


def soft_limits_steps(profile: RigProfile, mechanism: BarMechanism | None) -> dict[str, tuple[int, int]]:
    """Motor travel (steps) inside the profile's joint limits.

    The stage's from the insertion limits. The swim motor's is the widest
    interval of motor steps around zero inside the crank's dead centres whose
    joint angles all stay within the revolute limits (scanned step by step,
    since the mechanism is not linear).
    """
    lo, hi = profile.limits.position_min, profile.limits.position_max
    u = profile.stage.units_per_step
    out = {"stage": (int(math.ceil(lo[0] / u - 1e-9)), int(math.floor(hi[0] / u + 1e-9)))}
    if mechanism is None:
        return {**out, "swim": (0, 0)}
    du = profile.swim.units_per_step
    qlo, qhi = np.asarray(lo[1:]), np.asarray(hi[1:])
    phi_lo, phi_hi = mechanism.motor_angle_limits_rad

    def inside(k: int) -> bool:
        if not phi_lo - 1e-12 <= k * du <= phi_hi + 1e-12:
            return False
        th = np.asarray(mechanism.joint_angles(k * du), dtype=np.float64).reshape(-1)
        return bool(np.all(th >= qlo - 1e-12) and np.all(th <= qhi + 1e-12))

    if not inside(0):
        return {**out, "swim": (0, 0)}
    kmax = 0
    while inside(kmax + 1):
        kmax += 1
    kmin = 0
    while inside(kmin - 1):
        kmin -= 1
    out["swim"] = (kmin, kmax)
    return out
