"""Inverse kinematics: FK(IK(target)) round trips and the reasons given for unreachable targets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from needle_core.errors import InputError, UnreachableError
from needle_core.ik import (
    CoupledMechanism,
    IkResult,
    motor_angle_limits,
    solve_ik,
    solve_ik_coupled,
    solve_ik_for_profile,
)
from needle_core.kinematics import forward_kinematics
from needle_core.profiles import load_profile

TOL = 1e-9


class LinearTestMechanism:
    """TEST DOUBLE, not the rig's bar mechanism: theta_j = r_j * phi within a motor travel."""

    def __init__(self, ratios: tuple[float, ...], limits_rad: tuple[float, float]) -> None:
        self._r = np.asarray(ratios, dtype=np.float64)
        self.n_revolute = len(ratios)
        self.motor_angle_limits_rad = limits_rad

    def joint_angles(self, motor_angle_rad: float) -> NDArray[np.float64]:
        return self._r * motor_angle_rad

    def joint_angles_derivative(self, motor_angle_rad: float) -> NDArray[np.float64]:
        return self._r.copy()


class MethodLimitsMechanism(LinearTestMechanism):
    """TEST DOUBLE exposing the motor travel as a method rather than an attribute."""

    def __init__(self, ratios: tuple[float, ...], limits_rad: tuple[float, float]) -> None:
        super().__init__(ratios, limits_rad)
        limits = self.motor_angle_limits_rad
        del self.motor_angle_limits_rad
        self._limits = limits

    def motor_angle_limits_rad(self) -> tuple[float, float]:  # type: ignore[override]
        return self._limits


