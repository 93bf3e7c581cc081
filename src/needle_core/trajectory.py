"""Joint-space trajectories: rest-to-rest cubics, clamped splines and Hermite knots.

Every trajectory here is piecewise cubic in time, so all of them answer the same
questions: ``sample(t_s)`` (positions, velocities, accelerations) and
``segment_coefficients()`` (breakpoints and local-time polynomial coefficients),
which the limit checker and the step-time solver use to find extrema and
crossings analytically instead of by sampling.

The rest-to-rest cubic is Eq 3.6-3.7 (Appendix A):

    q(t) = q0 + 3 (qf - q0) t^2 / tf^2 - 2 (qf - q0) t^3 / tf^3.

``HermiteTrajectory`` follows ros2_control's JointTrajectory convention for
points carrying positions and velocities: each segment is the cubic Hermite
polynomial through its end positions and velocities.

Sampling outside ``[t0, tf]`` clamps: the position holds the end value and the
velocity and acceleration are zero (the trajectory has finished or not begun).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from .errors import TrajectoryError
from .trajectory_limits import LimitViolation, check_limits

__all__ = [
    "TrajSample",
    "Trajectory",
    "PiecewiseCubic",
    "RestToRestCubic",
    "HermiteTrajectory",
    "LimitViolation",
    "rest_to_rest",
    "clamped_spline",
    "splice",
    "check_limits",
    "THESIS_EQ_3_8_QF",
    "THESIS_EQ_3_8_TF_S",
    "PrintedCubic",
    "thesis_eq_3_8",
    "thesis_eq_3_8_literal",
]

F64 = NDArray[np.float64]


class TrajSample(NamedTuple):
    """Joint state at the sampled times.

    Each field has shape (T, n) for an array of T times and (n,) for a scalar
    time; units are the joints' (m for insertion, rad for revolute joints),
    per second and per second squared.
    """

    q: F64
    qd: F64
    qdd: F64


class Trajectory(Protocol):
    """What every joint trajectory answers."""

    @property
    def t0_s(self) -> float: ...

    @property
    def tf_s(self) -> float: ...

    @property
    def n_joints(self) -> int: ...

    def sample(self, t_s: ArrayLike) -> TrajSample: ...

    def segment_coefficients(self) -> tuple[F64, F64]: ...


def _finite(arr: F64, field: str) -> F64:
    if not np.isfinite(arr).all():
        raise TrajectoryError(f"{field}: every value must be finite, got {arr.tolist()!r}")
    return arr


class PiecewiseCubic:
    """A piecewise cubic in time, one polynomial per segment and joint.

    Parameters
    ----------
    breaks_s : array_like, shape (K,)
        Strictly increasing segment boundaries (s), K >= 2.
    coeffs : array_like, shape (K - 1, 4, n)
        ``coeffs[s, j, i]`` is a_j of joint i on segment s, in local time
        ``tau = t - breaks_s[s]``: q = a0 + a1 tau + a2 tau^2 + a3 tau^3.
    """

    def __init__(self, breaks_s: ArrayLike, coeffs: ArrayLike) -> None:
        b = _finite(np.asarray(breaks_s, dtype=np.float64).reshape(-1), "t_s")
        c = _finite(np.asarray(coeffs, dtype=np.float64), "coefficients")
        if b.shape[0] < 2:
            raise TrajectoryError(f"t_s: need at least 2 knots, got {b.shape[0]}")
        if np.any(np.diff(b) <= 0.0):
            raise TrajectoryError(f"t_s: knot times must be strictly increasing, got {b.tolist()!r}")
        if c.ndim != 3 or c.shape[0] != b.shape[0] - 1 or c.shape[1] != 4:
            raise TrajectoryError(f"coefficients: expected shape ({b.shape[0] - 1}, 4, n), got {c.shape}")
        self._set_segments(b, c)

    def _set_segments(self, breaks_s: F64, coeffs: F64) -> None:
        """Store already validated breakpoints (K,) and coefficients (K - 1, 4, n)."""
        self._breaks = breaks_s
        self._breaks_list: list[float] = breaks_s.tolist()  # for one time's segment (bisect)
        self._coeffs = coeffs
        self._t0_s = float(breaks_s[0])
        self._tf_s = float(breaks_s[-1])

    @property
    def t0_s(self) -> float:
        return self._t0_s

    @property
    def tf_s(self) -> float:
        return self._tf_s

    @property
    def n_joints(self) -> int:
        return int(self._coeffs.shape[2])

    def segment_coefficients(self) -> tuple[F64, F64]:
        """Breakpoints (K,) s and coefficients (K - 1, 4, n), a0..a3 in local time."""
        return self._breaks.copy(), self._coeffs.copy()

    def sample(self, t_s: ArrayLike) -> TrajSample:
        """Positions, velocities and accelerations at ``t_s`` (scalar or shape (T,))."""
        if isinstance(t_s, float):  # np.float64 too: one time, no array round trip (a correction samples ~10)
            if not math.isfinite(t_s):
                _finite(np.array([t_s], dtype=np.float64), "t_s")  # raises, with the array path's message
            return self._sample_one(float(t_s))
        t = np.asarray(t_s, dtype=np.float64)
        t1 = _finite(t.reshape(-1), "t_s")
        if t.ndim == 0:
            return self._sample_one(float(t1[0]))
        if t1.shape[0] == 1:
            one = self._sample_one(float(t1[0]))
            return TrajSample(one.q[None, :], one.qd[None, :], one.qdd[None, :])
        b, c = self._breaks, self._coeffs
        tc = np.minimum(np.maximum(t1, self._t0_s), self._tf_s)
        if c.shape[0] == 1:  # one segment (a correction's blend): its row for every time
            tau = (tc - b[0])[:, None]
            a0, a1, a2, a3 = c[0]
        else:
            seg = np.searchsorted(b, tc, side="right") - 1
            np.minimum(seg, b.shape[0] - 2, out=seg)
            np.maximum(seg, 0, out=seg)
            tau = (tc - b[seg])[:, None]
            cs = c[seg]
            a0, a1, a2, a3 = cs[:, 0, :], cs[:, 1, :], cs[:, 2, :], cs[:, 3, :]
        q = a0 + tau * (a1 + tau * (a2 + tau * a3))
        qd = a1 + tau * (2.0 * a2 + 3.0 * tau * a3)
        qdd = 2.0 * a2 + 6.0 * tau * a3
        outside = (t1 < self._t0_s) | (t1 > self._tf_s)
        if outside.any():
            qd[outside] = 0.0
            qdd[outside] = 0.0
        return TrajSample(q, qd, qdd)

    def _sample_one(self, t_s: float) -> TrajSample:
        """``sample`` at one finite time: the same arithmetic on one segment's row."""
        b = self._breaks_list
        tc = min(max(t_s, self._t0_s), self._tf_s)
        seg = min(max(bisect_right(b, tc) - 1, 0), len(b) - 2)  # np.searchsorted's side="right"
        tau = tc - b[seg]
        a0, a1, a2, a3 = self._coeffs[seg]
        q = a0 + tau * (a1 + tau * (a2 + tau * a3))
        if t_s < self._t0_s or t_s > self._tf_s:
            zero = np.zeros_like(a0)
            return TrajSample(q, zero, zero.copy())
        return TrajSample(q, a1 + tau * (2.0 * a2 + 3.0 * tau * a3), 2.0 * a2 + 6.0 * tau * a3)


