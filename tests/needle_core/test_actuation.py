"""The driver core: validation messages, mapping, time scaling, chunking, plans."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Callable

import numpy as np
import pytest

from needle_core.actuation import (
    JointTrajectoryData,
    TrajectoryBounds,
    chunk_schedule,
    plan_pulses,
    scale_time,
    time_scale_factor,
    to_actuator_tracks,
    validate_trajectory,
)
from needle_core.errors import LimitError, MechanismError, TimingError, TrajectoryError
from needle_core.timing import check_schedule
from needle_core.mechanism import BarMechanism
from needle_core.profiles import load_profile
from needle_core.steps import evaluate_track, positions_from_schedule

PROTO = load_profile("prototype")
T4 = load_profile("thesis4")
MECH = BarMechanism.from_profile(PROTO)
R = np.asarray(MECH.joint_ratios)


def _eq38_closed_form(t_f: float, n: int = 5000) -> np.ndarray:
    c = (np.arange(1, n + 1) - 0.5) / n
    return t_f * (0.5 + np.cos(np.arccos(1.0 - 2.0 * c) / 3.0 - 2.0 * np.pi / 3.0))


def proto_traj(u_frac: float = 0.5, t_f: float = 3.0, x_f: float = 0.01, n: int = 7) -> dict[str, Any]:
    """Insertion 0 -> x_f (cubic) while the base angle goes out and back (sin^2)."""
    t = np.linspace(0.0, t_f, n)
    tau = t / t_f
    umax = u_frac * MECH.max_base_angle_rad
    w = math.pi / t_f
    u = umax * np.sin(w * t) ** 2
    du = umax * 2.0 * np.sin(w * t) * np.cos(w * t) * w
    x = x_f * (3 * tau**2 - 2 * tau**3)
    dx = x_f * (6 * tau - 6 * tau**2) / t_f
    pos = np.column_stack((x, u[:, None] * R))
    vel = np.column_stack((dx, du[:, None] * R))
    vel[0], vel[-1] = 0.0, 0.0
    return dict(joint_names=PROTO.joint_names, t_s=t, positions=pos, velocities=vel, accelerations=None)


def stage_traj(profile, x_f: float, t_f: float) -> JointTrajectoryData:
    n = profile.n_joints
    pos = np.zeros((2, n))
    pos[1, 0] = x_f
    return JointTrajectoryData(profile.joint_names, np.array([0.0, t_f]), pos, np.zeros((2, n)))


def mk(**kw: Any) -> JointTrajectoryData:
    d = proto_traj()
    d.update(kw)
    return JointTrajectoryData(**d)


def _with(field: str, fn: Callable[[np.ndarray], None]) -> JointTrajectoryData:
    d = proto_traj()
    a = np.array(d[field], dtype=float)
    fn(a)
    d[field] = a
    return JointTrajectoryData(**d)


def _set(field: str, idx: tuple, value: float) -> JointTrajectoryData:
    def f(a: np.ndarray) -> None:
        a[idx] = value

    return _with(field, f)


def _ragged(field: str, point: int, row: list) -> JointTrajectoryData:
    d = proto_traj()
    rows = [list(r) for r in d[field]]
    rows[point] = row
    d[field] = rows
    return JointTrajectoryData(**d)


def _insertion_path(x: list[float], v: list[float], t: list[float]) -> JointTrajectoryData:
    k = len(t)
    pos = np.zeros((k, 3))
    vel = np.zeros((k, 3))
    pos[:, 0], vel[:, 0] = x, v
    return JointTrajectoryData(PROTO.joint_names, np.array(t), pos, vel)


def _swim_path(u_peak: float, t_f: float, theta3_scale: float = 1.0, vel3_scale: float = 1.0) -> JointTrajectoryData:
    t = np.linspace(0.0, t_f, 9)
    w = math.pi / t_f
    u = u_peak * np.sin(w * t) ** 2
    du = u_peak * np.sin(2 * w * t) * w
    pos = np.column_stack((np.zeros(9), u, 2 * u * theta3_scale))
    vel = np.column_stack((np.zeros(9), du, 2 * du * vel3_scale))
    vel[0], vel[-1] = 0.0, 0.0
    return JointTrajectoryData(PROTO.joint_names, t, pos, vel)


UMAX = MECH.max_base_angle_rad
# (case id, trajectory, keyword arguments, exception type, message regex)
BAD: list[tuple[str, Any, dict[str, Any], type, str]] = [
    ("no names", lambda: mk(joint_names=()), {}, TrajectoryError, r"joint_names: empty, expected \['insertion'"),
    ("name not a string", lambda: mk(joint_names=("insertion", 3, "theta3")), {}, TrajectoryError, r"joint_names\[1\]: got 3"),
    ("duplicate name", lambda: mk(joint_names=("insertion", "theta2", "theta2")), {}, TrajectoryError, "'theta2' appears 2 times"),
    ("unknown name", lambda: mk(joint_names=("insertion", "theta2", "theta9")), {}, TrajectoryError, "unknown joint 'theta9'"),
    ("missing name", lambda: mk(joint_names=("insertion", "theta2"), positions=proto_traj()["positions"][:, :2], velocities=proto_traj()["velocities"][:, :2]), {}, TrajectoryError, r"missing \['theta3'\]"),
    ("times 2-D", lambda: mk(t_s=np.zeros((7, 1))), {}, TrajectoryError, r"t_s: got shape \(7, 1\)"),
    ("no points", lambda: mk(t_s=np.zeros(0), positions=np.zeros((0, 3)), velocities=np.zeros((0, 3))), {}, TrajectoryError, "empty trajectory"),
    ("one point", lambda: mk(t_s=np.zeros(1), positions=np.zeros((1, 3)), velocities=np.zeros((1, 3))), {}, TrajectoryError, "only 1 point"),
    ("nan time", lambda: _set("t_s", (1,), math.nan), {}, TrajectoryError, r"t_s\[1\]: got nan"),
    ("inf position", lambda: _set("positions", (2, 1), math.inf), {}, TrajectoryError, r"positions\[2\]\[theta2\]: got inf"),
    ("nan velocity", lambda: _set("velocities", (3, 0), math.nan), {}, TrajectoryError, r"velocities\[3\]\[insertion\]: got nan"),
    ("nan acceleration", lambda: mk(accelerations=np.full((7, 3), math.nan)), {}, TrajectoryError, r"accelerations\[0\]\[insertion\]: got nan"),
    ("positions short at a point", lambda: _ragged("positions", 1, [0.0, 0.0]), {}, TrajectoryError, r"positions\[1\]: got 2 values, expected 3"),
    ("positions point count", lambda: mk(positions=np.zeros((6, 3))), {}, TrajectoryError, "positions: got 6 points, t_s has 7"),
    ("velocities missing", lambda: mk(velocities=None), {}, TrajectoryError, "velocities: missing"),
    ("velocities missing at a point", lambda: _ragged("velocities", 2, []), {}, TrajectoryError, r"velocities\[2\]: missing at point 2"),
    ("velocities wrong length", lambda: _ragged("velocities", 1, [0.0]), {}, TrajectoryError, r"velocities\[1\]: got 1 values, expected 3"),
    ("accelerations wrong length", lambda: mk(accelerations=np.zeros((7, 2))), {}, TrajectoryError, r"accelerations\[0\]: got 2 values, expected 3"),
    ("negative first time", lambda: _with("t_s", lambda a: a.__isub__(0.5)), {}, TrajectoryError, r"t_s\[0\]: got -0.5 s, time_from_start must be >= 0"),
    ("unsorted times", lambda: _set("t_s", (3,), 0.1), {}, TrajectoryError, r"t_s\[3\]: got 0.1 s after 1.0 s; times must increase"),
    ("repeated time", lambda: _set("t_s", (3,), 1.0), {}, TrajectoryError, r"t_s\[3\]: 1.0 s repeats"),
    ("too many points", lambda: mk(), {"bounds": TrajectoryBounds(max_points=5)}, TrajectoryError, "points: got 7, more than the limit of 5"),
    ("too long", lambda: mk(), {"bounds": TrajectoryBounds(max_duration_s=2.0)}, TrajectoryError, r"t_s\[-1\]: 3 s is longer than the limit of 2 s"),
    ("gap too small", lambda: _set("t_s", (1,), 1e-4), {}, TrajectoryError, r"t_s\[1\]: 0.0001 s after point 0, shorter than the minimum interval 0.001 s"),
    ("moving at the end", lambda: _set("velocities", (6, 0), 0.001), {}, TrajectoryError, r"velocities\[6\]\[insertion\]: 0.001 m/s at the final point; the trajectory must end at rest"),
    ("moving at the start", lambda: _set("velocities", (0, 0), 0.001), {}, TrajectoryError, "must start at rest"),
    ("insertion below travel", lambda: _set("positions", (3, 0), -0.001), {}, LimitError, r"insertion: -0.001 m at point 3 is below the travel minimum 0 m by 0.001 m"),
    ("insertion beyond travel", lambda: _set("positions", (3, 0), 0.06), {}, LimitError, r"insertion: 0.06 m at point 3 exceeds the travel maximum 0.05 m by 0.01 m"),
    ("joint beyond travel", lambda: _set("positions", (3, 2), 0.7), {}, LimitError, r"theta3: 0.7 rad at point 3 exceeds the travel maximum 0.6 rad by 0.1 rad"),
    ("overshoot between knots", lambda: _insertion_path([0.0, 0.05, 0.05], [0.0, 0.01, 0.0], [0.0, 4.0, 6.0]), {}, LimitError, r"insertion: the segment after point 1 rises to 0.05\d* m .* above the travel maximum 0.05 m \(overshoot"),
    ("over speed at a knot", lambda: _insertion_path([0.0, 0.02, 0.04], [0.0, 0.03, 0.0], [0.0, 2.0, 4.0]), {}, LimitError, r"insertion: velocity 0.03 m/s at point 1 exceeds the limit 0.02 m/s by 0.01 m/s"),
    ("over speed within a segment", lambda: _insertion_path([0.0, 0.05], [0.0, 0.0], [0.0, 3.0]), {}, LimitError, r"insertion: speed 0.025 m/s within the segment after point 0 \(t = 1.5 s\) exceeds the limit 0.02 m/s"),
    ("given acceleration over limit", lambda: mk(accelerations=np.full((7, 3), 0.1)), {}, LimitError, r"insertion: acceleration 0.1 m/s\^2 given at point 0 exceeds the limit 0.05 m/s\^2"),
    ("over acceleration within a segment", lambda: _insertion_path([0.0, 0.004], [0.0, 0.0], [0.0, 0.5]), {}, LimitError, r"insertion: acceleration 0.096 m/s\^2 within the segment after point 0 \(t = 0 s\) exceeds the limit 0.05 m/s\^2"),
    ("over the motor step rate", lambda: _swim_path(0.99 * UMAX, 0.4), {}, LimitError, r"swim motor: step rate [\d.]+ steps/s exceeds the limit 400 steps/s"),
    ("over the motor step acceleration", lambda: _swim_path(0.3 * UMAX, 0.25), {}, LimitError, r"swim motor: step acceleration [\d.]+ steps/s\^2 exceeds the limit 2000 steps/s\^2"),
    ("beyond the mechanism's reach", lambda: _swim_path(1.5 * UMAX, 3.0), {}, MechanismError, r"theta3: 0.0326\d* rad at point 4 is beyond the mechanism's reach 0.0217\d* rad"),
    ("not one motor", lambda: _swim_path(0.5 * UMAX, 3.0, theta3_scale=1.3), {}, MechanismError, r"theta2, theta3: .* cannot be produced by the single swim-wave motor: residual [\d.e-]+ rad exceeds tolerance 0.0001 rad"),
    ("inconsistent velocities", lambda: _swim_path(0.5 * UMAX, 3.0, vel3_scale=3.0), {}, MechanismError, r"midway through the segment after point \d.*inconsistent velocities"),
    ("start far from current", lambda: mk(), {"current_q": [0.01, 0.0, 0.0]}, TrajectoryError, r"positions\[0\]\[insertion\]: 0 m starts 0.01 m from the current position 0.01 m, more than the start tolerance 0.001"),
    ("current_q length", lambda: mk(), {"current_q": [0.0, 0.0]}, TrajectoryError, r"current_q: got 2 values, expected 3"),
]


@pytest.mark.parametrize(("case", "make", "kw", "exc", "text"), BAD, ids=[b[0] for b in BAD])
def test_each_malformed_kind_has_its_own_message(case, make, kw, exc, text) -> None:
    traj = make()
    with pytest.raises(exc, match=text):
        plan_pulses(traj, profile=PROTO, mechanism=MECH, policy="reject", **kw)


def test_at_least_thirty_distinct_messages() -> None:
    assert len({b[4] for b in BAD}) == len(BAD) >= 30


def test_unactuated_revolute_motion_on_thesis4() -> None:
    d = stage_traj(T4, 0.05, 5.0)
    pos = np.array(d.positions)
    pos[1, 2] = 0.02
    bad = replace(d, positions=pos)
    with pytest.raises(MechanismError, match=r"theta3: moves by 0.02 rad, but profile 'thesis4' has independent joints"):
        validate_trajectory(bad, profile=T4)
    validate_trajectory(bad, profile=T4, unactuated="ignore")
    with pytest.raises(TrajectoryError, match="policy: got 'fast'"):
        plan_pulses(d, profile=T4, mechanism=None, policy="fast")


def test_valid_trajectories_pass() -> None:
    validate_trajectory(mk(), profile=PROTO, current_q=[0.0, 0.0, 0.0])
    validate_trajectory(stage_traj(T4, 0.05, 5.0), profile=T4)


def test_eq38_plan_5000_steps_at_closed_form_times() -> None:
    plan = plan_pulses(stage_traj(T4, 0.05, 5.0), profile=T4, mechanism=None)
    s = plan.schedules["stage"]
    assert set(plan.schedules) == {"stage"} and plan.time_scale == 1.0
    assert s.times_s.size == 5000 and s.end_position_steps == 5000
    assert np.max(np.abs(s.times_s - _eq38_closed_form(5.0))) < 1e-6


def test_time_scale_policy_matches_the_analytic_factor() -> None:
    # 0 -> 0.05 m in 3 s peaks at 1.5 * 0.05 / 3 = 0.025 m/s = 2500 steps/s: factor 1.25.
    traj = stage_traj(T4, 0.05, 3.0)
    tracks = to_actuator_tracks(traj, profile=T4, mechanism=None)
    assert time_scale_factor(tracks, profile=T4) == pytest.approx(1.25, rel=1e-12)
    with pytest.raises(LimitError, match="insertion: speed 0.025 m/s within the segment"):
        plan_pulses(traj, profile=T4, mechanism=None, policy="reject")
    plan = plan_pulses(traj, profile=T4, mechanism=None, policy="time_scale")
    assert plan.time_scale == pytest.approx(1.25, rel=1e-8)
    assert plan.duration_s == pytest.approx(3.75, rel=1e-8)
    assert np.max(np.abs(plan.schedules["stage"].times_s - _eq38_closed_form(3.75))) < 1e-6


def test_scale_time_divides_velocity_and_acceleration() -> None:
    d = mk(accelerations=np.full((7, 3), 0.01))
    s = scale_time(d, 2.0)
    np.testing.assert_allclose(s.t_s, np.asarray(d.t_s) * 2)
    np.testing.assert_allclose(s.velocities, np.asarray(d.velocities) / 2)
    np.testing.assert_allclose(s.accelerations, 0.0025)
    with pytest.raises(TrajectoryError, match="time scale factor: got 0"):
        scale_time(d, 0)


def test_swim_track_maps_through_the_mechanism() -> None:
    d = mk()
    tracks = to_actuator_tracks(d, profile=PROTO, mechanism=MECH)
    unit = PROTO.swim.units_per_step
    pos = np.asarray(d.positions)
    for k in range(7):
        phi = tracks["swim"].pos_steps[k] * unit
        np.testing.assert_allclose(MECH.joint_angles(phi), pos[k, 1:], atol=1e-12)
    # Chain rule: d theta2/dt = u'(phi) dphi/dt.
    k = 2
    phi = tracks["swim"].pos_steps[k] * unit
    dphi = tracks["swim"].vel_steps_per_s[k] * unit
    assert MECH.joint_angles_derivative(phi)[0] * dphi == pytest.approx(np.asarray(d.velocities)[k, 1], rel=1e-10)
    np.testing.assert_allclose(tracks["stage"].pos_steps, pos[:, 0] / 1e-5)


def test_plan_round_trip_within_one_step_of_the_joint_path() -> None:
    d = mk()
    plan = plan_pulses(d, profile=PROTO, mechanism=MECH, policy="time_scale")
    samples = np.linspace(0.0, plan.duration_s, 5001)
    for name in ("stage", "swim"):
        motor = positions_from_schedule(plan.schedules[name], samples)
        assert np.max(np.abs(motor - evaluate_track(plan.tracks[name], samples))) <= 0.5 + 1e-6
    # Back to joint angles: the motor's position reproduces theta within one step's worth.
    phi = positions_from_schedule(plan.schedules["swim"], samples) * PROTO.swim.units_per_step
    theta_knots = np.asarray(d.positions)[:, 1]
    one_step = MECH.joint_angles_derivative(0.0)[0] * PROTO.swim.units_per_step
    at_knots = np.interp(np.asarray(d.t_s), samples, MECH.joint_angles_array(phi)[:, 0])
    assert np.max(np.abs(at_knots - theta_knots)) <= one_step


def test_timing_error_on_a_turnaround_just_past_a_boundary() -> None:
    unit = PROTO.swim.units_per_step
    u_peak = float(MECH.base_angle((0.5 + 1e-12) * unit))
    t = np.array([0.0, 1.0, 2.0])
    pos = np.column_stack((np.zeros(3), [0.0, u_peak, 0.0], [0.0, 2 * u_peak, 0.0]))
    traj = JointTrajectoryData(PROTO.joint_names, t, pos, np.zeros((3, 3)))
    with pytest.raises(TimingError, match=r"swim: dir_hold at step 1 \(t = 1.0000\d+ s\).*L297"):
        plan_pulses(traj, profile=PROTO, mechanism=MECH)
    # A caller that checks a larger schedule itself (the driver's splice) gets the schedule
    # unchecked: the turnaround's two steps, a step and its reversal, for it to refuse.
    plan = plan_pulses(traj, profile=PROTO, mechanism=MECH, check_timing=False)
    assert list(plan.schedules["swim"].directions) == [1, -1]
    assert check_schedule(plan.schedules["swim"], PROTO.swim.timing, pulse_width_s=PROTO.swim.timing.min_pulse_width_s)


def test_pulse_width_below_the_rule_is_a_timing_error() -> None:
    with pytest.raises(TimingError, match=r"stage: pulse_too_short at step 0 .* 1.000 us is below the limit 20.000 us"):
        plan_pulses(stage_traj(T4, 0.05, 5.0), profile=T4, mechanism=None, pulse_width_s={"stage": 1e-6})


def test_chunks_cover_the_schedule() -> None:
    s = plan_pulses(stage_traj(T4, 0.05, 5.0), profile=T4, mechanism=None).schedules["stage"]
    chunks = chunk_schedule(s, max_steps_per_chunk=1200, max_chunk_duration_s=10.0)
    assert [len(c.step_offsets_s) for c in chunks] == [1200, 1200, 1200, 1200, 200]
    assert [c.sequence for c in chunks] == [0, 1, 2, 3, 4] and [c.last for c in chunks] == [False] * 4 + [True]
    assert chunks[0].position_before == 0 and chunks[-1].position_after == 5000
    assert all(a.position_after == b.position_before for a, b in zip(chunks, chunks[1:]))
    np.testing.assert_allclose(np.concatenate([c.start_time_s + c.step_offsets_s for c in chunks]), s.times_s, atol=1e-12)
    by_time = chunk_schedule(s, max_steps_per_chunk=10_000, max_chunk_duration_s=1.0)
    assert all(c.step_offsets_s[-1] < 1.0 for c in by_time) and len(by_time) == 5
    empty = chunk_schedule(plan_pulses(stage_traj(T4, 0.0, 1.0), profile=T4, mechanism=None).schedules["stage"], max_steps_per_chunk=10, max_chunk_duration_s=1.0)
    assert len(empty) == 1 and empty[0].last and empty[0].step_offsets_s.size == 0


def test_motor_rate_limit_distinct_from_the_joint_limit() -> None:
    # A stage driver capped at 1000 steps/s: Eq 3.8 peaks at 1500 steps/s (0.015 m/s,
    # inside the 0.02 m/s joint limit), so the motor check fires, and scaling by 1.5 fixes it.
    slow = replace(T4, stage=replace(T4.stage, max_step_rate_hz=1000.0))
    traj = stage_traj(slow, 0.05, 5.0)
    with pytest.raises(LimitError, match=r"stage motor: step rate 1500 steps/s exceeds the limit 1000 steps/s by 500"):
        plan_pulses(traj, profile=slow, mechanism=None)
    plan = plan_pulses(traj, profile=slow, mechanism=None, policy="time_scale")
    assert plan.time_scale == pytest.approx(1.5, rel=1e-8)
    assert np.max(np.abs(plan.schedules["stage"].times_s - _eq38_closed_form(7.5))) < 1e-6


def test_start_positions_from_the_motor_counters() -> None:
    # The stage's counter says 0 and the track starts at 0: accepted; a counter 3 steps
    # away from the track's start is refused by the solver.
    traj = stage_traj(T4, 0.05, 5.0)
    plan = plan_pulses(traj, profile=T4, mechanism=None, start_positions_steps={"stage": 0})
    assert plan.schedules["stage"].start_position_steps == 0
    with pytest.raises(TrajectoryError, match="start_position_steps: got 3"):
        plan_pulses(traj, profile=T4, mechanism=None, start_positions_steps={"stage": 3})
