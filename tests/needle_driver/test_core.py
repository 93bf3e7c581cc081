"""DriverCore with the sim backend feeding plain lists: streaming, lead, e-stop, watchdog, limits.

Step counts are closed forms: 5 mm of insertion at 10 um per step is 500 steps,
the swim motor's 5 full steps are 5 steps; the lead is the configured 0.1 s.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from needle_core.actuation import JointTrajectoryData
from needle_core.profiles import load_profile
from needle_driver.backends import BackendOptions, make_backend
from needle_driver.core import (
    ABORT_MARGIN_S,
    STOP_CONFIRM_TIMEOUT_S,
    STOP_SETTLED_MARK,
    DriverConfig,
    DriverCore,
    DriverPhase,
    StopReport,
    soft_limits_steps,
)

from trajectories import insertion, swim_angle, theta2

PROFILE = load_profile("prototype")
TICK = 0.01


class Sink:
    """Where the sim backend's chunks and aborts land, with the time they were sent."""

    def __init__(self) -> None:
        self.chunks: list = []
        self.aborts: list = []
        self.now = 0.0

    def chunk(self, c) -> None:
        self.chunks.append((self.now, c))

    def abort(self, at_s: float, tid: int) -> None:
        self.aborts.append((self.now, at_s, tid))


def make(*, stop_reports: bool = False, **cfg):
    sink = Sink()
    config = DriverConfig(**cfg)
    options = BackendOptions(rules={"stage": PROFILE.stage.timing, "swim": PROFILE.swim.timing},
                             pulse_width_s=config.pulse_width_s, publish_chunk=sink.chunk, publish_abort=sink.abort,
                             stop_reports=stop_reports)
    core = DriverCore(config=config, backend=make_backend("sim", options), profile=PROFILE)
    core.open()
    core.start(0.0)
    return core, sink


def traj(**kw) -> JointTrajectoryData:
    names, t, pos, vel = insertion(**kw)
    return JointTrajectoryData(names, t, pos, vel)


def run(core, sink, t_from, t_to):
    events = []
    t = t_from
    while t <= t_to + 1e-12:
        sink.now = t
        events += core.source_count(1, t)
        events += core.tick(t)
        t = round(t + TICK, 9)
    return events


def steps_of(sink, motor):
    return [c for _, c in sink.chunks if c.motor == motor]


def test_valid_trajectory_streams_every_step_ahead_of_time():
    core, sink = make()
    r = core.submit(traj(dphi_rad=swim_angle(5)), now_s=0.0)
    assert r.accepted, r.message
    events = run(core, sink, 0.0, 2.5)
    assert any("complete" in e for e in events)
    for motor, total in (("stage", 500), ("swim", 5)):
        chunks = steps_of(sink, motor)
        assert sum(int(c.directions.sum()) for c in chunks) == total
        assert [c.sequence for c in chunks] == list(range(len(chunks)))
        assert chunks[-1].last and not any(c.last for c in chunks[:-1])
        for a, b in zip(chunks, chunks[1:]):
            assert b.position_before == a.position_after
        assert core.reading(motor, 3.0).position_steps == total
    # The lead: every chunk is in the backend between lead - one tick and lead before its start.
    for sent, c in sink.chunks:
        assert 0.1 - TICK - 1e-9 <= c.start_time_s - sent <= 0.1 + 1e-9
    # The first chunk's offset 0 is the trajectory start, now + lead.
    assert core.status().steps_commanded == {"stage": 500, "swim": 5}
    np.testing.assert_allclose(core.commanded_q(), [0.005, theta2(swim_angle(5)), 2 * theta2(swim_angle(5))],
                               atol=1e-12)


def test_reading_counts_steps_whose_time_has_passed():
    core, sink = make()
    core.submit(traj(), now_s=0.0)
    run(core, sink, 0.0, 1.1)
    times = np.concatenate([c.step_times_s for c in steps_of(sink, "stage")])
    assert core.reading("stage", 1.0).position_steps == int((times <= 1.0).sum())
    # Min-jerk is symmetric: half the steps by mid-move (t0 = 0.1 s lead, 1 s into 2 s).
    assert core.reading("stage", 1.1).position_steps == 250


