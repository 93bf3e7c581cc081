"""The simulated step/dir hardware: timing checks, execution, stalls, mechanism and abort.

Expected numbers are closed forms from the profile (prototype: 10 um per stage
step, 1.8 deg per swim step, crank radius = moment arm so theta2 = G atan(sin phi)
with the profile's calibration gain G, theta3 = 2 theta2) and the LinuxCNC 20 us
rules of the stage's driver.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from needle_core.motor_sim import HardwareModel, ReceivedChunk, stage_thrust_n
from needle_core.profiles import load_profile

PROFILE = load_profile("prototype")
GAIN = PROFILE.mechanism.calibration_gain
# The mechanism test without slack; the backlash test sets its own.
NO_SLACK = replace(PROFILE, mechanism=replace(PROFILE.mechanism, backlash_rad=0.0))
PW = 2e-5


def chunk(motor="stage", *, tid=1, seq=0, start=1.0, offsets=(0.0,), dirs=None, before=0, pw=PW, last=False,
          rules=None):
    off = np.asarray(offsets, dtype=np.float64)
    d = np.ones(off.size, dtype=np.int8) if dirs is None else np.asarray(dirs, dtype=np.int8)
    prof = PROFILE.stage if motor == "stage" else PROFILE.swim
    return ReceivedChunk(motor, tid, seq, last, start, off, d, before, before + int(d.astype(int).sum()), pw,
                         rules or prof.timing)


def test_steps_execute_as_their_times_pass():
    hw = HardwareModel(profile=PROFILE)
    assert hw.receive(chunk(offsets=np.arange(5) * 1e-3), now_s=0.9) == []
    hw.advance(1.0021)
    assert hw.counters("stage").executed_position == 3
    hw.advance(1.01)
    c = hw.counters("stage")
    assert (c.executed_position, c.executed, c.lost, c.pending, c.received) == (5, 5, 0, 0, 5)
    assert hw.total_violations == 0


def test_close_steps_and_short_pulses_are_counted():
    hw = HardwareModel(profile=PROFILE)
    # 30 us apart: pulse 20 us + low 20 us = 40 us needed; 4 close pairs; pulse 10 us < 20 us once.
    found = hw.receive(chunk(offsets=np.arange(5) * 30e-6, pw=1e-5), now_s=0.0)
    kinds = [v.kind for v in found]
    assert kinds.count("pulse_too_short") == 1
    hw2 = HardwareModel(profile=PROFILE)
    found2 = hw2.receive(chunk(offsets=np.arange(5) * 30e-6), now_s=0.0)
    assert [v.kind for v in found2] == ["steps_too_close"] * 4
    assert "below the limit 40.000 us" in found2[0].message
    assert hw2.violations["steps_too_close"] == 4


def test_direction_change_across_a_chunk_boundary_is_checked():
    hw = HardwareModel(profile=PROFILE)
    assert hw.receive(chunk(seq=0, offsets=[0.0], dirs=[1]), now_s=0.0) == []
    # Reversal 50 us later: low 30 us, DIR switched at its midpoint leaves 15 us < 20 us of hold and of setup.
    found = hw.receive(chunk(seq=1, start=1.00005, offsets=[0.0], dirs=[-1], before=1), now_s=0.0)
    assert sorted(v.kind for v in found) == ["dir_hold", "dir_setup"]
    # 100 us later: 40 us each side of the midpoint, fine.
    hw2 = HardwareModel(profile=PROFILE)
    hw2.receive(chunk(seq=0, offsets=[0.0], dirs=[1]), now_s=0.0)
    assert hw2.receive(chunk(seq=1, start=1.0001, offsets=[0.0], dirs=[-1], before=1), now_s=0.0) == []


def test_deadline_miss_sequence_gap_and_position_mismatch():
    hw = HardwareModel(profile=PROFILE)
    late = hw.receive(chunk(start=1.0, offsets=[0.0, 1e-3]), now_s=1.0005)
    assert [v.kind for v in late] == ["deadline_miss"]
    assert "0.500 ms after its first step was due" in late[0].message
    gap = hw.receive(chunk(seq=2, start=1.01, before=2), now_s=1.0)
    assert [v.kind for v in gap] == ["sequence_gap"]
    jump = hw.receive(chunk(seq=3, start=1.02, before=7), now_s=1.0)
    assert [v.kind for v in jump] == ["position_mismatch"]
    assert "left stage at 3" in jump[0].message
    new_traj = hw.receive(chunk(tid=2, seq=1, start=1.03, before=4), now_s=1.0)  # the hardware counts what it got
    assert [v.kind for v in new_traj] == ["sequence_gap"]
    old = hw.receive(chunk(tid=1, seq=4, start=1.04, before=5), now_s=1.0)
    assert "older than the running 2" in old[0].message
    assert hw.total_violations == 5


def test_weaker_rules_in_a_chunk_are_reported():
    weak = replace(PROFILE.stage.timing, min_step_spacing_s=1e-6)
    found = HardwareModel(profile=PROFILE).receive(chunk(rules=weak), now_s=0.0)
    assert [v.kind for v in found] == ["rules_mismatch"]


def test_thrust_models():
    # F = 2 pi eta T / lead = 2 pi 0.3 0.53 / 0.002
    assert stage_thrust_n(PROFILE.stage, "torque") == pytest.approx(2 * math.pi * 0.3 * 0.53 / 0.002)
    assert stage_thrust_n(PROFILE.stage, "thesis_literal") == 0.53


def test_stall_loses_forward_steps_only_above_thrust():
    hw = HardwareModel(profile=PROFILE, thrust_model="thesis_literal")
    hw.set_load(0.94)  # Ch 5.3's post-puncture cutting force against 0.53 N
    hw.receive(chunk(offsets=np.arange(4) * 1e-3, dirs=[1, 1, -1, 1]), now_s=0.0)
    hw.advance(2.0)
    c = hw.counters("stage")
    assert (c.executed_position, c.lost, c.executed) == (-1, 3, 1)
    assert hw.stalled
    torque = HardwareModel(profile=PROFILE)  # ~500 N thrust: no stall at 0.94 N
    torque.set_load(0.94)
    torque.receive(chunk(offsets=np.arange(4) * 1e-3), now_s=0.0)
    torque.advance(2.0)
    assert (torque.counters("stage").executed_position, torque.counters("stage").lost) == (4, 0)


def test_joint_state_through_the_mechanism():
    hw = HardwareModel(profile=NO_SLACK)
    hw.receive(chunk(offsets=np.arange(100) * 1e-3), now_s=0.0)
    hw.receive(chunk("swim", offsets=np.arange(5) * 5e-3), now_s=0.0)
    hw.advance(1.2)
    s = hw.joint_sample()
    phi = 5 * math.radians(1.8)
    th2 = GAIN * math.atan(math.sin(phi))
    assert s.names == ("insertion", "theta2", "theta3")
    np.testing.assert_allclose(s.position, [100 * 1e-5, th2, 2 * th2], rtol=0, atol=1e-12)


def test_profile_backlash_swallows_the_first_half_band():
    # 0.707 rad of fitted slack, centred at start: 11 steps (0.346 rad) do not reach 0.354 rad.
    hw = HardwareModel(profile=PROFILE)
    hw.receive(chunk("swim", offsets=np.arange(11) * 5e-3), now_s=0.0)
    hw.advance(1.1)
    assert hw.joint_sample().position[1] == 0.0
    hw.receive(chunk("swim", seq=1, start=1.2, offsets=np.arange(2) * 5e-3, before=11), now_s=1.1)
    hw.advance(1.3)
    expected = GAIN * math.atan(math.sin(13 * math.radians(1.8) - 0.5 * PROFILE.mechanism.backlash_rad))
    assert hw.joint_sample().position[1] == pytest.approx(expected, abs=1e-12)


def test_velocity_from_the_executed_step_rate():
    hw = HardwareModel(profile=PROFILE)
    hw.receive(chunk(offsets=np.arange(100) * 1e-3), now_s=0.0)  # 1000 steps/s
    hw.advance(1.0505)
    assert hw.motor_rate_steps_per_s("stage") == pytest.approx(1000.0, rel=0.06)
    assert hw.joint_sample().velocity[0] == pytest.approx(1000.0 * 1e-5, rel=0.06)


def test_backlash_holds_the_output_on_reversal():
    prof = replace(PROFILE, mechanism=replace(PROFILE.mechanism, backlash_rad=0.1))
    hw = HardwareModel(profile=prof)
    step = math.radians(1.8)
    hw.receive(chunk("swim", offsets=np.arange(5) * 5e-3), now_s=0.0)
    hw.advance(1.1)
    th_fwd = hw.joint_sample().position[1]
    # Centred slack at start: the output lags the motor by half the band once engaged.
    assert th_fwd == pytest.approx(GAIN * math.atan(math.sin(5 * step - 0.05)), abs=1e-12)
    hw.receive(chunk("swim", seq=1, start=1.2, offsets=[0.0], dirs=[-1], before=5), now_s=1.1)
    hw.advance(1.3)
    # One 0.0314 rad step back stays inside the 0.1 rad slack: the joint does not move.
    assert hw.joint_sample().position[1] == pytest.approx(th_fwd, abs=1e-12)
    assert hw.joint_sample().velocity[1] == 0.0


def test_abort_drops_queued_and_later_steps():
    hw = HardwareModel(profile=PROFILE)
    hw.receive(chunk(offsets=np.arange(10) * 1e-3), now_s=0.0)
    assert hw.abort(at_s=1.005, trajectory_id=1)[:3] == (5, 0, "")
    assert hw.receive(chunk(seq=1, start=1.02, offsets=[0.0, 1e-3], before=10), now_s=1.001) == []
    hw.advance(2.0)
    c = hw.counters("stage")
    assert (c.executed_position, c.aborted) == (5, 7)
    # A new trajectory starts where the abort left the motor.
    assert hw.receive(chunk(tid=2, seq=0, start=2.1, before=5), now_s=2.0) == []
    assert hw.total_violations == 0


def test_a_new_driver_session_numbers_its_trajectories_afresh():
    hw = HardwareModel(profile=PROFILE)
    hw.receive(chunk(tid=80, offsets=np.arange(4) * 1e-3), now_s=0.0)
    hw.abort(at_s=1.002, trajectory_id=80)
    hw.advance(1.5)
    assert hw.counters("stage").executed_position == 2
    # the same driver's trajectory 3 would be a late chunk of an aborted trajectory: its steps are dropped
    old = hw.receive(chunk(tid=3, start=2.0, offsets=[0.0, 1e-3], before=2), now_s=1.9)
    hw.advance(2.5)
    assert hw.counters("stage").executed_position == 2 and [v.kind for v in old] == ["sequence_gap"]
    # a restarted driver: its trajectory 1 runs, with no violation
    hw.new_session()
    assert hw.receive(chunk(tid=1, start=3.0, offsets=[0.0, 1e-3, 2e-3], before=2), now_s=2.9) == []
    hw.advance(3.5)
    assert hw.counters("stage").executed_position == 5


def test_malformed_chunks_are_reported_and_dropped_whole():
    hw = HardwareModel(profile=PROFILE)
    bad = [
        (chunk(offsets=[0.0, 1e-3], dirs=[1, 0]), "directions[1]: got 0, expected +1 or -1"),
        (chunk(seq=1, offsets=[0.0, math.nan]), "step_offsets[1]: got nan"),
        (chunk(seq=2, offsets=[1e-3, 0.0]), "must not decrease"),
        (chunk(seq=3, offsets=[-1e-3]), "must be >= 0"),
        (chunk(seq=4, offsets=[0.0, 1e-3], dirs=[1, 1])._replace(directions=np.array([1], dtype=np.int8)),
         "directions: 1 values for 2 step_offsets"),
    ]
    for c, text in bad:
        found = hw.receive(c, now_s=0.0)
        assert [v.kind for v in found] == ["malformed"] and text in found[0].message
    hw.advance(5.0)
    assert hw.counters("stage").received == 0 and hw.counters("stage").executed_position == 0
    assert hw.violations["malformed"] == 5


def test_a_late_abort_is_reported_with_the_steps_past_the_cut():
    hw = HardwareModel(profile=PROFILE)
    hw.receive(chunk(offsets=np.arange(10) * 1e-3), now_s=0.0)
    hw.advance(1.0065)  # steps at 1.000 .. 1.006 executed
    r = hw.abort(at_s=1.004, trajectory_id=1)  # the cut was at 1.004: steps 1.004, 1.005, 1.006 are past it
    assert (r.dropped, r.late_steps) == (3, 3) and "arrived late: 3 step(s)" in r.message
    # per motor (stage, swim): 3 forward stage steps ran past the cut, none of the swim motor
    assert (r.late_net_steps, r.late_by_motor) == ((3, 0), (3, 0))
    assert hw.violations["abort_late"] == 1 and hw.counters("stage").after_cut == 3
    hw.advance(2.0)
    assert hw.counters("stage").executed_position == 7


def _window_sum(times, dirs, now_s):
    """Sum of the directions of the steps executed in (now - 20 ms, now] (closed form of the window)."""
    return sum(d for t, d in zip(times, dirs) if now_s - 0.02 <= t <= now_s)


def test_cached_joint_sample_and_executed_state_follow_every_tick():
    # 500 Hz ticks over 300 stage steps/s and 60 swim steps/s reversing every 0.5 s, slack-free
    # mechanism: every tick's sample (fresh or reused) equals the closed form from the step times.
    hw = HardwareModel(profile=NO_SLACK)
    st_t = 1.0 + np.arange(300) / 300.0
    sw_t = 1.0 + np.arange(60) / 60.0
    sw_d = np.where(((sw_t - 1.0) // 0.5) % 2 == 0, 1, -1)
    hw.receive(chunk(start=1.0, offsets=st_t - 1.0), now_s=0.9)
    hw.receive(chunk("swim", start=1.0, offsets=sw_t - 1.0, dirs=sw_d), now_s=0.9)
    step = math.radians(1.8)
    reused = 0
    previous = None
    for k in range(600):
        now = 1.0 + k / 500.0
        hw.advance(now)
        s = hw.joint_sample()
        reused += s is previous
        previous = s
        n_st = int((st_t <= now).sum())
        phi = step * int(sw_d[sw_t <= now].sum())
        th2 = GAIN * math.atan(math.sin(phi))
        v_st = _window_sum(st_t, [1] * 300, now) / 0.02
        v_sw = _window_sum(sw_t, sw_d, now) / 0.02
        dth2 = GAIN * math.cos(phi) / (1.0 + math.sin(phi) ** 2)
        np.testing.assert_allclose(s.position, [n_st * 1e-5, th2, 2 * th2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.velocity, [v_st * 1e-5, dth2 * v_sw * step, 2 * dth2 * v_sw * step],
                                   rtol=1e-12, atol=1e-12)
        pos, rate, lost = hw.executed_state()
        assert pos == (float(n_st), float(int(sw_d[sw_t <= now].sum())))
        assert rate == (v_st, v_sw) and lost == (0.0, 0.0)
        assert hw.motor_rate_steps_per_s("stage") == v_st and hw.motor_rate_steps_per_s("swim") == v_sw
    assert 0 < reused < 600  # the cache was used, and invalidated
    with pytest.raises(ValueError):
        s.position[0] = 1.0  # a reused sample cannot be changed under a later caller


def test_joint_sample_velocity_decays_when_steps_stop():
    # No new step, only time passing: the window empties and the cached sample must not survive it.
    hw = HardwareModel(profile=NO_SLACK)
    hw.receive(chunk(offsets=np.arange(10) * 1e-3), now_s=0.0)
    hw.advance(1.0095)
    assert hw.joint_sample().velocity[0] == pytest.approx(10 / 0.02 * 1e-5, abs=1e-15)
    hw.advance(1.025)  # steps at 1.005 .. 1.009 s remain in the window (>= 1.005 s)
    assert hw.joint_sample().velocity[0] == pytest.approx(5 / 0.02 * 1e-5, abs=1e-15)
    hw.advance(1.1)
    s = hw.joint_sample()
    assert s.velocity[0] == 0.0 and s.position[0] == pytest.approx(10 * 1e-5, abs=1e-15)
    hw.set_load(1e6)  # a stall loses forward steps: the position holds
    hw.receive(chunk(seq=1, start=1.2, offsets=[0.0, 1e-3], before=10), now_s=1.1)
    hw.advance(1.3)
    assert hw.joint_sample().position[0] == pytest.approx(10 * 1e-5, abs=1e-15)
    assert hw.executed_state()[2] == (2.0, 0.0)
