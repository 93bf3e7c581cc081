"""The bar mechanism: geometry, derivatives, inverse, backlash and the Ch 6.2.3.1 fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.errors import MechanismError
from needle_core.mechanism import (
    MEASURED_CCW,
    MEASURED_CW,
    BacklashState,
    BarMechanism,
    apply_backlash,
    fit_calibration,
    tip_displacement_m,
)
from needle_core.profiles import load_profile

PROTO = load_profile("prototype")
GEOM = BarMechanism(crank_radius_m=0.004, moment_arm_m=0.004, joint_ratios=(1.0, 2.0))

# Table 6.3 (cm): rows alternate start and end of each run.
TABLE_CCW = [(14.6, 7.1), (12.4, 5.9), (14.5, 7.1), (12.4, 5.9), (14.5, 7.1), (12.3, 5.9), (14.4, 7.1), (12.5, 5.9),
             (14.6, 7.2), (12.5, 6.0), (14.7, 7.1), (12.4, 5.9), (14.6, 7.2), (12.5, 6.0), (14.7, 7.1), (12.5, 5.9),
             (14.5, 7.1), (12.4, 6.0), (14.5, 7.1), (12.4, 5.8), (14.5, 7.2), (12.5, 6.0), (14.6, 7.1), (12.4, 6.0)]
TABLE_CW = [(14.6, 15.9), (7.1, 9.5), (14.9, 15.9), (7.1, 9.7), (14.7, 15.9), (7.2, 9.6), (14.6, 15.9), (7.1, 9.8),
            (14.6, 16.0), (7.2, 9.8), (14.6, 15.9), (7.1, 9.7), (14.7, 16.0), (7.2, 9.8), (14.8, 15.9), (7.3, 9.8),
            (14.7, 15.9), (7.2, 9.8)]


def test_geometry_closed_forms() -> None:
    # r = a: theta_1 = atan(sin phi); at 30 deg that is atan(1/2); at the dead centre pi/4.
    np.testing.assert_allclose(GEOM.joint_angles(math.pi / 6), [math.atan(0.5), 2 * math.atan(0.5)], rtol=1e-14)
    np.testing.assert_allclose(GEOM.joint_angles(math.pi / 2), [math.pi / 4, math.pi / 2], rtol=1e-14)
    assert GEOM.n_revolute == 2 and GEOM.motor_angle_limits_rad == (-math.pi / 2, math.pi / 2)
    # Small angles: theta = G (r/a) phi ratio; a 2 mm arm doubles it.
    m = BarMechanism(crank_radius_m=0.004, moment_arm_m=0.002, joint_ratios=(1.0, 2.0, 3.0), calibration_gain=0.1)
    np.testing.assert_allclose(m.joint_angles(1e-6), [2e-7, 4e-7, 6e-7], rtol=1e-9)


def test_derivative_matches_finite_difference() -> None:
    m = BarMechanism.from_profile(PROTO)
    for phi in (-1.2, -0.3, 0.0, 0.7, 1.4):
        h = 1e-6
        fd = (m.joint_angles(phi + h) - m.joint_angles(phi - h)) / (2 * h)
        np.testing.assert_allclose(m.joint_angles_derivative(phi), fd, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(m.joint_angles_derivative(math.pi / 2), [0.0, 0.0], atol=1e-15)


def test_inverse_round_trip_and_vectorised_variants() -> None:
    m = BarMechanism.from_profile(PROTO)
    phi = np.linspace(-1.5, 1.5, 31)
    th = m.joint_angles_array(phi)
    assert th.shape == (31, 2)
    back, res = m.motor_angle_array(th)
    np.testing.assert_allclose(back, phi, atol=1e-10)
    assert np.max(res) < 1e-15
    for i in (0, 7, 30):
        np.testing.assert_allclose(m.joint_angles(phi[i]), th[i], rtol=1e-15)
        p1, r1 = m.motor_angle(th[i])
        assert p1 == pytest.approx(back[i], abs=1e-15) and r1 == pytest.approx(res[i], abs=1e-15)
    np.testing.assert_allclose(m.joint_angles_derivative_array(phi)[5], m.joint_angles_derivative(phi[5]))


def test_inconsistent_angles_give_the_least_squares_residual() -> None:
    # theta = (0.1, 0.1) with ratios 1:2: u* = (0.1 + 0.2) / 5 = 0.06, residual max(0.04, 0.02).
    phi, res = GEOM.motor_angle([0.1, 0.1])
    assert GEOM.joint_angles(phi)[0] == pytest.approx(0.06, abs=1e-14)
    assert res == pytest.approx(0.04, abs=1e-14)


def test_beyond_reach_clips_to_the_dead_centre() -> None:
    phi, res = GEOM.motor_angle([1.0, 2.0])
    assert phi == pytest.approx(math.pi / 2)
    assert res == pytest.approx(2.0 - math.pi / 2, abs=1e-12)


def test_chain_rule_motor_rate() -> None:
    m = BarMechanism.from_profile(PROTO)
    phi, dphi = 0.4, 0.3
    rates = m.joint_angles_derivative(phi) * dphi
    np.testing.assert_allclose(m.motor_angle_derivative([phi], rates[None, :]), [dphi], rtol=1e-12)


def test_independent_profile_has_no_bar_mechanism() -> None:
    with pytest.raises(MechanismError, match="'thesis4' is 'independent'"):
        BarMechanism.from_profile(load_profile("thesis4"))
    with pytest.raises(MechanismError, match="crank_radius_m: got -1"):
        BarMechanism(crank_radius_m=-1.0, moment_arm_m=0.004, joint_ratios=(1.0,))


def test_backlash_dead_band() -> None:
    b = 0.2
    s = BacklashState.engaged(motor_rad=0.0, backlash_rad=b, direction=1)
    assert s.output_rad == pytest.approx(-0.1)
    s = s.update(0.5)
    assert s.output_rad == pytest.approx(0.4)  # dragged, lagging b/2
    s2 = s.update(0.35)  # reversal inside the slack: output stays
    assert s2.output_rad == pytest.approx(0.4)
    s3 = s2.update(0.2)  # slack taken up after b: output follows
    assert s3.output_rad == pytest.approx(0.3)
    out, final = apply_backlash([0.5, 0.35, 0.2], state=BacklashState.engaged(motor_rad=0.0, backlash_rad=b, direction=1))
    np.testing.assert_allclose(out, [0.4, 0.4, 0.3])
    assert final == s3


def test_fit_reproduces_both_magnitudes_and_the_profile_values() -> None:
    fit = fit_calibration(PROTO)
    assert fit.motor_travel_rad == pytest.approx(50 * math.radians(1.8))
    assert abs(fit.magnitude_residual_m[0]) < 1e-9 and abs(fit.magnitude_residual_m[1]) < 1e-9
    assert PROTO.mechanism.calibration_gain == pytest.approx(fit.gain, rel=1e-12)
    assert PROTO.mechanism.backlash_rad == pytest.approx(fit.backlash_rad, rel=1e-12)
    assert "Ch 6.2.3.1" in PROTO.mechanism.calibration_source
    # The 2.1 deg LabVIEW unit gives another fit (105 deg passes the dead centre).
    alt = fit_calibration(PROTO, step_unit="command_unit")
    assert alt.motor_travel_rad == pytest.approx(math.radians(105.0))
    assert alt.gain != pytest.approx(fit.gain, rel=1e-3)


def test_backlash_explains_the_asymmetry() -> None:
    m = BarMechanism.from_profile(PROTO)
    travel = 50 * PROTO.swim.full_step_rad
    # Clockwise run with the slack already taken up clockwise (+).
    s = BacklashState.engaged(motor_rad=0.5 * m.backlash_rad, backlash_rad=m.backlash_rad, direction=1)
    cw = s.update(s.motor_rad + travel).output_rad
    # Counter-clockwise run starting from the same straight needle, just after a clockwise approach.
    ccw = s.update(s.motor_rad - travel).output_rad
    assert cw == pytest.approx(travel) and ccw == pytest.approx(-(travel - m.backlash_rad))
    assert np.linalg.norm(tip_displacement_m(PROTO, m, cw)) == pytest.approx(MEASURED_CW.magnitude_m, rel=1e-9)
    assert np.linalg.norm(tip_displacement_m(PROTO, m, ccw)) == pytest.approx(MEASURED_CCW.magnitude_m, rel=1e-9)


def test_x_components_are_not_explained_by_the_kinematics() -> None:
    fit = fit_calibration(PROTO)
    # Measured x: +1.32 mm (CW) and -2.37 mm (CCW); bending only shortens the needle by < 0.05 mm.
    assert MEASURED_CW.xy_m[0] == pytest.approx(1.3166e-3, rel=1e-3)
    assert MEASURED_CCW.xy_m[0] == pytest.approx(-2.3705e-3, rel=1e-3)
    assert -5e-5 < fit.model_cw_m[0] < 0.0 and -5e-5 < fit.model_ccw_m[0] < 0.0
    assert abs(fit.vector_residual_m[0][0]) > 1.3e-3 and abs(fit.vector_residual_m[1][0]) > 2.3e-3
    # The model's two directions are (nearly) opposite; the measured ones are 108 deg apart,
    # so no rotation of the world frame fits both better than about 35 deg each.
    assert math.degrees(fit.best_frame_direction_residual_rad) == pytest.approx(35.3, abs=0.2)
    assert math.degrees(abs(fit.direction_residual_rad[1])) > 90.0


def test_which_run_is_clockwise() -> None:
    # Ch 6.2.2: the 143 deg target needs counter-clockwise, the 49 deg target clockwise
    # rotation; the nearer measured directions are 171 deg and 63 deg respectively.
    def gap(a: float, b: float) -> float:
        return abs(math.degrees(math.atan2(math.sin(math.radians(a - b)), math.cos(math.radians(a - b)))))

    assert MEASURED_CCW.rotation == "counter-clockwise" and math.degrees(MEASURED_CCW.angle_rad) == pytest.approx(171.0)
    assert gap(143, 171) < gap(143, 63) and gap(49, 63) < gap(49, 171)


def test_table_6_3_raw_pairs_do_not_reproduce_the_reported_vectors() -> None:
    ccw = np.asarray(TABLE_CCW)
    cw = np.asarray(TABLE_CW)
    d_ccw = (ccw[1::2] - ccw[0::2]).mean(axis=0)
    d_cw = (cw[1::2] - cw[0::2]).mean(axis=0)
    # Counter-clockwise: 2.44 units, read as mm close to the reported 2.4 mm, but at
    # 209 deg (end minus start), 38 deg from the reported 171 deg (29 deg the other way round).
    assert np.linalg.norm(d_ccw) == pytest.approx(2.44, abs=0.01)
    assert math.degrees(math.atan2(d_ccw[1], d_ccw[0])) % 360 == pytest.approx(209.3, abs=0.2)
    # Clockwise: 9.75 units at 219.5 deg: neither 2.9 mm nor 63 deg in any reading (cm or mm).
    assert np.linalg.norm(d_cw) == pytest.approx(9.75, abs=0.01)
    assert math.degrees(math.atan2(d_cw[1], d_cw[0])) % 360 == pytest.approx(219.5, abs=0.2)
    for scale in (1e-2, 1e-3):
        assert abs(np.linalg.norm(d_cw) * scale - MEASURED_CW.magnitude_m) > 6e-3
    for d, reported in ((d_ccw, MEASURED_CCW), (d_cw, MEASURED_CW)):
        ang = math.degrees(math.atan2(d[1], d[0])) % 360.0
        for cand in (ang, (ang + 180.0) % 360.0):
            assert abs(cand - math.degrees(reported.angle_rad)) > 20.0


def test_a_non_finite_joint_angle_gives_a_non_finite_motor_angle_and_residual() -> None:
    # One set of angles is fitted in float arithmetic; a NaN must not vanish in a max() there.
    for bad in ([math.nan, 0.1], [0.1, math.nan], [math.inf, 0.0]):
        phi, res = GEOM.motor_angle(bad)
        assert not (math.isfinite(phi) and math.isfinite(res))
    with pytest.raises(MechanismError, match="expected"):
        GEOM.motor_angle([0.1, 0.2, 0.3])