def test_estop_aborts_the_queue_latches_and_reset_clears():
    core, sink = make()
    core.submit(traj(), now_s=0.0)
    run(core, sink, 0.0, 1.0)
    sent_before = len(sink.chunks)
    events = core.estop(1.0)
    assert "e-stop" in events[0]
    assert sink.aborts == [(1.0, 1.0 + ABORT_MARGIN_S, 1)]
    run(core, sink, 1.01, 2.5)
    assert len(sink.chunks) == sent_before  # nothing further sent
    times = np.concatenate([c.step_times_s for c in steps_of(sink, "stage")])
    kept = int((times < 1.0 + ABORT_MARGIN_S).sum())
    assert core.reading("stage", 5.0).position_steps == kept < 500
    r = core.submit(traj(x0_m=kept * 1e-5, depth_m=0.001), now_s=2.5)
    assert not r.accepted and "e-stop latched" in r.message
    assert core.reset() == "e-stop latch cleared"
    r = core.submit(traj(x0_m=kept * 1e-5, depth_m=0.001), now_s=2.5)
    assert r.accepted, r.message
    run(core, sink, 2.5, 5.0)
    assert core.reading("stage", 6.0).position_steps == kept + 100


def test_watchdog_stops_when_the_source_disappears():
    core, sink = make(watchdog_timeout_s=0.02)
    core.submit(traj(), now_s=0.0)
    run(core, sink, 0.0, 0.5)
    assert core.source_count(0, 0.50) == []
    assert core.source_count(0, 0.51) == []
    ev = core.source_count(0, 0.52)
    assert "watchdog" in ev[0] and core.phase is DriverPhase.IDLE
    assert sink.aborts[-1][1] == pytest.approx(0.52 + ABORT_MARGIN_S)
    n = len(sink.chunks)
    core.tick(0.6)
    assert len(sink.chunks) == n
    assert core.status().watchdog_trips == 1
    # A publisher count back above zero within the timeout resets the watchdog.
    core2, sink2 = make(watchdog_timeout_s=0.02)
    core2.submit(traj(), now_s=0.0)
    core2.source_count(0, 0.10)
    core2.source_count(1, 0.11)
    assert core2.source_count(0, 0.125) == [] and core2.phase is DriverPhase.RUNNING


def test_new_trajectory_replaces_the_running_one_after_the_committed_steps():
    core, sink = make()
    core.submit(traj(), now_s=0.0)
    run(core, sink, 0.0, 0.8)
    committed = core._books["stage"].sent_position  # noqa: SLF001 - the commanded end of what was sent
    last_sent = max(float(c.step_times_s[-1]) for _, c in sink.chunks if c.motor == "stage" and c.step_offsets_s.size)
    q = core.commanded_q()
    r = core.submit(traj(x0_m=float(q[0]), depth_m=0.001), now_s=0.8)
    assert r.accepted, r.message
    assert r.trajectory_id == 2
    run(core, sink, 0.8, 3.5)
    new = [c for _, c in sink.chunks if c.trajectory_id == 2 and c.motor == "stage"]
    assert new[0].sequence == 0 and new[0].position_before == committed
    assert new[0].start_time_s > last_sent
    assert core.reading("stage", 4.0).position_steps == committed + 100


def test_over_speed_rejected_or_time_scaled_by_policy():
    fast = traj(depth_m=0.02, duration_s=0.5)  # min-jerk peak 1.875 * 0.02 / 0.5 = 0.075 m/s > 0.02 m/s
    core, _ = make(limit_policy="reject")
    r = core.submit(fast, now_s=0.0)
    assert not r.accepted and "exceeds" in r.message
    assert core.status().rejected == 1 and core.status().last_rejection == r.message
    core, sink = make(limit_policy="time_scale")
    r = core.submit(fast, now_s=0.0)
    assert r.accepted and "time-scaled" in r.message
    # Speed needs 0.075 / 0.02 = 3.75; acceleration 5.7735 * 0.02 / 0.25 = 0.462 m/s^2 needs sqrt(9.24) = 3.04.
    assert r.time_scale == pytest.approx(3.75, rel=1e-3)
    run(core, sink, 0.0, 2.5)
    assert core.reading("stage", 3.0).position_steps == 2000