def _limits(name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    p = load_profile(name)
    return np.asarray(p.limits.position_min), np.asarray(p.limits.position_max)


def _check(result: IkResult, target: NDArray[np.float64], name: str) -> None:
    p = load_profile(name)
    tip = forward_kinematics(p.geometry.lengths_m, result.q).tip
    assert math.hypot(tip.x_m - target[0], tip.y_m - target[1]) <= TOL
    assert result.residual_m <= TOL
    lo, hi = _limits(name)
    assert np.all(result.q >= lo) and np.all(result.q <= hi)


def test_round_trip_random_in_limit_configurations() -> None:
    p = load_profile("thesis4")
    lo, hi = _limits("thesis4")
    rng = np.random.default_rng(7)
    for _ in range(30):
        q = rng.uniform(lo, hi)
        tip = forward_kinematics(p.geometry.lengths_m, q).tip
        target = np.array([tip.x_m, tip.y_m])
        result = solve_ik(profile=p, target_xy_m=target)
        _check(result, target, "thesis4")
        # Minimum bending: never more bent than the configuration the target came from.
        assert float(result.q[1:] @ result.q[1:]) <= float(q[1:] @ q[1:]) + 1e-9


def test_round_trip_with_heading_recovers_the_pose() -> None:
    p = load_profile("thesis4")
    lo, hi = _limits("thesis4")
    rng = np.random.default_rng(8)
    for _ in range(20):
        q = rng.uniform(lo, hi)
        tip = forward_kinematics(p.geometry.lengths_m, q).tip
        target = np.array([tip.x_m, tip.y_m])
        result = solve_ik(profile=p, target_xy_m=target, heading_rad=tip.heading_rad)
        _check(result, target, "thesis4")
        assert abs(result.tip.heading_rad - tip.heading_rad) <= TOL


def test_eq_3_8_endpoint_is_reached_with_no_more_bending() -> None:
    p = load_profile("thesis4")
    q_f = np.array([0.05, 0.01, 0.02, 0.03])
    tip = forward_kinematics(p.geometry.lengths_m, q_f).tip
    result = solve_ik(profile=p, target_xy_m=(tip.x_m, tip.y_m), heading_rad=tip.heading_rad)
    _check(result, np.array([tip.x_m, tip.y_m]), "thesis4")
    assert float(result.q[1:] @ result.q[1:]) <= float(q_f[1:] @ q_f[1:]) + 1e-12


def test_straight_target_needs_no_bending() -> None:
    p = load_profile("thesis4")
    result = solve_ik(profile=p, target_xy_m=(0.22, 0.0))
    np.testing.assert_allclose(result.q, [0.02, 0.0, 0.0, 0.0], atol=1e-9)


def test_seed_is_accepted_and_wrong_seed_length_is_rejected() -> None:
    p = load_profile("thesis4")
    tip = forward_kinematics(p.geometry.lengths_m, [0.01, 0.2, 0.1, -0.1]).tip
    result = solve_ik(profile=p, target_xy_m=(tip.x_m, tip.y_m), q_seed=[0.01, 0.2, 0.1, -0.1])
    _check(result, np.array([tip.x_m, tip.y_m]), "thesis4")
    with pytest.raises(InputError, match="q_seed"):
        solve_ik(profile=p, target_xy_m=(tip.x_m, tip.y_m), q_seed=[0.0, 0.0])


def test_beyond_reach_reports_the_distance_outside_the_workspace() -> None:
    p = load_profile("thesis4")
    # Straight needle at full stroke: tip at x = 0.05 + 0.2 = 0.25 m; 0.3 m is 0.05 m beyond.
    with pytest.raises(UnreachableError, match=r"outside the workspace by 0\.05 m"):
        solve_ik(profile=p, target_xy_m=(0.30, 0.0))
    # Straight up from the first joint at x = 0.05..0.10 m: radius 0.15 m, so y = 0.2 is 0.05 m out.
    with pytest.raises(UnreachableError, match=r"outside the workspace by 0\.05 m"):
        solve_ik(profile=p, target_xy_m=(0.075, 0.20))


def test_behind_the_base_is_named() -> None:
    p = load_profile("thesis4")
    # The first revolute joint is at x >= 0.05 m; x = 0.03 m is 0.02 m behind it.
    with pytest.raises(UnreachableError, match=r"behind the needle base: 0\.02 m behind"):
        solve_ik(profile=p, target_xy_m=(0.03, 0.0))


def test_joint_limit_blocking_names_the_joint_and_the_excess() -> None:
    p = load_profile("thesis4")
    # Straight ahead with the tip turned 1 rad: the links must bend beyond +-0.5 rad.
    with pytest.raises(UnreachableError) as info:
        solve_ik(profile=p, target_xy_m=(0.20, 0.0), heading_rad=1.0)
    msg = str(info.value)
    assert "blocked by joint limits" in msg
    assert "exceeds limit 0.5 rad by" in msg or "below limit -0.5 rad by" in msg
    # Reachable with free angles (inside the 0.15 m radius) but not within +-0.5 rad per joint.
    with pytest.raises(UnreachableError, match=r"blocked by joint limits \(least excess shown\): theta"):
        solve_ik(profile=p, target_xy_m=(0.10, 0.10))


def test_solve_ik_refuses_a_coupled_profile() -> None:
    with pytest.raises(InputError, match="solve_ik_coupled"):
        solve_ik(profile=load_profile("prototype"), target_xy_m=(0.2, 0.0))


def _proto_mech() -> LinearTestMechanism:
    # Ratios 1:2 like the prototype's joint_ratios; +-0.3 rad of motor keeps theta3 within 0.6 rad.
    return LinearTestMechanism((1.0, 2.0), (-0.3, 0.3))


def test_coupled_round_trip() -> None:
    p = load_profile("prototype")
    mech = _proto_mech()
    assert isinstance(mech, CoupledMechanism)
    rng = np.random.default_rng(5)
    for _ in range(30):
        phi = rng.uniform(-0.3, 0.3)
        x = rng.uniform(0.0, 0.05)
        q = np.concatenate(([x], mech.joint_angles(phi)))
        tip = forward_kinematics(p.geometry.lengths_m, q).tip
        target = np.array([tip.x_m, tip.y_m])
        result = solve_ik_coupled(profile=p, target_xy_m=target, mechanism=mech, seed=phi)
        _check(result, target, "prototype")
        assert result.motor_angle_rad is not None
        np.testing.assert_allclose(result.q[1:], mech.joint_angles(result.motor_angle_rad), atol=1e-15)
        # y(phi) is monotonic on this travel, so the motor angle and insertion are unique.
        assert result.motor_angle_rad == pytest.approx(phi, abs=1e-9)
        assert result.q[0] == pytest.approx(x, abs=1e-9)


def test_coupled_motor_limits_as_a_method() -> None:
    p = load_profile("prototype")
    mech = MethodLimitsMechanism((1.0, 2.0), (-0.3, 0.3))
    assert motor_angle_limits(mech) == (-0.3, 0.3)
    q = np.concatenate(([0.02], mech.joint_angles(0.1)))
    tip = forward_kinematics(p.geometry.lengths_m, q).tip
    result = solve_ik_coupled(profile=p, target_xy_m=(tip.x_m, tip.y_m), mechanism=mech)
    assert result.motor_angle_rad == pytest.approx(0.1, abs=1e-9)


def test_coupled_unreachable_reasons() -> None:
    p = load_profile("prototype")
    lengths = p.geometry.lengths_m
    mech = _proto_mech()
    # The motor limit: the height reached at phi = 0.35 rad needs 0.05 rad beyond +0.3 rad.
    y_035 = float(np.sum(lengths[1:] * np.sin(np.cumsum([0.35, 0.70]))))
    with pytest.raises(UnreachableError, match=r"motor limit: motor angle 0\.35 rad is beyond limit 0\.3 rad by 0\.05 rad"):
        solve_ik_coupled(profile=p, target_xy_m=(0.15, y_035), mechanism=mech)
    # Too high for any motor angle (the mechanism folds back before y reaches 0.2 m).
    with pytest.raises(UnreachableError, match="outside the workspace by"):
        solve_ik_coupled(profile=p, target_xy_m=(0.1, 0.3), mechanism=LinearTestMechanism((1.0, 2.0), (-3.0, 3.0)))
    # The insertion: y = 0 needs phi = 0, so x = 0.30 m needs 0.10 m more than the straight needle's 0.20 m.
    with pytest.raises(UnreachableError, match=r"outside the workspace by 0\.05 m: insertion: 0\.1 m exceeds limit 0\.05 m"):
        solve_ik_coupled(profile=p, target_xy_m=(0.30, 0.0), mechanism=mech)
    with pytest.raises(UnreachableError, match=r"behind the needle base: insertion would be -0\.05 m"):
        solve_ik_coupled(profile=p, target_xy_m=(0.15, 0.0), mechanism=mech)
    # Joint limit of the profile (theta3 within +-0.6 rad) tighter than the motor travel.
    wide = LinearTestMechanism((1.0, 2.0), (-0.5, 0.5))
    y_04 = float(np.sum(lengths[1:] * np.sin(np.cumsum([0.4, 0.8]))))
    x_04 = 0.02 + lengths[0] + float(np.sum(lengths[1:] * np.cos(np.cumsum([0.4, 0.8]))))
    with pytest.raises(UnreachableError, match=r"joint limit at motor angle 0\.4 rad: theta3: 0\.8 rad exceeds limit 0\.6 rad by 0\.2 rad"):
        solve_ik_coupled(profile=p, target_xy_m=(x_04, y_04), mechanism=wide)


def test_dispatch_on_profile_coupling() -> None:
    t4 = load_profile("thesis4")
    r = solve_ik_for_profile(profile=t4, target_xy_m=(0.2, 0.03))
    assert r.motor_angle_rad is None and r.residual_m <= TOL
    proto = load_profile("prototype")
    with pytest.raises(InputError, match="mechanism"):
        solve_ik_for_profile(profile=proto, target_xy_m=(0.2, 0.0))
    r = solve_ik_for_profile(profile=proto, target_xy_m=(0.21, 0.0), mechanism=_proto_mech())
    assert r.motor_angle_rad == pytest.approx(0.0, abs=1e-12)
    assert r.q[0] == pytest.approx(0.01, abs=1e-12)


def test_bad_target_is_an_input_error() -> None:
    with pytest.raises(InputError, match="target_xy_m"):
        solve_ik(profile=load_profile("thesis4"), target_xy_m=(0.2, math.nan))


def test_the_root_grid_is_the_same_evaluated_at_once_or_one_angle_at_a_time() -> None:
    # A mechanism with joint_angles_array has its whole grid evaluated in one numpy pass; one
    # without it (only the protocol) one angle at a time, in float arithmetic (math.atan, not
    # numpy's). The same heights to rounding, the same roots, the same answer.
    from needle_core import ik_coupled
    from needle_core.mechanism import BarMechanism
    from needle_core.profiles import load_profile

    prof = load_profile("prototype")
    mech = BarMechanism.from_profile(prof)

    class ProtocolOnly:
        n_revolute = mech.n_revolute
        motor_angle_limits_rad = mech.motor_angle_limits_rad

        def joint_angles(self, p: float):  # type: ignore[no-untyped-def]
            return mech.joint_angles(p)

        def joint_angles_derivative(self, p: float):  # type: ignore[no-untyped-def]
            return mech.joint_angles_derivative(p)

    grid = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 401)
    lengths = prof.geometry.lengths_m
    np.testing.assert_allclose(ik_coupled._grid_heights(lengths, mech, grid),
                               ik_coupled._grid_heights(lengths, ProtocolOnly(), grid), rtol=1e-14, atol=1e-18)
    for target in ([0.23, 0.001], [0.21, -0.002], [0.25, 0.0]):
        a = ik_coupled.solve_ik_coupled(profile=prof, target_xy_m=target, mechanism=mech, seed=0.1)
        b = ik_coupled.solve_ik_coupled(profile=prof, target_xy_m=target, mechanism=ProtocolOnly(), seed=0.1)
        np.testing.assert_allclose(a.q, b.q, rtol=0.0, atol=1e-14)
        assert a.residual_m < 1e-9
