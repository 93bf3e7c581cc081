"""Message conversions of the hardware simulator (pure functions, at the edge)."""

from __future__ import annotations

from typing import Mapping

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from needle_core.motor_sim import MOTORS, AbortResult, HardwareModel, JointSample, ReceivedChunk
from needle_core.profiles import TimingRules
from needle_interfaces.msg import StageLoad, StepPulseTrain

__all__ = [
    "time_to_s",
    "chunk_from_msg",
    "link_answer_msg",
    "abort_from_msg",
    "load_from_msg",
    "joint_state_msg",
    "fill_joint_state",
    "executed_msg",
    "fill_executed",
    "abort_done_msg",
    "diagnostics_msg",
]


def time_to_s(t: Time) -> float:
    """builtin_interfaces/Time to seconds."""
    return float(t.sec) + 1e-9 * float(t.nanosec)


def chunk_from_msg(msg: StepPulseTrain) -> ReceivedChunk:
    """A StepPulseTrain as the model's ReceivedChunk (times in s)."""
    rules = TimingRules(
        min_pulse_width_s=float(msg.min_pulse_width),
        min_step_spacing_s=float(msg.min_step_spacing),
        dir_setup_s=float(msg.dir_setup),
        dir_hold_s=float(msg.dir_hold),
        source="chunk",
    )
    return ReceivedChunk(
        motor=str(msg.motor),
        trajectory_id=int(msg.trajectory_id),
        sequence=int(msg.sequence),
        last=bool(msg.last),
        start_time_s=time_to_s(msg.start_time),
        step_offsets_s=np.asarray(msg.step_offsets, dtype=np.float64),
        directions=np.asarray(msg.directions, dtype=np.int8),
        position_before=int(msg.position_before),
        position_after=int(msg.position_after),
        pulse_width_s=float(msg.pulse_width),
        rules=rules,
    )


def link_answer_msg(probe: StepPulseTrain) -> Header:
    """``/needle/step_link``: the answer to a link probe (its stamp; its number as ``frame_id``)."""
    return Header(stamp=probe.header.stamp, frame_id=str(int(probe.sequence)))


def abort_from_msg(msg: Header) -> tuple[float, int]:
    """``/needle/step_abort``: (time from which steps are dropped (s), last aborted trajectory id)."""
    return time_to_s(msg.stamp), int(msg.frame_id)


def load_from_msg(msg: StageLoad) -> float:
    """Axial load (N, positive opposes forward motion)."""
    return float(msg.force)


def joint_state_msg(sample: JointSample, *, stamp: Time) -> JointState:
    """Executed joint positions (m, rad) and velocities (m/s, rad/s)."""
    js = JointState()
    js.header.stamp = stamp
    return fill_joint_state(js, sample)


def fill_joint_state(js: JointState, sample: JointSample) -> JointState:
    """Write ``sample`` into ``js`` (names, positions, velocities; the header is left alone); returns ``js``.

    A node publishing at a high rate reuses one message: rclpy serialises it during ``publish``.
    """
    js.name = list(sample.names)
    js.position = sample.position.tolist()
    js.velocity = sample.velocity.tolist()
    return js


def executed_msg(model: HardwareModel, *, stamp: Time) -> JointState:
    """``/needle/motor_states_executed``: steps executed (position), steps/s (velocity), steps lost (effort)."""
    js = JointState()
    js.header.stamp = stamp
    return fill_executed(js, model)


def fill_executed(js: JointState, model: HardwareModel) -> JointState:
    """Write the executed motor state of ``model`` into ``js`` (the header is left alone); returns ``js``."""
    position, velocity, lost = model.executed_state()
    js.name = list(MOTORS)
    js.position = position
    js.velocity = velocity
    js.effort = lost
    return js


def abort_done_msg(at_s: float, trajectory_id: int, result: AbortResult) -> JointState:
    """``/needle/step_abort_done``: how the abort for ``t >= at_s`` (trajectories <= ``trajectory_id``) left the motors.

    ``header``: the abort's own (stamp = the cut, frame_id = the trajectory id), so the
    driver matches the report to its abort. Per motor (``stage``, ``swim``):
    ``position`` the net displacement (steps, sum of directions) of the steps executed at
    or after the cut because the abort arrived late, ``effort`` how many steps that was.
    Both are 0 when the abort arrived in time.
    """
    js = JointState()
    sec, nsec = divmod(int(round(at_s * 1e9)), 1_000_000_000)
    js.header.stamp = Time(sec=sec, nanosec=nsec)
    js.header.frame_id = str(int(trajectory_id))
    js.name = list(MOTORS)
    js.position = [float(v) for v in result.late_net_steps]
    js.effort = [float(v) for v in result.late_by_motor]
    return js


def diagnostics_msg(model: HardwareModel, *, stamp: Time, thrust_model: str, last_violation: str,
                    extra: Mapping[str, str] | None = None) -> DiagnosticArray:
    """One DiagnosticStatus: every violation count, steps received/executed/lost/aborted, the stall."""
    st = DiagnosticStatus()
    st.name = "hardware_sim"
    st.hardware_id = f"{model.profile.stage.driver} + {model.profile.swim.driver}"
    total = model.total_violations
    lost = model.counters("stage").lost
    if total:
        st.level, st.message = DiagnosticStatus.ERROR, f"{total} timing/sequence violation(s)"
    elif lost:
        st.level, st.message = DiagnosticStatus.WARN, f"stage stalled: {lost} step(s) lost"
    else:
        st.level, st.message = DiagnosticStatus.OK, "ok"
    values = [(f"violations.{k}", str(v)) for k, v in model.violations.items()]
    values.append(("violations.total", str(total)))
    for m in MOTORS:
        c = model.counters(m)
        values += [
            (f"{m}.received", str(c.received)),
            (f"{m}.executed", str(c.executed)),
            (f"{m}.position_steps", str(c.executed_position)),
            (f"{m}.lost", str(c.lost)),
            (f"{m}.aborted", str(c.aborted)),
            (f"{m}.pending", str(c.pending)),
            (f"{m}.after_cut", str(c.after_cut)),
        ]
    values += [
        ("stage.load_force_n", f"{model.load_force_n:.6g}"),
        ("stage.thrust_n", f"{model.thrust_n:.6g}"),
        ("stage.thrust_model", thrust_model),
        ("stage.stalled", str(model.stalled).lower()),
        ("last_violation", last_violation),
    ]
    values += list((extra or {}).items())
    st.values = [KeyValue(key=k, value=v) for k, v in values]
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [st]
    return arr