def test_swim_motor_rate_is_its_own_limit():
    # A slow swim motor (50 steps/s): 5 steps in 0.1 s peak at 1.875 * 5 / 0.1 = 94 steps/s, while the
    # joints (a few mrad) stay far inside their own limits.
    slow = replace(PROFILE, swim=replace(PROFILE.swim, max_step_rate_hz=50.0))
    sink = Sink()
    options = BackendOptions(rules={"stage": slow.stage.timing, "swim": slow.swim.timing}, pulse_width_s=2e-5,
                             publish_chunk=sink.chunk, publish_abort=sink.abort)
    core = DriverCore(config=DriverConfig(), backend=make_backend("sim", options), profile=slow)
    core.open()
    core.start(0.0)
    r = core.submit(traj(depth_m=0.0, duration_s=0.1, dphi_rad=swim_angle(5)), now_s=0.0)
    assert not r.accepted and "swim motor: step rate" in r.message and "limit 50 steps/s" in r.message


def test_not_active_rejects():
    core, _ = make()
    core.stop(0.0)
    r = core.submit(traj(), now_s=0.0)
    assert not r.accepted and "not active" in r.message


def test_start_off_the_commanded_position_is_rejected():
    core, _ = make()
    r = core.submit(traj(x0_m=0.004), now_s=0.0)
    assert not r.accepted and "start tolerance" in r.message
    # Within the start tolerance the first point is moved onto the commanded
    # position (the motors never jump) and the result validated as a whole: a
    # 0.5 mm offset then needs more than the stage's acceleration limit.
    r = core.submit(traj(x0_m=0.0005), now_s=0.0)
    assert not r.accepted and "acceleration" in r.message and "exceeds the limit" in r.message


def test_soft_limits_from_the_joint_limits():
    lim = soft_limits_steps(PROFILE, core_mech())
    # Stage 0..0.05 m at 10 um. Swim: the calibrated joints reach only G atan(1) ~ 0.011 rad, inside the
    # 0.3/0.6 rad limits, so the crank's dead centres at +-pi/2 bound it: 90 deg / 1.8 deg = 50 steps.
    assert lim["stage"] == (0, 5000)
    assert lim["swim"] == (-50, 50)
    tight = replace(PROFILE, limits=replace(PROFILE.limits, position_max=(0.05, theta2(0.2), 0.6)))
    k = math.floor(0.2 / math.radians(1.8) + 1e-9)  # theta2 is monotonic in phi below pi/2
    assert soft_limits_steps(tight, core_mech())["swim"] == (-50, k)


def core_mech():
    from needle_core.mechanism import BarMechanism

    return BarMechanism.from_profile(PROFILE)


def test_deactivate_aborts_the_queue_and_stops():
    core, sink = make()
    core.submit(traj(), now_s=0.0)
    run(core, sink, 0.0, 0.5)
    events = core.stop(0.5)
    assert "deactivate" in events[0] and core.phase is DriverPhase.STOPPED
    assert sink.aborts[-1][1] == pytest.approx(0.5 + ABORT_MARGIN_S)


def test_a_backend_bound_refuses_the_whole_trajectory_up_front():
    class Slow:
        """The sim backend with a 2 ms spacing bound (like gpiod's, but larger)."""

        name = "slow"
        min_step_spacing_s = 2e-3

        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, k):
            return getattr(self._inner, k)

    sink = Sink()
    options = BackendOptions(rules={"stage": PROFILE.stage.timing, "swim": PROFILE.swim.timing}, pulse_width_s=2e-5,
                             publish_chunk=sink.chunk, publish_abort=sink.abort)
    core = DriverCore(config=DriverConfig(), backend=Slow(make_backend("sim", options)), profile=PROFILE)
    core.open()
    core.start(0.0)
    # Peak 1.875 * 0.005 / 2 = 0.0047 m/s = 469 steps/s: 2.1 ms apart at the peak, fine; 10 mm in 3 s
    # peaks at 625 steps/s (1.6 ms apart), refused.
    assert core.submit(traj(), now_s=0.0).accepted
    core2 = DriverCore(config=DriverConfig(), backend=Slow(make_backend("sim", options)), profile=PROFILE)
    core2.open()
    core2.start(0.0)
    r = core2.submit(traj(depth_m=0.01, duration_s=3.0), now_s=0.0)
    assert not r.accepted and "backend 'slow' needs >= 2000 us" in r.message
    assert sink.chunks == []


