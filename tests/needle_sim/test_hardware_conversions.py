"""Round trips across the wire: the driver's chunk -> StepPulseTrain -> the hardware model's chunk,
abort headers, and the hardware's output messages."""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.motor_sim import HardwareModel
from needle_core.profiles import load_profile
from needle_driver.backends import OutgoingChunk
from needle_driver.conversions import abort_to_msg, chunk_to_msg, s_to_time, stop_report_from_msg, time_to_s
from needle_interfaces.msg import StageLoad
from needle_sim.hardware_conversions import (
    abort_done_msg,
    abort_from_msg,
    chunk_from_msg,
    diagnostics_msg,
    executed_msg,
    load_from_msg,
)

PROFILE = load_profile("prototype")


def test_chunk_round_trip_keeps_times_to_the_nanosecond_and_every_field():
    offsets = np.array([0.0, 1.25e-3, 2.5e-3, 1.0 / 3.0])
    out = OutgoingChunk("swim", 7, 3, True, 1797125000.123456789, offsets, np.array([1, 1, -1, -1], dtype=np.int8),
                        12, 12, 2e-5, PROFILE.swim.timing)
    back = chunk_from_msg(chunk_to_msg(out, stamp=s_to_time(5.0)))
    assert (back.motor, back.trajectory_id, back.sequence, back.last) == ("swim", 7, 3, True)
    assert (back.position_before, back.position_after) == (12, 12)
    # float64 seconds near 1.8e9 hold ~0.24 us; the Time message holds the ns the driver rounded to.
    assert abs(back.start_time_s - out.start_time_s) < 1e-6
    np.testing.assert_array_equal(back.step_offsets_s, offsets)
    np.testing.assert_array_equal(back.directions, [1, 1, -1, -1])
    assert back.pulse_width_s == 2e-5
    r = back.rules
    assert (r.min_pulse_width_s, r.min_step_spacing_s, r.dir_setup_s, r.dir_hold_s) == (5e-7, 5e-7, 1e-6, 4e-6)


def test_time_conversion_exact_on_whole_nanoseconds():
    t = s_to_time(12.000000001)
    assert (t.sec, t.nanosec) == (12, 1)
    assert time_to_s(s_to_time(0.5)) == 0.5


def test_abort_header_round_trip():
    at, tid = abort_from_msg(abort_to_msg(101.25, 9))
    assert (at, tid) == (101.25, 9)


def test_load_and_output_messages():
    assert load_from_msg(StageLoad(force=0.94, velocity=0.01)) == 0.94
    hw = HardwareModel(profile=PROFILE, thrust_model="thesis_literal")
    js = executed_msg(hw, stamp=s_to_time(1.0))
    assert list(js.name) == ["stage", "swim"] and list(js.position) == [0.0, 0.0] and list(js.effort) == [0.0, 0.0]
    d = diagnostics_msg(hw, stamp=s_to_time(1.0), thrust_model="thesis_literal", last_violation="")
    kv = {k.key: k.value for k in d.status[0].values}
    assert kv["stage.thrust_n"] == "0.53" and kv["violations.total"] == "0"


def test_reused_joint_state_messages_carry_each_tick():
    # hardware_sim refills one JointState per topic every tick; each fill must carry that tick's values.
    from needle_core.motor_sim import ReceivedChunk
    from needle_sim.hardware_conversions import fill_executed, fill_joint_state, joint_state_msg
    from sensor_msgs.msg import JointState

    hw = HardwareModel(profile=PROFILE)
    offsets = np.arange(20) * 1e-3
    hw.receive(ReceivedChunk("stage", 1, 0, False, 1.0, offsets, np.ones(20, dtype=np.int8), 0, 20, 2e-5,
                             PROFILE.stage.timing), now_s=0.9)
    joints, executed = JointState(), JointState()
    for now, n in ((1.0095, 10), (1.05, 20)):
        hw.advance(now)
        fill_joint_state(joints, hw.joint_sample())
        fill_executed(executed, hw)
        assert list(joints.name) == ["insertion", "theta2", "theta3"]
        assert list(joints.position) == [n * 1e-5, 0.0, 0.0]
        v = 10 / 0.02 if n == 10 else 0.0  # ten steps in the last 20 ms, then none
        assert joints.velocity[0] == pytest.approx(v * 1e-5, abs=1e-15)
        assert list(executed.name) == ["stage", "swim"] and list(executed.position) == [float(n), 0.0]
        assert list(executed.velocity) == [v, 0.0] and list(executed.effort) == [0.0, 0.0]
        assert joints == joint_state_msg(hw.joint_sample(), stamp=joints.header.stamp)
        assert executed == executed_msg(hw, stamp=executed.header.stamp)


def test_a_late_abort_report_reaches_the_driver_as_the_steps_past_the_cut():
    # The hardware ran stage steps 1.000 .. 1.006 s (+1 each) and swim steps at 1.0045 (-1)
    # and 1.0055 (-1) before the abort for t >= 1.004 arrived: 3 stage and 2 swim steps past it.
    hw = HardwareModel(profile=PROFILE)
    stage = OutgoingChunk("stage", 5, 0, False, 1.0, np.arange(10) * 1e-3, np.ones(10, dtype=np.int8), 0, 10,
                          2e-5, PROFILE.stage.timing)
    swim = OutgoingChunk("swim", 5, 0, False, 1.0045, np.array([0.0, 1e-3]), np.array([-1, -1], dtype=np.int8),
                         0, -2, 2e-5, PROFILE.swim.timing)
    for c in (stage, swim):
        assert hw.receive(chunk_from_msg(chunk_to_msg(c, stamp=s_to_time(0.0))), now_s=0.0) == []
    hw.advance(1.0065)
    at_s, tid = abort_from_msg(abort_to_msg(1.004, 5))
    report = stop_report_from_msg(abort_done_msg(at_s, tid, hw.abort(at_s=at_s, trajectory_id=tid)))
    assert report.trajectory_id == 5 and abs(report.at_s - 1.004) < 1e-9
    assert dict(report.late_net_steps) == {"stage": 3, "swim": -2}
    assert dict(report.late_steps) == {"stage": 3, "swim": 2}


def test_a_malformed_stop_report_names_its_field():
    msg = abort_done_msg(1.0, 2, HardwareModel(profile=PROFILE).abort(at_s=1.0, trajectory_id=2))
    msg.effort = [0.5, 0.0]
    with pytest.raises(ValueError, match=r"effort\[stage\]: got 0.5"):
        stop_report_from_msg(msg)
    msg.effort = [0.0]
    with pytest.raises(ValueError, match="effort: 1 values for 2 names"):
        stop_report_from_msg(msg)
