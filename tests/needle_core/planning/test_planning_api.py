"""Planner API: boundary conditions, limits, IK accuracy, validation messages."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from needle_core.ik import solve_ik_coupled
from needle_core.kinematics import tip_position
from needle_core.planning import Planner, PlannerConfig, PlanRequest
from needle_core.trajectory import check_limits

PROTO = Planner(config=PlannerConfig(profile="prototype"))
T4 = Planner(config=PlannerConfig(profile="thesis4"))
TARGET = (0.21, 0.0015)


def _theta(profile, phi):  # the mechanism's law written out from the profile's numbers
    m = profile.mechanism
    base = m.calibration_gain * np.arctan(m.crank_radius_m / m.moment_arm_m * np.sin(phi))
    return np.outer(base, np.asarray(m.joint_ratios))


@pytest.mark.parametrize("planner", [PROTO, T4], ids=["prototype", "thesis4"])
@pytest.mark.parametrize("strategy", ["cubic", "spline", "wave", "min_energy"])
def test_boundary_conditions_limits_and_endpoint(planner: Planner, strategy: str) -> None:
    if planner is T4 and strategy == "min_energy":
        target = (0.22, 0.004)
    else:
        target = (0.22, 0.002) if planner is T4 else TARGET
    r = planner.plan(PlanRequest(target_x_m=target[0], target_y_m=target[1], duration_s=3.0, strategy=strategy))
    assert r.success, r.message
    j = r.planned.joints
    np.testing.assert_allclose(j.knot_q[0], planner.home_q(), atol=1e-12)
    np.testing.assert_allclose(j.knot_qd[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(j.knot_qd[-1], 0.0, atol=1e-12)
    assert j.knot_t_s[0] == 0.0 and j.knot_t_s[-1] == pytest.approx(3.0, abs=1e-12)
    tip = tip_position(planner.profile.geometry.lengths_m, j.knot_q[-1])
    assert math.hypot(*(tip - np.asarray(target))) < 1e-6
    assert check_limits(j, limits=planner.profile.limits, names=planner.profile.joint_names, n_samples=2001) == []
    assert r.planned.tip_xy_m.shape == (j.knot_t_s.size, 2)
    assert math.isfinite(r.planned.bending_energy_j) and r.planned.bending_energy_j >= 0.0


@pytest.mark.parametrize("strategy", ["cubic", "spline", "wave"])
def test_coupled_knots_follow_the_mechanism_and_rebuild_within_1e9(strategy: str) -> None:
    r = PROTO.plan(PlanRequest(target_x_m=TARGET[0], target_y_m=TARGET[1], duration_s=2.0, strategy=strategy))
    assert r.success, r.message
    p = r.planned
    # every knot is theta = f(phi) for the actuator's phi at that time
    a = p.actuator.sample(p.joints.knot_t_s).q
    np.testing.assert_allclose(p.joints.knot_q[:, 1:], _theta(PROTO.profile, a[:, 1]), atol=1e-15)
    np.testing.assert_allclose(p.joints.knot_q[:, 0], a[:, 0], atol=1e-15)
    assert PROTO.mechanism_residual(p) <= PROTO.profile.mechanism.tolerance_rad
    # the Hermite rebuild equals the mapped actuator trajectory everywhere
    t = np.linspace(0.0, 2.0, 20001)
    exact_theta = _theta(PROTO.profile, p.actuator.sample(t).q[:, 1])
    rebuilt = p.joints.sample(t).q
    assert np.max(np.abs(rebuilt[:, 1:] - exact_theta)) < 1e-9
    assert np.max(np.abs(rebuilt[:, 0] - p.actuator.sample(t).q[:, 0])) < 1e-12


def test_independent_cubic_is_eq_3_7_exactly() -> None:
    r = T4.plan(PlanRequest(target_x_m=0.22, target_y_m=0.002, duration_s=4.0, strategy="cubic"))
    assert r.success, r.message
    j = r.planned.joints
    assert j.knot_t_s.size == 2  # one cubic segment: the rebuild is the cubic itself
    qf = j.knot_q[-1]
    t = np.linspace(0.0, 4.0, 101)
    s = t / 4.0
    expected = qf[None, :] * (3.0 * s**2 - 2.0 * s**3)[:, None]
    np.testing.assert_allclose(j.sample(t).q, expected, atol=1e-15)


def test_default_duration_is_distance_over_insertion_speed() -> None:
    r = PROTO.plan(PlanRequest(target_x_m=TARGET[0], target_y_m=TARGET[1]))
    assert r.success, r.message
    start = tip_position(PROTO.profile.geometry.lengths_m, PROTO.home_q())
    expected = math.hypot(TARGET[0] - start[0], TARGET[1] - start[1]) / 0.003
    assert r.planned.duration_s == pytest.approx(expected, rel=1e-12)


def test_default_duration_grows_until_limits_hold() -> None:
    fast = Planner(config=PlannerConfig(profile="prototype", insertion_speed_mps=0.02))
    r = fast.plan(PlanRequest(target_x_m=0.25, target_y_m=0.0))
    assert r.success, r.message
    # insertion 0.05 m: Eq 3.7 peaks at 1.5 d/T and 6 d/T^2, so T >= sqrt(6 * 0.05 / 0.05) = 2.449 s
    assert r.planned.duration_s >= math.sqrt(6.0 * 0.05 / 0.05) - 1e-9
    assert check_limits(r.planned.joints, limits=fast.profile.limits, names=fast.profile.joint_names) == []


def test_too_short_duration_names_joint_limit_excess_and_shortest() -> None:
    r = PROTO.plan(PlanRequest(target_x_m=0.25, target_y_m=0.0, duration_s=1.0))
    assert not r.success and r.planned is None
    # a 0.05 m insertion in 1 s: peak acceleration 6 * 0.05 / 1 = 0.3 m/s^2 against 0.05,
    # peak speed 1.5 * 0.05 / 1 = 0.075 m/s against 0.02: the speed needs T >= 1.5 * 0.05 / 0.02 = 3.75 s
    assert re.search(r"insertion: acceleration -?0.3 m/s\^2 exceeds limit -?0.05 m/s\^2 by 0.25 m/s\^2", r.message)
    assert "insertion: velocity 0.075 m/s exceeds limit 0.02 m/s by 0.055 m/s" in r.message
    shortest = float(re.search(r"shortest feasible duration is about ([0-9.]+) s", r.message).group(1))
    assert 3.75 <= shortest <= 3.75 * 1.05


@pytest.mark.parametrize(
    ("fields", "needle"),
    [
        (dict(target_x_m=float("nan"), target_y_m=0.0), "target.x: got nan, must be a finite number (m)"),
        (dict(target_x_m=0.21, target_y_m=float("inf")), "target.y: got inf, must be a finite number (m)"),
        (dict(target_x_m=0.21, target_y_m=0.0, target_z_m=0.01), "target.z: got 0.01, the rig is planar"),
        (dict(target_x_m=0.21, target_y_m=0.0, duration_s=-1.0), "duration: got -1.0, must be a finite time >= 0 s"),
        (dict(target_x_m=0.21, target_y_m=0.0, duration_s=1e6), "duration: got 1000000.0, exceeds limit 600 s"),
        (dict(target_x_m=0.21, target_y_m=0.0, strategy="zigzag"), "strategy: got 'zigzag', expected one of cubic"),
        (dict(target_x_m=0.05, target_y_m=0.0), "behind the needle base"),
        (dict(target_x_m=0.21, target_y_m=0.02), "outside the workspace by"),
        (dict(target_x_m=0.30, target_y_m=0.0), "insertion"),
    ],
)
def test_bad_requests_are_rejected_with_field_and_limit(fields: dict, needle: str) -> None:
    r = PROTO.plan(PlanRequest(**fields))
    assert not r.success and r.planned is None
    assert needle in r.message, r.message


def test_start_outside_limits_is_rejected() -> None:
    r = PROTO.plan(PlanRequest(target_x_m=0.21, target_y_m=0.0, start_q=(0.06, 0.0, 0.0)))
    assert not r.success and "start_q.insertion: got 0.06, outside the limits 0..0.05 m" in r.message


def test_warm_newton_ik_matches_solve_ik_coupled() -> None:
    act = PROTO.actuation
    for target in [(0.21, 0.0015), (0.205, -0.0025), (0.24, 0.0), (0.2012, 0.0028)]:
        fast = act.ik(np.asarray(target), seed=np.array([0.0, 0.3]))
        ref = solve_ik_coupled(profile=PROTO.profile, target_xy_m=target, mechanism=act.mechanism)
        assert fast[0] == pytest.approx(ref.q[0], abs=1e-12)
        assert fast[1] == pytest.approx(ref.motor_angle_rad, abs=1e-10)


def test_knot_hint_from_previous_plans_keeps_the_rebuild_within_1e9() -> None:
    planner = Planner(config=PlannerConfig(profile="prototype"))
    for target in [(0.25, 0.0), (0.205, 0.0028), (0.21, 0.0015), (0.2012, -0.0027), (0.21, 0.0015)]:
        r = planner.plan(PlanRequest(target_x_m=target[0], target_y_m=target[1]))
        assert r.success, r.message
        p = r.planned
        t = np.linspace(0.0, p.duration_s, 20001)
        exact = _theta(planner.profile, p.actuator.sample(t).q[:, 1])
        assert np.max(np.abs(p.joints.sample(t).q[:, 1:] - exact)) < 1e-9


def test_the_swim_motor_is_checked_on_the_published_knots_as_the_driver_rebuilds_it() -> None:
    # A motor move of 1.2 rad in 0.3 s from rest to rest as two constant accelerations of
    # 4 D / T^2 = 53.3 rad/s^2 (within the 62.8 rad/s^2 of 2000 steps/s^2). Published on its
    # two end knots only, the driver runs the cubic Hermite through them, whose acceleration is
    # 6 D / T^2 = 80 rad/s^2 at both ends: over the limit, though the trajectory is not.
    from needle_core.actuation import to_actuator_tracks, track_peaks
    from needle_core.actuation_validate import JointTrajectoryData
    from needle_core.planning.strategies import joint_hermite
    from needle_core.trajectory import HermiteTrajectory

    act = PROTO.actuation
    d, t = 1.2, 0.3
    motor = HermiteTrajectory(np.array([0.0, t / 2, t]), np.array([[0.0, -0.6], [0.0, 0.0], [0.0, 0.6]]),
                              np.array([[0.0, 0.0], [0.0, 2 * d / t], [0.0, 0.0]]))
    assert check_limits(motor, limits=act.limits, names=act.names) == []
    ends = motor.sample(np.array([0.0, t]))
    q, qd = act.to_joints(np.asarray(ends.q), np.asarray(ends.qd))
    sparse = HermiteTrajectory(np.array([0.0, t]), q, qd)
    swim = [v for v in PROTO.violations(sparse, motor) if v.joint == "swim_motor"]
    assert [v.kind for v in swim] == ["acceleration"]
    assert swim[0].value == pytest.approx(6 * d / t**2, rel=1e-9)
    # The same value as the driver's own rebuild from the joint knots (steps/s^2).
    tracks = to_actuator_tracks(JointTrajectoryData(PROTO.profile.joint_names, sparse.knot_t_s, sparse.knot_q,
                                                    sparse.knot_qd), profile=PROTO.profile, mechanism=act.mechanism)
    _, accel_steps = track_peaks(tracks["swim"])
    assert accel_steps * PROTO.profile.swim.units_per_step == pytest.approx(6 * d / t**2, rel=1e-6)
    # On the knots the planner itself places, the rebuild stays within the limit.
    dense = joint_hermite(act, motor, t0_s=0.0, tf_s=t)
    assert [v for v in PROTO.violations(dense, motor) if v.joint == "swim_motor"] == []


def test_the_knot_check_peaks_are_those_of_the_drivers_segment_peaks() -> None:
    # The planner's lean peak rate and acceleration of a cubic Hermite against
    # actuation_validate.segment_peaks (the driver's), on random knots.
    from needle_core.actuation_validate import segment_peaks
    from needle_core.planning.plan import _hermite_rate_peaks

    rng = np.random.default_rng(3)
    for _ in range(500):
        n = int(rng.integers(2, 12))
        t = np.cumsum(rng.uniform(0.01, 0.2, n))
        p, v = rng.normal(size=n), 5.0 * rng.normal(size=n)
        _, _, speed, accel = segment_peaks(t, p[:, None], v[:, None])
        assert _hermite_rate_peaks(t, p, v) == pytest.approx((float(speed[0]), float(accel[0])), rel=1e-9)