def test_sim_backend_with_no_subscriber_refuses_to_stream():
    options = BackendOptions(rules={"stage": PROFILE.stage.timing, "swim": PROFILE.swim.timing}, pulse_width_s=2e-5,
                             publish_chunk=lambda c: None, publish_abort=lambda at, tid: None,
                             subscriber_count=lambda: 0)
    core = DriverCore(config=DriverConfig(), backend=make_backend("sim", options), profile=PROFILE)
    core.open()
    core.start(0.0)
    r = core.submit(traj(), now_s=0.0)
    assert not r.accepted and "nothing subscribes to /needle/step_pulses" in r.message


def test_confirmed_source_loss_trips_at_once():
    core, sink = make(watchdog_timeout_s=1.0)
    core.submit(traj(), now_s=0.0)
    run(core, sink, 0.0, 0.3)
    ev = core.source_lost(0.3, reason="lease expired")
    assert ev and "watchdog: lease expired" in ev[0] and core.phase is DriverPhase.IDLE
    assert sink.aborts[-1][1] == pytest.approx(0.3 + ABORT_MARGIN_S)
    assert core.source_lost(0.4, reason="again") == []  # nothing running any more


def _streaming_insertion():
    """A 5 mm, 2 s insertion accepted at 0 s and streamed to 0.5 s: the core, its sink and the trajectory."""
    core, sink = make()
    names, t, pos, vel = insertion(depth_m=0.005, duration_s=2.0)
    r = core.submit(JointTrajectoryData(names, t, pos, vel), now_s=0.0)
    assert r.accepted and not r.spliced, r.message
    run(core, sink, 0.0, 0.5)
    return core, sink, (names, t, pos, vel)


def _old_state(names, t, pos, vel, tau):
    """Hermite state of the knots at local time tau (the driver's own convention)."""
    from needle_core.trajectory import HermiteTrajectory

    s = HermiteTrajectory(t, pos, vel).sample(np.array([tau]))
    return s.q[0], s.qd[0]


def test_splice_replaces_the_running_trajectory_at_its_stamp():
    # The rule: a replacement's first point is the running trajectory's state at
    # its header.stamp; steps before the stamp run, those after it are replaced.
    core, sink, (names, t, pos, vel) = _streaming_insertion()
    t0 = 0.1  # lead_s after the submit
    splice_at = 1.0
    q0, qd0 = _old_state(names, t, pos, vel, splice_at - t0)
    assert qd0[0] > 0.0  # moving at the splice
    new = JointTrajectoryData(names, np.array([0.0, 1.5]), np.vstack((q0, [0.006, 0.0, 0.0])),
                              np.vstack((qd0, [0.0, 0.0, 0.0])))
    r = core.submit(new, now_s=0.5, start_s=splice_at)
    assert r.accepted and r.spliced, r.message
    assert not sink.aborts  # the stamp is beyond the committed steps: nothing sent is cut
    run(core, sink, 0.5, 3.0)
    assert core.positions_steps()["stage"] == 600  # 6 mm at 10 um per step
    # no step of the first trajectory at or after the splice survives in the books
    assert core.reading("stage", 3.0).position_steps == 600