@dataclass(frozen=True)
class RestToRestCubic:
    """Eq 3.7: one cubic per joint from rest at ``q0`` (t = 0) to rest at ``qf`` (t = tf).

    Attributes
    ----------
    q0, qf : ndarray, shape (n,)
        Start and end positions (m, rad).
    tf_s : float
        Duration (s), > 0.
    """

    q0: F64
    qf: F64
    tf_s: float

    @property
    def t0_s(self) -> float:
        return 0.0

    @property
    def n_joints(self) -> int:
        return int(self.qf.shape[0])

    @property
    def a2(self) -> F64:
        """Quadratic coefficients 3 (qf - q0) / tf^2, shape (n,)."""
        return 3.0 * (self.qf - self.q0) / self.tf_s**2

    @property
    def a3(self) -> F64:
        """Cubic coefficients -2 (qf - q0) / tf^3, shape (n,)."""
        return -2.0 * (self.qf - self.q0) / self.tf_s**3

    def segment_coefficients(self) -> tuple[F64, F64]:
        zero = np.zeros_like(self.q0)
        coeffs = np.stack((self.q0, zero, self.a2, self.a3))[None, :, :]
        return np.array([0.0, self.tf_s]), coeffs

    def sample(self, t_s: ArrayLike) -> TrajSample:
        """Closed-form q, qd, qdd at ``t_s`` (scalar or shape (T,)), clamped to [0, tf]."""
        t = np.asarray(t_s, dtype=np.float64)
        scalar = t.ndim == 0
        t1 = _finite(t.reshape(-1), "t_s")
        s = (np.clip(t1, 0.0, self.tf_s) / self.tf_s)[:, None]
        d = (self.qf - self.q0)[None, :]
        inside = ((t1 >= 0.0) & (t1 <= self.tf_s))[:, None]
        q = self.q0 + d * s * s * (3.0 - 2.0 * s)
        qd = np.where(inside, d * 6.0 * s * (1.0 - s) / self.tf_s, 0.0)
        qdd = np.where(inside, d * 6.0 * (1.0 - 2.0 * s) / self.tf_s**2, 0.0)
        if scalar:
            return TrajSample(q[0], qd[0], qdd[0])
        return TrajSample(q, qd, qdd)


