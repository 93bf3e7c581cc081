"""Message conversions of the driver (pure functions, at the edge).

Incoming ``trajectory_msgs/JointTrajectory`` becomes the core's
:class:`~needle_core.actuation.JointTrajectoryData` unchanged in content (ragged
rows stay ragged, NaN stays NaN) so that validation, not conversion, names
what is wrong. Outgoing chunks, aborts, motor states and diagnostics are built
here from the core's plain types.
"""

from __future__ import annotations

import math
from array import array
from typing import Mapping

import numpy as np

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from needle_core.actuation import JointTrajectoryData
from needle_core.chunking import LINK_PROBE_TRAJECTORY_ID
from needle_interfaces.msg import StepPulseTrain

from .backends import MOTORS, OutgoingChunk
from .core import DriverStatus, MotorReading, StopReport

__all__ = [
    "duration_to_s",
    "time_to_s",
    "s_to_time",
    "trajectory_from_msg",
    "start_from_msg",
    "chunk_to_msg",
    "link_probe_msg",
    "link_answer_from_msg",
    "abort_to_msg",
    "stop_report_from_msg",
    "motor_states_msg",
    "diagnostics_msg",
]


def duration_to_s(d: Duration) -> float:
    return float(d.sec) + 1e-9 * float(d.nanosec)


def time_to_s(t: Time) -> float:
    return float(t.sec) + 1e-9 * float(t.nanosec)


def s_to_time(t_s: float) -> Time:
    """Seconds (>= 0) to builtin_interfaces/Time, nanoseconds rounded to nearest."""
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def trajectory_from_msg(msg: JointTrajectory) -> JointTrajectoryData:
    """The trajectory as received: names, time_from_start (s) and per-point rows."""
    pts = list(msg.points)
    return JointTrajectoryData(
        joint_names=tuple(str(n) for n in msg.joint_names),
        t_s=[duration_to_s(p.time_from_start) for p in pts],
        positions=[list(p.positions) for p in pts],
        velocities=[list(p.velocities) for p in pts],
        accelerations=[list(p.accelerations) for p in pts],
    )


def start_from_msg(msg: JointTrajectory) -> float | None:
    """``header.stamp`` as the requested start (s), None for the zero stamp ("now")."""
    t = time_to_s(msg.header.stamp)
    return t if t > 0.0 else None


def chunk_to_msg(chunk: OutgoingChunk, *, stamp: Time) -> StepPulseTrain:
    m = StepPulseTrain()
    m.header.stamp = stamp
    m.motor = chunk.motor
    m.trajectory_id = int(chunk.trajectory_id)
    m.sequence = int(chunk.sequence)
    m.last = bool(chunk.last)
    m.start_time = s_to_time(chunk.start_time_s)
    # array.array of the message's own element type is taken as is (no per-element check)
    m.step_offsets = array("d", np.ascontiguousarray(chunk.step_offsets_s, dtype=np.float64).tobytes())
    m.directions = array("b", np.ascontiguousarray(chunk.directions, dtype=np.int8).tobytes())
    m.position_before = int(chunk.position_before)
    m.position_after = int(chunk.position_after)
    m.pulse_width = float(chunk.pulse_width_s)
    m.min_pulse_width = float(chunk.rules.min_pulse_width_s)
    m.min_step_spacing = float(chunk.rules.min_step_spacing_s)
    m.dir_setup = float(chunk.rules.dir_setup_s)
    m.dir_hold = float(chunk.rules.dir_hold_s)
    return m


def link_probe_msg(probe: int, *, stamp: Time) -> StepPulseTrain:
    """A link probe (``needle_core.chunking.is_link_probe``): no motor, no steps, trajectory id 0;
    ``sequence`` is its number, which hardware_sim's answer carries back."""
    m = StepPulseTrain()
    m.header.stamp = stamp
    m.trajectory_id = LINK_PROBE_TRAJECTORY_ID
    m.sequence = int(probe)
    return m