def test_a_splice_that_breaks_a_timing_rule_is_refused_and_the_running_one_goes_on():
    # The replacement turns the stage around a hair past a half-step boundary: a step and its
    # reversal microseconds apart. The joined schedule
    # (the steps kept before the cut, then the replacement's) is checked before anything is
    # committed: refused, naming the rule, and the running insertion still ends at 500 steps.
    core, sink, (names, t, pos, vel) = _streaming_insertion()
    splice_at = 1.0
    q0, qd0 = _old_state(names, t, pos, vel, splice_at - 0.1)
    unit = 1e-5  # 10 um per stage step
    peak = (math.ceil(q0[0] / unit) + 40 + 0.5 + 1e-9) * unit
    # Monotone up to the peak (a Hermite segment ending at rest overshoots only if v0 > 3 * slope),
    # and gently enough for the acceleration limit.
    t1 = 2.5 * (peak - q0[0]) / qd0[0]
    new = JointTrajectoryData(names, np.array([0.0, t1, t1 + 1.0]),
                              np.vstack((q0, [peak, 0.0, 0.0], [q0[0], 0.0, 0.0])),
                              np.vstack((qd0, np.zeros(3), np.zeros(3))))
    r = core.submit(new, now_s=0.5, start_s=splice_at)
    assert not r.accepted
    # The two crossings of the boundary are microseconds apart: the first rule they break is named.
    assert re.search(r"rejected \(splice at t = 1.000 s\): stage: (steps_too_close|dir_hold) at step", r.message), r.message
    run(core, sink, 0.5, 3.0)
    assert core.positions_steps()["stage"] == 500


def test_splice_is_refused_too_close_to_now_or_without_a_stamp():
    core, sink, (names, t, pos, vel) = _streaming_insertion()
    q0, qd0 = _old_state(names, t, pos, vel, 0.4)
    new = JointTrajectoryData(names, np.array([0.0, 1.5]), np.vstack((q0, [0.006, 0.0, 0.0])),
                              np.vstack((qd0, [0.0, 0.0, 0.0])))
    r = core.submit(new, now_s=0.5)
    assert not r.accepted and "header.stamp" in r.message
    # a stamp inside the committed steps joins the replacement after them, where
    # it is then (new starts from the old state at local 0.4 s, i.e. 0.5 s on the clock)
    r = core.submit(new, now_s=0.5, start_s=0.5)
    assert r.accepted, r.message
    assert not sink.aborts
    run(core, sink, 0.5, 3.0)
    # ends at 6 mm, less the whole steps the join shifted it by (this test's
    # replacement is not the exact continuation of the first trajectory)
    assert abs(core.positions_steps()["stage"] - 600) <= 3


def test_a_trajectory_stamped_after_the_running_ones_end_continues_it_from_where_it_ends():
    # A correction sent as an insertion finishes: the planner's plan is at rest at its stamp,
    # after the running trajectory's end, while the driver has not yet sent that trajectory's
    # last steps. It continues the running one: those steps still run, and it starts where they
    # end. (Taken from rest it started from the steps sent so far, its first point snapped back
    # onto them: over a 50 ms first segment the driver refused it for the stage's acceleration.)
    core, sink, (names, t, pos, vel) = _streaming_insertion()  # 5 mm from 0.1 s to 2.1 s
    run(core, sink, 0.5, 1.7)
    assert core.positions_steps()["stage"] <= 495  # the last steps are not sent yet
    # 5 -> 6 mm rest to rest in 1 s (a cubic: 0.006 m/s^2 at most), with a knot at 50 ms.
    u = np.array([0.0, 0.05, 1.0])
    x = 0.005 + 0.001 * (3 * u**2 - 2 * u**3)
    v = 0.001 * 6 * u * (1 - u)
    new = JointTrajectoryData(names, u, np.column_stack((x, np.zeros((3, 2)))),
                              np.column_stack((v, np.zeros((3, 2)))))
    r = core.submit(new, now_s=1.7, start_s=2.15)
    assert r.accepted and r.spliced, r.message
    run(core, sink, 1.7, 3.5)
    assert core.positions_steps()["stage"] == 600  # 6 mm at 10 um per step
    assert core.reading("stage", 3.5).position_steps == 600