def rest_to_rest(*, q0: ArrayLike, qf: ArrayLike, tf_s: float) -> RestToRestCubic:
    """Build Eq 3.7's cubic from rest at ``q0`` to rest at ``qf`` in ``tf_s`` seconds.

    Raises
    ------
    TrajectoryError
        Lengths differ, values are not finite, or ``tf_s`` is not > 0.
    """
    a = _finite(np.asarray(q0, dtype=np.float64).reshape(-1), "q0")
    b = _finite(np.asarray(qf, dtype=np.float64).reshape(-1), "qf")
    if a.shape != b.shape:
        raise TrajectoryError(f"q0/qf: lengths differ ({a.shape[0]} vs {b.shape[0]})")
    if not (np.isfinite(tf_s) and tf_s > 0.0):
        raise TrajectoryError(f"tf_s: got {tf_s!r}, must be a finite time > 0 s")
    return RestToRestCubic(a, b, float(tf_s))


def clamped_spline(
    *, t_knots_s: ArrayLike, q_knots: ArrayLike, v0: ArrayLike = 0.0, vf: ArrayLike = 0.0
) -> PiecewiseCubic:
    """C2 cubic spline through via-points with clamped end velocities.

    Parameters
    ----------
    t_knots_s : array_like, shape (K,)
        Strictly increasing knot times (s).
    q_knots : array_like, shape (K, n)
        Positions at the knots.
    v0, vf : float or array_like, shape (n,)
        Velocities at the first and last knot (default rest).
    """
    t = _finite(np.asarray(t_knots_s, dtype=np.float64).reshape(-1), "t_knots_s")
    q = _finite(np.atleast_2d(np.asarray(q_knots, dtype=np.float64)), "q_knots")
    if q.shape[0] != t.shape[0]:
        raise TrajectoryError(f"q_knots: {q.shape[0]} rows for {t.shape[0]} knot times")
    if t.shape[0] < 2 or np.any(np.diff(t) <= 0.0):
        raise TrajectoryError(f"t_knots_s: need >= 2 strictly increasing times, got {t.tolist()!r}")
    n = q.shape[1]
    v0a = np.broadcast_to(np.asarray(v0, dtype=np.float64), (n,))
    vfa = np.broadcast_to(np.asarray(vf, dtype=np.float64), (n,))
    cs = CubicSpline(t, q, axis=0, bc_type=((1, v0a), (1, vfa)))
    # scipy stores the highest power first: c[0] is a3.
    coeffs = np.transpose(cs.c[::-1], (1, 0, 2))
    return PiecewiseCubic(t, coeffs)


