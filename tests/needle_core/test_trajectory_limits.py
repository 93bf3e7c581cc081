"""The quick pass of ``check_limits`` (``_clear``): it passes only what dense sampling finds within
the limits, and it passes a trajectory that stays well inside them (closed-form peaks)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from needle_core.profiles import Limits
from needle_core.trajectory import HermiteTrajectory, check_limits, rest_to_rest
from needle_core.trajectory_limits import _clear


def _limit_arrays(lim: Limits) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(x, dtype=np.float64) for x in
                 (lim.position_min, lim.position_max, lim.velocity_max, lim.acceleration_max))


def _dense_peaks(traj: HermiteTrajectory) -> tuple[np.ndarray, ...]:
    s = traj.sample(np.linspace(traj.t0_s, traj.tf_s, 20001))
    return s.q.max(axis=0), s.q.min(axis=0), np.abs(s.qd).max(axis=0), np.abs(s.qdd).max(axis=0)


finite = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(n_knots=st.integers(2, 5), data=st.data(), scale=st.floats(0.3, 3.0))
def test_a_trajectory_the_quick_pass_clears_keeps_every_limit_on_dense_samples(n_knots: int, data: st.DataObject,
                                                                                scale: float) -> None:
    gaps = data.draw(st.lists(st.floats(0.05, 2.0), min_size=n_knots - 1, max_size=n_knots - 1))
    t = np.concatenate(([0.0], np.cumsum(gaps)))
    q = np.array(data.draw(st.lists(st.tuples(finite, finite), min_size=n_knots, max_size=n_knots)))
    qd = np.array(data.draw(st.lists(st.tuples(finite, finite), min_size=n_knots, max_size=n_knots)))
    traj = HermiteTrajectory(t, q, qd)
    hi, lo, speed, accel = _dense_peaks(traj)
    # Limits around the trajectory's own peaks: some clear it, some cut into it.
    lim = Limits(tuple(lo * scale - 0.01), tuple(hi * scale + 0.01), tuple(speed * scale), tuple(accel * scale))
    b, c = traj.segment_coefficients()
    if _clear(c, b, *_limit_arrays(lim)):
        pmin, pmax, vmax, amax = _limit_arrays(lim)
        assert (hi <= pmax).all() and (lo >= pmin).all() and (speed <= vmax).all() and (accel <= amax).all()
        assert check_limits(traj, limits=lim, names=("a", "b"), n_samples=11) == []


def test_a_rest_to_rest_cubic_at_a_third_of_its_limits_is_cleared_and_one_past_them_is_named() -> None:
    qf, tf = np.array([0.05, 0.4]), 5.0
    traj = rest_to_rest(q0=[0.0, 0.0], qf=qf, tf_s=tf)
    vpk, apk = 1.5 * qf / tf, 6.0 * qf / tf**2  # the closed-form peaks
    # The velocity's control points reach twice its peak on one segment: three times clears it.
    roomy = Limits((-0.01, -0.01), tuple(qf + 0.01), tuple(3.0 * vpk), tuple(3.0 * apk))
    b, c = traj.segment_coefficients()
    assert _clear(c, b, *_limit_arrays(roomy))
    assert check_limits(traj, limits=roomy, names=("insertion", "theta2")) == []
    tight = Limits((-0.01, -0.01), tuple(qf + 0.01), (2.0 * vpk[0], 0.99 * vpk[1]), tuple(2.0 * apk))
    assert not _clear(c, b, *_limit_arrays(tight))
    (v,) = check_limits(traj, limits=tight, names=("insertion", "theta2"))
    assert (v.joint, v.kind) == ("theta2", "velocity") and abs(v.value - vpk[1]) < 1e-12


def test_a_trajectory_ending_on_its_position_limit_goes_to_the_full_check_and_passes() -> None:
    # At rest exactly on the upper limit: inside it, but not by the quick pass's margin.
    traj = rest_to_rest(q0=[0.0], qf=[1.0], tf_s=2.0)
    lim = Limits((0.0,), (1.0,), (10.0,), (10.0,))
    b, c = traj.segment_coefficients()
    assert not _clear(c, b, *_limit_arrays(lim))
    assert check_limits(traj, limits=lim, names=("insertion",)) == []