def link_answer_from_msg(msg: Header) -> int | None:
    """``/needle/step_link``: the number of the probe answered (``frame_id``), None if it is not one."""
    text = str(msg.frame_id)
    return int(text) if text.isdigit() and len(text) <= 10 else None


def abort_to_msg(at_s: float, trajectory_id: int) -> Header:
    """``/needle/step_abort``: drop steps at or after ``stamp`` of trajectories <= ``int(frame_id)``."""
    return Header(stamp=s_to_time(at_s), frame_id=str(int(trajectory_id)))


def stop_report_from_msg(msg: JointState) -> StopReport:
    """``/needle/step_abort_done`` (hardware_sim's report of one abort) as a StopReport.

    Raises ValueError naming the field when the message does not have one finite
    integer value per motor in ``position`` and ``effort``.
    """
    names = list(msg.name)
    late_net: dict[str, int] = {}
    late: dict[str, int] = {}
    for field_name, values, out in (("position", msg.position, late_net), ("effort", msg.effort, late)):
        if len(values) != len(names):
            raise ValueError(f"{field_name}: {len(values)} values for {len(names)} names")
        for name, v in zip(names, values):
            if name not in MOTORS:
                raise ValueError(f"name: got {name!r}, expected one of {', '.join(MOTORS)}")
            if not math.isfinite(v) or v != round(v):
                raise ValueError(f"{field_name}[{name}]: got {v!r}, expected a whole number of steps")
            out[name] = int(v)
    try:
        trajectory_id = int(msg.header.frame_id)
    except ValueError:
        raise ValueError(f"header.frame_id: got {msg.header.frame_id!r}, expected the trajectory id") from None
    return StopReport(time_to_s(msg.header.stamp), trajectory_id, late_net, late)


def motor_states_msg(readings: Mapping[str, MotorReading], *, stamp: Time) -> JointState:
    """``/needle/motor_states``: steps commanded so far (position) and steps/s (velocity) per motor."""
    js = JointState()
    js.header.stamp = stamp
    js.name = list(MOTORS)
    js.position = [float(readings[m].position_steps) for m in MOTORS]
    js.velocity = [float(readings[m].velocity_steps_per_s) for m in MOTORS]
    return js


def diagnostics_msg(status: DriverStatus, *, stamp: Time, lifecycle_state: str, backend: str,
                    profile: str, limit_policy: str, extra: Mapping[str, str] | None = None) -> DiagnosticArray:
    """One DiagnosticStatus named ``driver`` with the state, the latch and the counters."""
    st = DiagnosticStatus()
    st.name = "driver"
    st.hardware_id = backend
    if status.estop_latched:
        st.level, st.message = DiagnosticStatus.ERROR, "e-stop latched"
    elif status.last_rejection and status.rejected:
        st.level, st.message = DiagnosticStatus.WARN, f"{lifecycle_state}; last rejection: {status.last_rejection}"
    else:
        st.level, st.message = DiagnosticStatus.OK, lifecycle_state
    scale = status.time_scale
    values = [
        ("lifecycle_state", lifecycle_state),
        ("phase", status.phase.value),
        ("estop_latched", str(status.estop_latched).lower()),
        ("trajectories_accepted", str(status.accepted)),
        ("trajectories_rejected", str(status.rejected)),
        ("last_rejection", status.last_rejection),
        ("time_scale", f"{scale:.9g}" if math.isfinite(scale) else str(scale)),
        ("trajectory_id", str(status.trajectory_id)),
        ("chunks_sent", str(status.chunks_sent)),
        ("watchdog_trips", str(status.watchdog_trips)),
        ("late_chunks", str(status.late_chunks)),
        ("backend", backend),
        ("profile", profile),
        ("limit_policy", limit_policy),
    ]
    values += [(f"steps_commanded.{m}", str(n)) for m, n in status.steps_commanded.items()]
    values += list((extra or {}).items())
    st.values = [KeyValue(key=k, value=v) for k, v in values]
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [st]
    return arr
