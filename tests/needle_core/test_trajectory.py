"""Trajectories against Eq 3.7-3.8's printed coefficients, closed forms and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.errors import TrajectoryError
from needle_core.profiles import Limits
from needle_core.trajectory import (
    HermiteTrajectory,
    PiecewiseCubic,
    check_limits,
    clamped_spline,
    rest_to_rest,
    splice,
    thesis_eq_3_8,
    thesis_eq_3_8_literal,
)

QF = np.array([0.05, 0.01, 0.02, 0.03])  # Eq 3.8
NAMES = ("insertion", "theta2", "theta3", "theta4")


def _wide_limits(n: int = 4) -> Limits:
    return Limits((-10.0,) * n, (10.0,) * n, (10.0,) * n, (10.0,) * n)


def test_eq_3_8_coefficients_are_3_over_25_and_2_over_125_of_qf() -> None:
    traj = thesis_eq_3_8()
    np.testing.assert_allclose(traj.a2, 3.0 / 25.0 * QF, rtol=0, atol=1e-17)
    np.testing.assert_allclose(traj.a3, -2.0 / 125.0 * QF, rtol=0, atol=1e-17)
    t = np.linspace(0.0, 5.0, 11)
    expected = 3.0 / 25.0 * QF * t[:, None] ** 2 - 2.0 / 125.0 * QF * t[:, None] ** 3
    np.testing.assert_allclose(traj.sample(t).q, expected, atol=1e-16)


def test_eq_3_8_meets_its_boundary_conditions() -> None:
    s = thesis_eq_3_8().sample(np.array([0.0, 5.0]))
    np.testing.assert_allclose(s.q[0], 0.0, atol=1e-18)
    np.testing.assert_allclose(s.q[1], QF, atol=1e-16)
    np.testing.assert_allclose(s.qd, 0.0, atol=1e-16)


def test_printed_theta2_line_ends_at_0_05_and_still_moving() -> None:
    printed = {p.joint: p for p in thesis_eq_3_8_literal()}
    th2 = printed["theta2"]
    # 3/25 * 0.01 * 25 + 2/125 * 0.01 * 125 = 0.03 + 0.02
    assert th2.position(5.0) == pytest.approx(0.05, abs=1e-15)
    # 2 * 0.0012 * 5 + 3 * 0.00016 * 25 = 0.024 rad/s
    assert th2.velocity(5.0) == pytest.approx(0.024, abs=1e-15)
    ours = thesis_eq_3_8().sample(5.0)
    assert ours.q[1] == pytest.approx(0.01, abs=1e-16)
    assert ours.qd[1] == pytest.approx(0.0, abs=1e-16)
    for name, qf in zip(("insertion", "theta3", "theta4"), (0.05, 0.02, 0.03)):
        assert printed[name].position(5.0) == pytest.approx(qf, abs=1e-15)
        assert printed[name].velocity(5.0) == pytest.approx(0.0, abs=1e-15)


def test_sample_shapes_and_clamping() -> None:
    traj = rest_to_rest(q0=[0.01, 0.0], qf=[0.03, -0.2], tf_s=2.0)
    assert traj.sample(1.0).q.shape == (2,)
    s = traj.sample(np.array([-1.0, 0.5, 3.0]))
    assert s.q.shape == (3, 2)
    np.testing.assert_allclose(s.q[0], [0.01, 0.0])
    np.testing.assert_allclose(s.q[2], [0.03, -0.2])
    np.testing.assert_allclose(s.qd[[0, 2]], 0.0)
    np.testing.assert_allclose(s.qdd[[0, 2]], 0.0)


def test_derivatives_match_finite_differences() -> None:
    traj = rest_to_rest(q0=[0.0, 0.1], qf=[0.05, -0.3], tf_s=3.0)
    t = np.linspace(0.2, 2.8, 9)
    h = 1e-6
    s = traj.sample(t)
    np.testing.assert_allclose(s.qd, (traj.sample(t + h).q - traj.sample(t - h).q) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(s.qdd, (traj.sample(t + h).qd - traj.sample(t - h).qd) / (2 * h), atol=1e-8)


def test_clamped_spline_reproduces_a_cubic_exactly() -> None:
    # A C2 spline with the true end slopes reproduces any cubic: an independent closed form.
    def cubic(t: np.ndarray) -> np.ndarray:
        return np.column_stack((0.1 - 0.2 * t + 0.05 * t**3, 0.3 * t**2 - 0.1 * t**3))

    def dcubic(t: float) -> np.ndarray:
        return np.array([-0.2 + 0.15 * t**2, 0.6 * t - 0.3 * t**2])

    tk = np.array([0.0, 0.7, 1.5, 2.0, 3.1])
    sp = clamped_spline(t_knots_s=tk, q_knots=cubic(tk), v0=dcubic(0.0), vf=dcubic(3.1))
    t = np.linspace(0.0, 3.1, 57)
    np.testing.assert_allclose(sp.sample(t).q, cubic(t), atol=1e-13)


def test_clamped_spline_is_c2_and_rests_at_the_ends() -> None:
    tk = np.array([0.0, 1.0, 2.5, 4.0])
    qk = np.array([[0.0, 0.0], [0.02, 0.1], [0.01, -0.05], [0.05, 0.2]])
    sp = clamped_spline(t_knots_s=tk, q_knots=qk)
    np.testing.assert_allclose(sp.sample(tk).q, qk, atol=1e-15)
    np.testing.assert_allclose(sp.sample(np.array([0.0, 4.0])).qd, 0.0, atol=1e-14)
    eps = 1e-9
    for tj in tk[1:-1]:
        left, right = sp.sample(tj - eps), sp.sample(tj + eps)
        np.testing.assert_allclose(left.qdd, right.qdd, atol=1e-6)


def test_hermite_from_samples_of_a_cubic_is_exact_and_coefficients_rebuild_it() -> None:
    traj = rest_to_rest(q0=np.zeros(4), qf=QF, tf_s=5.0)
    herm = HermiteTrajectory.from_samples(traj, [0.0, 0.4, 2.2, 3.9, 5.0])
    t = np.linspace(0.0, 5.0, 101)
    a, b = herm.sample(t), traj.sample(t)
    np.testing.assert_allclose(a.q, b.q, atol=1e-16)
    np.testing.assert_allclose(a.qd, b.qd, atol=1e-16)
    np.testing.assert_allclose(a.qdd, b.qdd, atol=1e-15)
    breaks, c = herm.segment_coefficients()
    seg = np.searchsorted(breaks, 3.0) - 1
    tau = 3.0 - breaks[seg]
    q = c[seg, 0] + c[seg, 1] * tau + c[seg, 2] * tau**2 + c[seg, 3] * tau**3
    np.testing.assert_allclose(q, traj.sample(3.0).q, atol=1e-16)


def test_hermite_honours_knot_positions_and_velocities() -> None:
    t = np.array([0.0, 1.0, 1.5, 3.0])
    q = np.array([[0.0], [0.2], [0.1], [0.4]])
    qd = np.array([[0.0], [0.3], [-0.2], [0.0]])
    s = HermiteTrajectory(t, q, qd).sample(t)
    np.testing.assert_allclose(s.q, q, atol=1e-15)
    np.testing.assert_allclose(s.qd, qd, atol=1e-14)


def test_splice_keeps_the_old_trajectory_and_is_c1_at_the_splice() -> None:
    old = rest_to_rest(q0=np.zeros(2), qf=[0.05, 0.2], tf_s=5.0)
    new = HermiteTrajectory([0.0, 3.0, 6.0], [[0.0, 0.0], [0.03, -0.1], [0.04, -0.3]], np.zeros((3, 2)))
    out = splice(old, new, t_splice_s=2.0)
    t = np.linspace(0.0, 2.0, 41)
    np.testing.assert_allclose(out.sample(t).q, old.sample(t).q, atol=1e-16)
    np.testing.assert_allclose(out.sample(t).qd, old.sample(t).qd, atol=1e-15)
    eps = 1e-9
    for field in ("q", "qd"):
        np.testing.assert_allclose(getattr(out.sample(2.0 + eps), field), getattr(old.sample(2.0), field), atol=1e-8)
    np.testing.assert_allclose(out.sample(np.array([3.0, 6.0])).q, [[0.03, -0.1], [0.04, -0.3]], atol=1e-15)
    assert out.tf_s == 6.0


def test_splice_needs_a_knot_after_the_splice() -> None:
    old = rest_to_rest(q0=[0.0], qf=[1.0], tf_s=5.0)
    new = HermiteTrajectory([0.0, 1.0], [[0.0], [1.0]], [[0.0], [0.0]])
    with pytest.raises(TrajectoryError, match="t_splice_s"):
        splice(old, new, t_splice_s=2.0)


def test_check_limits_finds_the_analytic_peaks_of_a_rest_to_rest_cubic() -> None:
    traj = thesis_eq_3_8()
    assert check_limits(traj, limits=_wide_limits(), names=NAMES) == []
    # Peak speed 1.5 qf/tf at tf/2, peak acceleration 6 qf/tf^2 at the ends.
    vpk, apk = 1.5 * QF / 5.0, 6.0 * QF / 25.0
    lim = Limits((-1.0,) * 4, (1.0,) * 4, tuple(0.9 * vpk), tuple(0.9 * apk))
    found = {(v.joint, v.kind): v for v in check_limits(traj, limits=lim, names=NAMES)}
    for i, name in enumerate(NAMES):
        v = found[(name, "velocity")]
        assert v.t_s == pytest.approx(2.5, abs=1e-12)
        assert v.value == pytest.approx(vpk[i], rel=1e-12)
        assert v.excess == pytest.approx(0.1 * vpk[i], rel=1e-9)
        a = found[(name, "acceleration")]
        assert abs(a.value) == pytest.approx(apk[i], rel=1e-12)
        assert a.t_s in (0.0, 5.0)
    assert "theta3" in found[("theta3", "velocity")].message and "exceeds limit" in found[("theta3", "velocity")].message


def test_check_limits_catches_a_position_overshoot_between_knots() -> None:
    # Knots inside the range but a steep knot velocity makes the cubic overshoot 0.47 between them.
    herm = HermiteTrajectory([0.0, 1.0], [[0.0], [0.45]], [[2.0], [0.0]])
    lim = Limits((-1.0,), (0.47,), (10.0,), (100.0,))
    dense = herm.sample(np.linspace(0.0, 1.0, 200001)).q[:, 0]
    (v,) = check_limits(herm, limits=lim, names=("theta2",))
    assert v.kind == "position"
    assert v.value == pytest.approx(dense.max(), abs=1e-9)
    assert v.excess == pytest.approx(dense.max() - 0.47, abs=1e-9)


def test_bad_trajectories_raise_trajectory_error() -> None:
    with pytest.raises(TrajectoryError, match="tf_s"):
        rest_to_rest(q0=[0.0], qf=[1.0], tf_s=0.0)
    with pytest.raises(TrajectoryError, match="finite"):
        rest_to_rest(q0=[0.0], qf=[float("nan")], tf_s=1.0)
    with pytest.raises(TrajectoryError, match="increasing"):
        HermiteTrajectory([0.0, 0.0], [[0.0], [1.0]], [[0.0], [0.0]])
    with pytest.raises(TrajectoryError, match="shape"):
        PiecewiseCubic([0.0, 1.0], np.zeros((2, 4, 1)))
    with pytest.raises(TrajectoryError, match="finite"):
        thesis_eq_3_8().sample(float("nan"))