def test_a_stop_that_ends_before_it_can_join_stops_the_motion_at_once():
    # A stop stamped so late that all of it lies before the earliest join (behind the steps
    # already sent): the running trajectory is cut there instead, and the refusal says so.
    core, sink, (names, t, pos, vel) = _streaming_insertion()
    q0, qd0 = _old_state(names, t, pos, vel, 0.2)
    stop = JointTrajectoryData(names, np.array([0.0, 0.1]), np.vstack((q0, q0 + 0.5 * 0.1 * qd0)),
                               np.vstack((qd0, [0.0, 0.0, 0.0])))
    r = core.submit(stop, now_s=0.5, start_s=0.3)  # stamped 0.3 s, over by 0.4 s; the join is at >= 0.52 s
    assert not r.accepted
    assert "ends before it can join" in r.message and "stopped at once instead" in r.message
    assert "queued step(s) dropped; holding position" in r.message  # what the planner watches for
    assert core.phase == DriverPhase.IDLE
    assert sink.aborts and sink.aborts[-1][1] == pytest.approx(0.5 + ABORT_MARGIN_S)
    held = core.positions_steps()["stage"]
    run(core, sink, 0.5, 3.0)
    assert not [c for t_sent, c in sink.chunks if t_sent > 0.5]  # nothing more is sent
    # the books keep only the steps before the cut, and the motor ends there
    assert core.reading("stage", 3.0).position_steps == held == core.positions_steps()["stage"]
    assert 0 < held < 500


def test_a_start_within_tolerance_is_snapped_to_the_commanded_position():
    core, sink = make()
    names, t, pos, vel = insertion(depth_m=0.005, duration_s=2.0, x0_m=2.5e-5)  # 2.5 steps off
    r = core.submit(JointTrajectoryData(names, t, pos, vel), now_s=0.0)
    assert r.accepted, r.message
    run(core, sink, 0.0, 2.5)
    assert core.positions_steps()["stage"] == 502  # ends where the trajectory ends: 5.025 mm, rounded


def test_a_splice_a_few_steps_off_is_shifted_onto_the_counts():
    # Two clocks sample the running trajectory: a replacement starting 2.3 steps
    # ahead of the motors is moved back by 2 whole steps, not refused.
    core, sink, (names, t, pos, vel) = _streaming_insertion()
    q0, qd0 = _old_state(names, t, pos, vel, 0.9)
    q0 = q0.copy()
    q0[0] += 2.3e-5
    new = JointTrajectoryData(names, np.array([0.0, 1.5]), np.vstack((q0, [0.006, 0.0, 0.0])),
                              np.vstack((qd0, [0.0, 0.0, 0.0])))
    r = core.submit(new, now_s=0.5, start_s=1.0)
    assert r.accepted, r.message
    import re

    shift = int(re.search(r"shifted stage ([+-]\d+) steps", r.message).group(1))
    assert shift in (-2, -3)  # 2.3 steps plus the old track's own offset from its count (< 0.5)
    run(core, sink, 0.5, 3.0)
    assert core.positions_steps()["stage"] == 600 + shift  # the 6 mm end moved by the same whole steps


# ---------------------------------------------------------------- the hardware's report of a stop


def _stopped_mid_insertion(**kw):
    """A core whose backend's hardware reports stops, stopped by its watchdog 1 s into a 5 mm insertion."""
    core, sink = make(stop_reports=True, **kw)
    assert core.submit(traj(), now_s=0.0).accepted
    run(core, sink, 0.0, 1.0)
    events = core.source_lost(1.0, reason="lease expired")
    return core, sink, events


def test_a_late_abort_reported_by_the_hardware_joins_the_commanded_count():
    core, sink, events = _stopped_mid_insertion()
    assert len(events) == 1 and "holding position" in events[0]  # not settled: the hardware owes its report
    _, at, tid = sink.aborts[-1]
    kept = core.positions_steps()["stage"]
    r = core.submit(traj(x0_m=kept * 1e-5, depth_m=0.001), now_s=1.05)
    assert not r.accepted and "waiting for the hardware" in r.message and STOP_SETTLED_MARK in r.message
    # The abort reached the hardware late: 3 forward stage steps at or after the cut had run.
    ev = core.confirm_stop(StopReport(at, tid, {"stage": 3, "swim": 0}, {"stage": 3, "swim": 0}))
    assert len(ev) == 1 and ev[0].startswith(STOP_SETTLED_MARK) and "3 stage and 0 swim step(s)" in ev[0]
    assert core.positions_steps() == {"stage": kept + 3, "swim": 0}
    assert core.reading("stage", 9.0).position_steps == kept + 3
    # The next trajectory starts from where the motors are: its first chunk says so.
    n = len(sink.chunks)
    r = core.submit(traj(x0_m=(kept + 3) * 1e-5, depth_m=0.001), now_s=1.1)
    assert r.accepted, r.message
    run(core, sink, 1.1, 4.0)
    first = [c for _, c in sink.chunks[n:] if c.motor == "stage"][0]
    assert first.position_before == kept + 3
    assert core.reading("stage", 9.0).position_steps == kept + 3 + 100