class HermiteTrajectory(PiecewiseCubic):
    """Piecewise cubic Hermite through knot positions and velocities.

    Parameters
    ----------
    t_s : array_like, shape (K,)
        Strictly increasing knot times (s).
    q : array_like, shape (K, n)
        Knot positions.
    qd : array_like, shape (K, n)
        Knot velocities.
    """

    def __init__(self, t_s: ArrayLike, q: ArrayLike, qd: ArrayLike) -> None:
        t = _finite(np.asarray(t_s, dtype=np.float64).reshape(-1), "t_s")
        qa = _finite(np.atleast_2d(np.asarray(q, dtype=np.float64)), "q")
        va = _finite(np.atleast_2d(np.asarray(qd, dtype=np.float64)), "qd")
        if qa.shape != va.shape or qa.shape[0] != t.shape[0]:
            raise TrajectoryError(f"q/qd: shapes {qa.shape}/{va.shape} do not match {t.shape[0]} knot times")
        h = (t[1:] - t[:-1])[:, None]
        if t.shape[0] < 2 or (h <= 0.0).any():
            raise TrajectoryError(f"t_s: need >= 2 strictly increasing times, got {t.tolist()!r}")
        # The knots passed every check PiecewiseCubic makes of breakpoints; only the coefficients remain.
        self._set_segments(t, _finite(_hermite_coefficients(h, qa, va), "coefficients"))
        self.knot_t_s = t
        self.knot_q = qa
        self.knot_qd = va

    def with_first_knot(self, q: ArrayLike, qd: ArrayLike) -> "HermiteTrajectory":
        """The same knots with the first one's position and velocity replaced.

        Equal to ``HermiteTrajectory(knot_t_s, q', qd')`` with row 0 of the knot
        arrays replaced; only the first segment's polynomial is recomputed (the
        others depend on their own end knots alone).
        """
        t = self.knot_t_s
        qa = self.knot_q.copy()
        va = self.knot_qd.copy()
        qa[0], va[0] = q, qd
        c = self._coeffs.copy()
        c[:1] = _hermite_coefficients((t[1:2] - t[:1])[:, None], qa[:2], va[:2])
        if not (np.isfinite(qa[0]).all() and np.isfinite(va[0]).all() and np.isfinite(c[0]).all()):
            return HermiteTrajectory(t, qa, va)  # raises exactly as the constructor does
        return _hermite_of_parts(t, qa, va, c)

    def knots_from(self, k: int) -> "HermiteTrajectory":
        """The trajectory from knot ``k`` on (0 <= k <= K - 2): its segments are this one's, unchanged."""
        if not 0 <= k <= self.knot_t_s.shape[0] - 2:
            raise TrajectoryError(f"knots_from: k={k} outside 0..{self.knot_t_s.shape[0] - 2}")
        return _hermite_of_parts(self.knot_t_s[k:], self.knot_q[k:], self.knot_qd[k:], self._coeffs[k:])

    @classmethod
    def from_samples(cls, traj: Trajectory, t_s: ArrayLike) -> "HermiteTrajectory":
        """Knots of any trajectory at ``t_s``: exact wherever ``traj`` is cubic between them."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        s = traj.sample(t)
        return cls(t, s.q, s.qd)


def _hermite_of_parts(t: F64, q: F64, qd: F64, coeffs: F64) -> HermiteTrajectory:
    """A ``HermiteTrajectory`` of knots and segment coefficients that are already checked and agree."""
    out = HermiteTrajectory.__new__(HermiteTrajectory)
    out._set_segments(t, coeffs)
    out.knot_t_s, out.knot_q, out.knot_qd = t, q, qd
    return out


def _hermite_coefficients(h: F64, q: F64, qd: F64) -> F64:
    """Local-time coefficients (K - 1, 4, n) of the cubic Hermite segments through the knots.

    ``h`` is the segment durations, shape (K - 1, 1); ``q``, ``qd`` the knot
    positions and velocities, shape (K, n).
    """
    return _hermite_segments(h, q[:-1], q[1:], qd[:-1], qd[1:])


def _hermite_segments(h: F64, p0: F64, p1: F64, v0: F64, v1: F64) -> F64:
    """Coefficients (S, 4, n) of the cubic Hermite segments of durations ``h`` (S, 1) from
    ``p0``, ``v0`` to ``p1``, ``v1`` (each (S, n))."""
    c = np.empty((h.shape[0], 4, p0.shape[1]))
    c[:, 0, :] = p0
    c[:, 1, :] = v0
    c[:, 2, :] = (3.0 * (p1 - p0) / h - 2.0 * v0 - v1) / h
    c[:, 3, :] = (2.0 * (p0 - p1) / h + v0 + v1) / (h * h)
    return c


def splice(old: Trajectory, new: Trajectory, *, t_splice_s: float) -> HermiteTrajectory:
    """Replace the rest of ``old`` from ``t_splice_s`` on with ``new``.

    The rule: the result's knots are ``old``'s segment breakpoints before
    ``t_splice_s``, then a knot at ``t_splice_s`` holding ``old``'s position and
    velocity there (the replacement's first knot is the old trajectory's state
    at the splice time), then ``new``'s knots strictly after ``t_splice_s``
    (``new``'s knots at or before it are dropped). Both trajectories use the
    same absolute time base. Before ``t_splice_s`` the result equals ``old``
    exactly (a cubic is fixed by its end positions and velocities); position
    and velocity are continuous at the splice; acceleration may jump there.
    A ``new`` that is not a ``HermiteTrajectory`` contributes its segment
    breakpoints as knots (a ``RestToRestCubic`` only its end); convert it with
    ``HermiteTrajectory.from_samples`` first to keep more of its shape.

    Raises
    ------
    TrajectoryError
        Joint counts differ, or ``new`` has no knot after ``t_splice_s``.
    """
    if old.n_joints != new.n_joints:
        raise TrajectoryError(f"splice: joint counts differ ({old.n_joints} vs {new.n_joints})")
    ts = float(np.clip(t_splice_s, old.t0_s, old.tf_s))
    if isinstance(old, HermiteTrajectory) and isinstance(new, HermiteTrajectory):
        return _splice_hermite(old, new, ts)
    ob, oc = old.segment_coefficients()
    nb, _ = new.segment_coefficients()
    nb = _knot_times(new, nb)
    before = ob[ob < ts]
    after = nb[nb > ts]
    if after.size == 0:
        raise TrajectoryError(f"splice: new trajectory ends at {new.tf_s} s, not after t_splice_s={ts} s")
    so = _sample_at_breaks(old, oc, before, ts)
    sn = new.sample(after)
    return HermiteTrajectory(
        np.concatenate((before, [ts], after)),
        np.vstack((so.q, sn.q)),
        np.vstack((so.qd, sn.qd)),
    )


def _splice_hermite(old: HermiteTrajectory, new: HermiteTrajectory, ts: float) -> HermiteTrajectory:
    """``splice`` of two Hermite trajectories, the same knots and numbers without rebuilding
    the segments it keeps: a Hermite segment depends on its two knots alone, so those of
    ``old`` before its last knot ahead of ``ts``, and those of ``new`` between its knots after
    ``ts`` (its last excepted: that knot is sampled, as in ``splice``), are reused; only the
    two segments around ``ts`` and the last one are computed."""
    k = int(np.searchsorted(old.knot_t_s, ts, side="left"))  # old's knots before ts
    j = int(np.searchsorted(new.knot_t_s, ts, side="right"))  # new's first knot after ts
    after = new.knot_t_s[j:]
    if after.size == 0:
        raise TrajectoryError(f"splice: new trajectory ends at {new.tf_s} s, not after t_splice_s={ts} s")
    at = old._sample_one(ts)
    # new sampled at its knots: at each but the last, the local time is 0, so that segment's a0 and a1.
    end = new._sample_one(new.tf_s)
    t = np.concatenate((old.knot_t_s[:k], [ts], after))
    q = np.concatenate((old.knot_q[:k], at.q[None, :], new.knot_q[j:-1], end.q[None, :]))
    qd = np.concatenate((old.knot_qd[:k], at.qd[None, :], new.knot_qd[j:-1], end.qd[None, :]))
    m = t.size - 1  # segments
    lo = max(k - 1, 0)  # the first segment computed: the one ending at ts (none when ts is old's start)
    redo = np.array(sorted({*range(lo, k + 1), m - 1}))
    part = _hermite_segments((t[redo + 1] - t[redo])[:, None], q[redo], q[redo + 1], qd[redo], qd[redo + 1])
    # The new knots (at ts and the end) enter the computed segments, so a non-finite one shows there.
    if not np.isfinite(part).all():
        return HermiteTrajectory(t, q, qd)  # raises exactly as the constructor does
    c = np.empty((m, 4, q.shape[1]))
    c[:lo] = old._coeffs[:lo]
    c[k + 1:m - 1] = new._coeffs[j:j + m - k - 2]
    c[redo] = part
    return _hermite_of_parts(t, q, qd, c)


def _knot_times(traj: Trajectory, breaks: F64) -> F64:
    return traj.knot_t_s if isinstance(traj, HermiteTrajectory) else breaks


def _sample_at_breaks(traj: Trajectory, coeffs: F64, before: F64, t_s: float) -> TrajSample:
    """``traj.sample`` at ``before`` (its first breakpoints, in order), then at ``t_s``.

    At a breakpoint of a ``PiecewiseCubic`` (other than its last) the local
    time is zero, so the sample is that segment's a0 (position), a1 (velocity)
    and 2 a2 (acceleration): read them instead of evaluating the polynomials.
    """
    if not isinstance(traj, PiecewiseCubic):
        return traj.sample(np.concatenate((before, [t_s])))
    at = traj.sample(np.array([t_s]))
    k = before.size
    return TrajSample(np.vstack((coeffs[:k, 0, :], at.q)), np.vstack((coeffs[:k, 1, :], at.qd)),
                      np.vstack((2.0 * coeffs[:k, 2, :], at.qdd)))


# --------------------------------------------------------------------------- Eq 3.8

THESIS_EQ_3_8_QF = (0.05, 0.01, 0.02, 0.03)
"""Eq 3.8's end positions: x = 0.05 m, theta2..theta4 = 0.01, 0.02, 0.03 rad."""
THESIS_EQ_3_8_TF_S = 5.0


class PrintedCubic(NamedTuple):
    """One line of Eq 3.8 as printed: q(t) = a2 t^2 + a3 t^3."""

    joint: str
    a2: float
    a3: float

    def position(self, t_s: float) -> float:
        return self.a2 * t_s**2 + self.a3 * t_s**3

    def velocity(self, t_s: float) -> float:
        return 2.0 * self.a2 * t_s + 3.0 * self.a3 * t_s**2


def thesis_eq_3_8() -> RestToRestCubic:
    """Eq 3.8 done right: rest-to-rest from zero to ``THESIS_EQ_3_8_QF`` in 5 s."""
    return rest_to_rest(q0=np.zeros(4), qf=THESIS_EQ_3_8_QF, tf_s=THESIS_EQ_3_8_TF_S)


def thesis_eq_3_8_literal() -> tuple[PrintedCubic, ...]:
    """Eq 3.8's four lines exactly as printed, including theta2's '+' on its cubic term.

    The printed theta2 line, 3/25 (0.01) t^2 + 2/125 (0.01) t^3, ends at 0.05 rad
    moving at 0.024 rad/s instead of at rest at 0.01 rad (docs/errata).
    """
    names = ("insertion", "theta2", "theta3", "theta4")
    signs = (-1.0, +1.0, -1.0, -1.0)
    return tuple(
        PrintedCubic(n, 3.0 / 5.0**2 * qf, s * 2.0 / 5.0**3 * qf)
        for n, qf, s in zip(names, THESIS_EQ_3_8_QF, signs)
    )
