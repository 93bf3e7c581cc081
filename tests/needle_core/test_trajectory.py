"""Trajectories against Eq 3.7-3.8's printed coefficients, closed forms and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from needle_core.errors import TrajectoryError
from needle_core.profiles import Limits
from needle_core.trajectory import (
    HermiteTrajectory,
    PiecewiseCubic,
    TrajSample,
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


def _random_piecewise(seed: int, k: int = 7, n: int = 3) -> tuple[np.ndarray, np.ndarray, PiecewiseCubic]:
    rng = np.random.default_rng(seed)
    b = np.concatenate(([0.3], 0.3 + np.cumsum(rng.uniform(0.05, 0.7, k - 1))))
    c = rng.normal(size=(k - 1, 4, n))
    return b, c, PiecewiseCubic(b, c)


def _poly_by_hand(b: np.ndarray, c: np.ndarray, t: float) -> tuple[list[float], list[float], list[float]]:
    """q, qd, qdd at one time from the power series, joint by joint in plain floats (clamped outside)."""
    tc = min(max(t, float(b[0])), float(b[-1]))
    s = max(i for i in range(b.size - 1) if float(b[i]) <= tc)
    tau = tc - float(b[s])
    inside = float(b[0]) <= t <= float(b[-1])
    q, qd, qdd = [], [], []
    for j in range(c.shape[2]):
        a0, a1, a2, a3 = (float(c[s, i, j]) for i in range(4))
        q.append(a0 + a1 * tau + a2 * tau**2 + a3 * tau**3)
        qd.append(a1 + 2.0 * a2 * tau + 3.0 * a3 * tau**2 if inside else 0.0)
        qdd.append(2.0 * a2 + 6.0 * a3 * tau if inside else 0.0)
    return q, qd, qdd


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_vector_single_and_scalar_sampling_match_the_power_series_point_by_point(seed: int) -> None:
    b, c, traj = _random_piecewise(seed)
    rng = np.random.default_rng(seed + 10)
    # Inside, at every breakpoint, and on both sides outside.
    t = np.concatenate((rng.uniform(b[0] - 0.5, b[-1] + 0.5, 40), b, [b[0] - 1e-9, b[-1] + 1e-9]))
    vec = traj.sample(t)
    for i, ti in enumerate(t):
        want = _poly_by_hand(b, c, float(ti))
        for got in (traj.sample(float(ti)), traj.sample(np.array([ti]))):
            row = (got.q, got.qd, got.qdd) if got.q.ndim == 1 else (got.q[0], got.qd[0], got.qdd[0])
            for g, w in zip(row, want):
                np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)
        for g, w in zip((vec.q[i], vec.qd[i], vec.qdd[i]), want):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)
    assert traj.sample(float(t[0])).q.shape == (3,) and traj.sample(t[:1]).q.shape == (1, 3)
    with pytest.raises(TrajectoryError, match=r"t_s: every value must be finite, got \[nan\]"):
        traj.sample(float("nan"))


def test_with_first_knot_equals_rebuilding_from_the_changed_knots() -> None:
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.1, 0.5, 9))
    q, qd = rng.normal(size=(9, 3)), rng.normal(size=(9, 3))
    q0, qd0 = rng.normal(size=3), rng.normal(size=3)
    got = HermiteTrajectory(t, q, qd).with_first_knot(q0, qd0)
    q2, qd2 = q.copy(), qd.copy()
    q2[0], qd2[0] = q0, qd0
    want = HermiteTrajectory(t, q2, qd2)
    for g, w in zip(got.segment_coefficients(), want.segment_coefficients()):
        np.testing.assert_array_equal(g, w)
    np.testing.assert_array_equal(got.knot_q, q2)
    np.testing.assert_array_equal(got.knot_qd, qd2)
    # The first knot holds the new state exactly (Hermite interpolation); the rest are untouched.
    np.testing.assert_allclose(got.sample(t[0]).q, q0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got.sample(t[5:8]).qd, qd[5:8], rtol=1e-14, atol=1e-15)
    bad = q0.copy()
    bad[1] = np.nan
    with pytest.raises(TrajectoryError) as fast:
        HermiteTrajectory(t, q, qd).with_first_knot(bad, qd0)
    q2[0] = bad
    with pytest.raises(TrajectoryError) as slow:
        HermiteTrajectory(t, q2, qd2)
    assert str(fast.value) == str(slow.value)


def test_splice_of_a_hermite_keeps_its_knots_before_the_splice_exactly() -> None:
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.1, 0.4, 12))
    q, qd = rng.normal(size=(12, 2)), rng.normal(size=(12, 2))
    old = HermiteTrajectory(t, q, qd)
    ts = 0.5 * (t[6] + t[7])
    new = HermiteTrajectory([ts - 1.0, ts + 0.5, ts + 1.0], rng.normal(size=(3, 2)), rng.normal(size=(3, 2)))
    out = splice(old, new, t_splice_s=ts)
    np.testing.assert_array_equal(out.knot_t_s[:7], t[:7])
    np.testing.assert_allclose(out.knot_q[:7], q[:7], rtol=0, atol=0)
    np.testing.assert_allclose(out.knot_qd[:7], qd[:7], rtol=0, atol=0)
    # The splice knot is old's state there, from the segment's power series by hand.
    by_hand = _poly_by_hand(t, old.segment_coefficients()[1], float(ts))
    np.testing.assert_allclose(out.knot_q[7], by_hand[0], rtol=1e-13)
    np.testing.assert_allclose(out.knot_qd[7], by_hand[1], rtol=1e-13)


def test_check_limits_matches_dense_sampling_and_reports_in_joint_then_kind_order() -> None:
    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.2, 0.5, 10))
    q, qd = rng.normal(scale=0.5, size=(10, 3)), rng.normal(scale=0.5, size=(10, 3))
    traj = HermiteTrajectory(t, q, qd)
    # Dense samples of every segment's power series, both ends included (acceleration jumps at knots).
    _, c = traj.segment_coefficients()
    u = np.linspace(0.0, 1.0, 20_001)
    tau = (np.diff(t)[:, None] * u[None, :])[..., None]  # (S, U, 1)
    a0, a1, a2, a3 = (c[:, i, None, :] for i in range(4))
    s = TrajSample(*(x.reshape(-1, 3) for x in (a0 + a1 * tau + a2 * tau**2 + a3 * tau**3,
                                                  a1 + 2.0 * a2 * tau + 3.0 * a3 * tau**2, 2.0 * a2 + 6.0 * a3 * tau)))
    # Limits at 80 % of the sampled extremes: every kind breaks on every joint.
    lim = Limits(tuple(0.8 * s.q.min(axis=0)), tuple(0.8 * s.q.max(axis=0)),
                 tuple(0.8 * np.abs(s.qd).max(axis=0)), tuple(0.8 * np.abs(s.qdd).max(axis=0)))
    names = ("insertion", "theta2", "theta3")
    viol = check_limits(traj, limits=lim, names=names)
    assert [(v.joint, v.kind) for v in viol] == [
        (n, k) for n in names for k in ("position", "position", "velocity", "acceleration")]
    for v in viol:
        j = names.index(v.joint)
        series = {"position": s.q[:, j], "velocity": s.qd[:, j], "acceleration": s.qdd[:, j]}[v.kind]
        if v.kind == "position":
            want = series.max() if v.limit == lim.position_max[j] else series.min()
        else:
            want = series[np.argmax(np.abs(series))]
        assert v.value == pytest.approx(want, rel=1e-6, abs=1e-9)
        assert abs(v.value - v.limit) == pytest.approx(v.excess, rel=1e-9)
        if v.kind != "acceleration":  # a position or speed extreme is where the trajectory puts it
            at = traj.sample(v.t_s)
            assert (at.q if v.kind == "position" else at.qd)[j] == pytest.approx(v.value, rel=1e-9)
    assert check_limits(traj, limits=Limits((-1e6,) * 3, (1e6,) * 3, (1e6,) * 3, (1e6,) * 3), names=names) == []


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_splicing_two_hermite_trajectories_gives_the_rules_knots_and_segments_exactly(data: st.DataObject) -> None:
    # The rule of splice's docstring, built with the constructor: old's knots before the splice,
    # old's state at it, new's knots after it sampled from new.
    def herm(t0: float, n: int) -> HermiteTrajectory:
        gaps = data.draw(st.lists(st.floats(0.01, 1.0), min_size=n - 1, max_size=n - 1))
        t = t0 + np.concatenate(([0.0], np.cumsum(gaps)))
        vals = st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=n, max_size=n)
        return HermiteTrajectory(t, np.array(data.draw(vals)), np.array(data.draw(vals)))

    old = herm(0.0, data.draw(st.integers(2, 8)))
    new = herm(data.draw(st.floats(0.0, 2.0)), data.draw(st.integers(2, 8)))
    ts = data.draw(st.floats(old.t0_s, old.tf_s))
    if not new.tf_s > ts:
        with pytest.raises(TrajectoryError, match="t_splice_s"):
            splice(old, new, t_splice_s=ts)
        return
    before = old.knot_t_s[old.knot_t_s < ts]
    after = new.knot_t_s[new.knot_t_s > ts]
    so, sn = old.sample(np.concatenate((before, [ts]))), new.sample(after)
    try:
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            want = HermiteTrajectory(np.concatenate((before, [ts], after)), np.vstack((so.q, sn.q)),
                                     np.vstack((so.qd, sn.qd)))
    except TrajectoryError as exc:  # a splice a hair from a knot: a segment too short for finite numbers
        with pytest.raises(TrajectoryError) as got_exc, np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            splice(old, new, t_splice_s=ts)
        assert str(got_exc.value).split(",")[0] == str(exc).split(",")[0]  # the field; a zero's sign may differ
        return
    got = splice(old, new, t_splice_s=ts)
    for a, b in zip(got.segment_coefficients(), want.segment_coefficients()):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got.knot_q, want.knot_q)
    np.testing.assert_array_equal(got.knot_qd, want.knot_qd)


def test_knots_from_keeps_the_segments_from_that_knot_on() -> None:
    herm = HermiteTrajectory([0.0, 1.0, 2.5, 3.0], [[0.0], [1.0], [0.5], [2.0]], [[0.0], [1.0], [-1.0], [0.0]])
    part = herm.knots_from(1)
    want = HermiteTrajectory([1.0, 2.5, 3.0], [[1.0], [0.5], [2.0]], [[1.0], [-1.0], [0.0]])
    for a, b in zip(part.segment_coefficients(), want.segment_coefficients()):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(TrajectoryError, match="knots_from: k=3"):
        herm.knots_from(3)