def test_an_abort_in_time_settles_the_stop_without_changing_the_count():
    core, sink, _ = _stopped_mid_insertion()
    _, at, tid = sink.aborts[-1]
    kept = core.positions_steps()
    ev = core.confirm_stop(StopReport(at, tid, {"stage": 0, "swim": 0}, {"stage": 0, "swim": 0}))
    assert ev == [f"{STOP_SETTLED_MARK} the hardware stopped at the cut at t = {at:.3f} s"]
    assert core.positions_steps() == kept
    # A second report of the same stop changes nothing.
    assert core.confirm_stop(StopReport(at, tid, {"stage": 2, "swim": 0}, {"stage": 2, "swim": 0}))[0].endswith(
        "the commanded count is kept")
    assert core.positions_steps() == kept


def test_no_report_within_the_timeout_keeps_the_count_and_lets_the_rig_move():
    core, sink, _ = _stopped_mid_insertion()
    kept = core.positions_steps()["stage"]
    assert core.tick(1.0 + STOP_CONFIRM_TIMEOUT_S - 0.01) == []
    ev = core.tick(1.0 + STOP_CONFIRM_TIMEOUT_S)
    assert len(ev) == 1 and ev[0].startswith(STOP_SETTLED_MARK) and "no report from the hardware" in ev[0]
    assert core.positions_steps()["stage"] == kept
    assert core.submit(traj(x0_m=kept * 1e-5, depth_m=0.001), now_s=1.6).accepted


def test_a_later_stop_while_waiting_is_covered_by_the_first_report():
    # The watchdog stops at 1.0 s, an e-stop follows at 1.01 s before the hardware reported.
    # Its cut is later than the first: every step past it is also past the first cut, so
    # the first report alone is counted (3 steps), not 3 + 1.
    core, sink, _ = _stopped_mid_insertion()
    _, at1, tid = sink.aborts[-1]
    kept = core.positions_steps()["stage"]
    core.estop(1.01)
    _, at2, _ = sink.aborts[-1]
    assert at2 > at1
    assert core.confirm_stop(StopReport(at1, tid, {"stage": 3, "swim": 0}, {"stage": 3, "swim": 0}))
    assert core.confirm_stop(StopReport(at2, tid, {"stage": 1, "swim": 0}, {"stage": 1, "swim": 0})) == []
    assert core.positions_steps()["stage"] == kept + 3


def test_a_backend_that_cuts_in_process_settles_every_stop_at_once():
    core, sink = make()
    assert core.submit(traj(), now_s=0.0).accepted
    run(core, sink, 0.0, 1.0)
    events = core.estop(1.0)
    assert len(events) == 2 and events[1].startswith(STOP_SETTLED_MARK)


def test_a_held_splice_is_due_exactly_at_the_ticks_that_send_a_chunk():
    # needle_driver.supersede: a splice joins after the last committed step, which moves only
    # when a tick sends a chunk. Ticked every millisecond from 0.5 s, a splice far ahead is
    # due at a tick if and only if that tick sends a chunk.
    from needle_driver.core import ABORT_MARGIN_S

    core, sink, _ = _streaming_insertion()
    due_ticks, sending_ticks = [], []
    for k in range(1, 400):
        now = round(0.5 + 0.001 * k, 9)
        sink.now = now
        if core.splice_due(now, now + 0.5, next_tick_s=now + 0.001):
            due_ticks.append(now)
        n = len(sink.chunks)
        core.tick(now)
        if len(sink.chunks) > n:
            sending_ticks.append(now)
    assert len(sending_ticks) >= 5 and due_ticks == sending_ticks
    # A stamp the next tick would miss is due now, whatever the chunks.
    now = 0.9005
    assert core.splice_due(now, now + ABORT_MARGIN_S + 0.005, next_tick_s=now + 0.01)
    # At rest: at once.
    rest, _ = make()
    assert rest.splice_due(0.0, 1.0, next_tick_s=0.01)
