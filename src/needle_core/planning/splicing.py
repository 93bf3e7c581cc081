"""Trajectory surgery for the controller: time shifts, correction blends and stops.

All three work in actuator space and return piecewise cubics that are exact
at their knots, so the joint-space knots built from them (``joint_hermite``)
carry no extra error.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..trajectory import HermiteTrajectory, LimitViolation, PiecewiseCubic, Trajectory
from .plan import Planner
from .strategies import joint_hermite

__all__ = ["shift", "blend", "stop_trajectory"]

F64 = NDArray[np.float64]


def shift(traj: Trajectory, t0_s: float) -> PiecewiseCubic:
    """``traj`` delayed by ``t0_s`` (its local-time coefficients are unchanged)."""
    b, c = traj.segment_coefficients()
    return PiecewiseCubic(b + t0_s, c)


def _ease(u: F64) -> tuple[F64, F64]:
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u)


def blend(old: Trajectory, *, t_splice_s: float, t_end_s: float, delta: F64, min_gap_s: float = 0.0) -> HermiteTrajectory:
    """``old(t) + delta * sigma((t - ts) / (te - ts))`` from ``t_splice_s`` on, exact at its knots.

    The knots are the splice time, every breakpoint of ``old`` after it and the
    blend's end, so each Hermite segment is exactly the (cubic) sum.

    No two knots are closer than ``min_gap_s`` (the driver refuses a trajectory
    whose points are closer than its minimum interval, 1 ms): a breakpoint of
    ``old`` that close to another knot is left out, and a blend that would end
    that close before ``old`` does ends with it. A segment across a dropped
    breakpoint is then the Hermite cubic through the sum's exact values and
    slopes at its ends, which departs from the sum only by ``old``'s change of
    third derivative there over at most ``min_gap_s``.
    """
    b, _ = old.segment_coefficients()
    end = max(t_end_s, old.tf_s)
    if 0.0 < end - t_end_s < min_gap_s:
        t_end_s = end  # finish the blend with old: no sliver of a segment after it
    fixed = sorted({float(t_splice_s), float(t_end_s), float(end)})
    kept: list[float] = []
    for x in b[(b > t_splice_s) & (b < end)].tolist():
        if min(abs(f - x) for f in fixed) >= min_gap_s and (not kept or x - kept[-1] >= min_gap_s):
            kept.append(x)
    knots = np.array(sorted({*fixed, *kept}), dtype=np.float64)
    s = old.sample(knots)
    u = np.clip((knots - t_splice_s) / (t_end_s - t_splice_s), 0.0, 1.0)
    sig, dsig = _ease(u)
    return HermiteTrajectory(knots, s.q + sig[:, None] * delta, s.qd + (dsig / (t_end_s - t_splice_s))[:, None] * delta)


def stop_trajectory(planner: Planner, act: Trajectory, *, t_s: float) -> HermiteTrajectory:
    """Constant deceleration of every actuator from its state at ``t_s`` to rest, within the limits.

    Starts at 80 % of the acceleration limit and lengthens the stop until the
    rate limits hold; if the stop would then pass a position limit it is
    shortened again (harder braking) as far as the acceleration limit allows.
    """
    s = act.sample(t_s)
    amax = np.asarray(planner.actuation.limits.acceleration_max)

    def make(tf: float) -> tuple[HermiteTrajectory, list[LimitViolation]]:
        stop = HermiteTrajectory(np.array([t_s, t_s + tf]), np.vstack((s.q, s.q + 0.5 * tf * s.qd)),
                                 np.vstack((s.qd, 0.0 * s.qd)))
        joints = joint_hermite(planner.actuation, stop, t0_s=t_s, tf_s=t_s + tf)
        return stop, planner.violations(joints, stop, t0_s=t_s)

    tf = max(float(np.max(np.abs(s.qd) / (0.8 * amax))), 0.05)
    stop, viol = make(tf)
    for _ in range(12):
        if not any(v.kind != "position" for v in viol):
            break
        tf *= 1.5
        stop, viol = make(tf)
    for _ in range(8):
        if not any(v.kind == "position" for v in viol):
            break
        shorter, v2 = make(tf * 0.8)
        if any(v.kind != "position" for v in v2):
            break
        stop, viol, tf = shorter, v2, tf * 0.8
    return stop
