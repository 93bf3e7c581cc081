"""Planning strategies: actuator trajectories, their joint-space knots and tip paths.

Four strategies, each from rest at the start to rest at the target:

``cubic``
    IK to the target, then Eq 3.7's rest-to-rest cubic per actuator (Ch 3).
``spline``
    Via-points on the straight tip line from the start tip to the target, IK at
    each, and a C2 clamped spline (rest at both ends) through them.
``wave``
    Via-points on Eq 4.2's swim-wave path y = A (c1 x + c2 x^2) sin(k x), with
    Eq 3.5's shape (c1 = c2 = 1, lambda = 0.15 m) and the amplitude A scaled
    so the path passes through the target.
``min_energy``
    Via-points on the least-bending-energy path of Eq 4.2 that reaches the
    target (``path_optimization.solve_min_energy_path``).

Path x is measured from the start tip along the insertion axis, y from the
start tip's lateral position. Via-points sit at path parameters
s = 3u^2 - 2u^3 for uniform u, so the tip eases in and out like the cubic.

Every strategy produces a piecewise cubic in actuator space. The published
joint trajectory is a :class:`HermiteTrajectory` whose knots are dense enough
that ros2_control's rebuild (a cubic Hermite per segment through the knot
positions and velocities) equals the mapped actuator trajectory within
``HERMITE_TOL`` (exactly, for independent joints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, UnreachableError
from ..kinematics import tip_position
from ..path_optimization import k_bounds_from_links, solve_min_energy_path
from ..trajectory import HermiteTrajectory, PiecewiseCubic, Trajectory, clamped_spline, rest_to_rest
from ..wave import SwimPath, TravellingWave
from .actuation import Actuation

__all__ = [
    "STRATEGIES",
    "HERMITE_TOL",
    "PlannedTrajectory",
    "TipPath",
    "joint_hermite",
    "joint_hermite_sized",
    "cubic_actuator",
    "via_point_actuator",
    "straight_path",
    "wave_path",
    "min_energy_path",
    "path_bending_energy",
    "build",
]

F64 = NDArray[np.float64]
STRATEGIES = ("cubic", "spline", "wave", "min_energy")
HERMITE_TOL = 2e-10
"""Largest deviation (m or rad) of the Hermite rebuild from the planned joint path."""
_H0_S = 0.4


@dataclass(frozen=True)
class PlannedTrajectory:
    """One planned insertion, time 0 at its start.

    Attributes
    ----------
    strategy : str
    joint_names, actuator_names : tuple of str
    actuator : Trajectory
        Piecewise cubic in actuator space (m, rad), on [0, duration_s].
    joints : HermiteTrajectory
        The published knots: positions and velocities, shape (K, n_joints).
    tip_xy_m : ndarray, shape (K, 2)
        Predicted tip at every knot (m).
    tip_heading_rad : ndarray, shape (K,)
    target_xy_m : ndarray, shape (2,)
    bending_energy_j : float
        EI/2 int kappa^2 ds along the predicted tip path (J); computed on
        first access (256 samples of the rebuilt trajectory).
    ei_nm2 : float
        Flexural rigidity used for the energy (N m^2).
    lengths_m : ndarray, shape (n_joints,)
        Link lengths used for the tip path (m).
    n_intervals_hint : int
        Knot intervals predicted to suffice for a similar plan (``joint_hermite_sized``).
    """

    strategy: str
    joint_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    actuator: Trajectory
    joints: HermiteTrajectory
    tip_xy_m: F64
    tip_heading_rad: F64
    target_xy_m: F64
    ei_nm2: float
    lengths_m: F64
    n_intervals_hint: int = 0

    @cached_property
    def bending_energy_j(self) -> float:
        t = np.linspace(self.joints.t0_s, self.joints.tf_s, 256)
        return path_bending_energy(tip_position(self.lengths_m, self.joints.sample(t).q), ei_nm2=self.ei_nm2)

    @property
    def duration_s(self) -> float:
        return self.joints.tf_s - self.joints.t0_s

    @property
    def q_goal(self) -> F64:
        return np.array(self.joints.knot_q[-1])


TipPath = Callable[[F64], F64]
"""Maps path parameters s in [0, 1], shape (K,), to tip points (K, 2) (m)."""


def _breaks(traj: Trajectory) -> F64:
    b, _ = traj.segment_coefficients()
    return b


def _subdivide(edges: F64, widths: F64, m: NDArray[np.int_]) -> F64:
    """Knot times: segment i of ``edges`` split into ``m[i]`` equal sub-intervals.

    The same numbers as ``np.linspace(a, a + w, k + 1)`` per segment (its last
    point dropped, except the final edge): ``a + j * ((a + w) - a) / k``.
    """
    if m.size == 1:
        return np.linspace(edges[0], edges[1], int(m[0]) + 1)
    starts = edges[:-1]
    step = ((starts + widths) - starts) / m
    if np.any(step == 0.0):  # linspace's denormal branch: divide first, then scale
        return np.concatenate([np.linspace(a, a + w, k + 1)[:-1] for a, w, k in zip(starts, widths, m)] + [edges[-1:]])
    seg = np.repeat(np.arange(m.size), m)
    local = np.arange(seg.size, dtype=np.float64) - np.repeat(np.cumsum(m) - m, m)
    return np.concatenate((local * step[seg] + starts[seg], edges[-1:]))


def joint_hermite(
    actuation: Actuation,
    actuator: Trajectory,
    *,
    t0_s: float,
    tf_s: float,
    tol: float = HERMITE_TOL,
    n_hint: int | None = None,
) -> HermiteTrajectory:
    """See :func:`joint_hermite_sized` (this drops the size prediction)."""
    return joint_hermite_sized(actuation, actuator, t0_s=t0_s, tf_s=tf_s, tol=tol, n_hint=n_hint)[0]


def joint_hermite_sized(
    actuation: Actuation,
    actuator: Trajectory,
    *,
    t0_s: float,
    tf_s: float,
    tol: float = HERMITE_TOL,
    n_hint: int | None = None,
) -> tuple[HermiteTrajectory, int]:
    """Hermite knots of the joint trajectory mapped from ``actuator`` on [t0_s, tf_s].

    Knot times are relative to ``t0_s``. For independent joints the knots are
    the actuator's breakpoints (exact). For the coupled mechanism each
    actuator segment is subdivided until the rebuild is within ``tol`` of the
    mapped value at every sub-interval's midpoint (the Hermite error peaks
    there for a smooth function); the subdivision is refined per segment.
    ``n_hint`` (sub-intervals over the whole window, e.g. what the previous
    plan needed) sets the first subdivision; the check still decides.

    Returns
    -------
    HermiteTrajectory
        Positions and velocities of every joint at every knot.
    int
        Sub-intervals predicted (h^4 error law) to suffice for a similar
        trajectory: a good ``n_hint`` for the next call.
    """
    b = _breaks(actuator)
    inner = b[(b > t0_s) & (b < tf_s)]
    edges = np.concatenate(([t0_s], inner, [tf_s]))
    if actuation.joints_are_linear:
        s = actuator.sample(edges)
        return HermiteTrajectory(edges - t0_s, s.q, s.qd), edges.size - 1
    widths = np.diff(edges)
    if n_hint is not None and n_hint > 0:
        m = np.maximum(1, np.ceil(widths * (n_hint / (tf_s - t0_s)))).astype(int)
    else:
        m = np.maximum(1, np.ceil(widths / _H0_S)).astype(int)
    for _ in range(6):
        t = _subdivide(edges, widths, m)
        h = (t[1:] - t[:-1])[:, None]
        both = np.concatenate((t, t[:-1] + 0.5 * h[:, 0]))
        s = actuator.sample(both)
        qa, qda = actuation.to_joints(s.q, s.qd)
        k = t.size
        q, qd, q_mid = qa[:k], qda[:k], qa[k:]
        # The cubic Hermite through (p0, v0), (p1, v1) on [0, h] is (p0 + p1)/2 + h (v0 - v1)/8 at h/2.
        err = np.max(np.abs(0.5 * (q[:-1] + q[1:]) + h * (qd[:-1] - qd[1:]) / 8.0 - q_mid), axis=1)
        # Worst midpoint error of each actuator segment (its m sub-intervals are consecutive).
        per_seg = np.maximum(np.maximum.reduceat(err, np.cumsum(m) - m), 0.0)
        if np.all(per_seg <= tol):
            need = np.ceil(m * (np.maximum(per_seg, 1e-300) / (0.2 * tol)) ** 0.25)
            return HermiteTrajectory(t - t0_s, q, qd), int(max(np.sum(np.minimum(need, m)), 1))
        # Hermite error falls as h^4: aim a little below the tolerance.
        grow = np.where(per_seg > tol, np.ceil(m * (per_seg / (0.2 * tol)) ** 0.25), m)
        m = np.maximum(m, grow.astype(int))
    raise UnreachableError(f"joint_hermite: knots did not reach {tol:.1e} after refinement (worst {per_seg.max():.3g})")


def cubic_actuator(*, a0: F64, a_goal: F64, tf_s: float) -> Trajectory:
    """Eq 3.7 per actuator: rest at ``a0`` (t = 0) to rest at ``a_goal`` (t = tf_s)."""
    return rest_to_rest(q0=a0, qf=a_goal, tf_s=tf_s)


def _ease(u: F64) -> F64:
    return u * u * (3.0 - 2.0 * u)


def via_point_actuator(
    *, actuation: Actuation, path: TipPath, a0: F64, tf_s: float, n_via: int
) -> tuple[PiecewiseCubic, F64]:
    """C2 clamped spline through the IK of ``n_via`` points of ``path`` (rest at both ends).

    Returns
    -------
    spline : PiecewiseCubic
        Actuator trajectory on [0, tf_s].
    via_xy_m : ndarray, shape (n_via, 2)
        The tip via-points, the last one the target.

    Raises
    ------
    UnreachableError
        Naming the via-point that cannot be reached and why.
    """
    u = np.linspace(0.0, 1.0, n_via + 1)
    pts = path(_ease(u))
    knots = [np.asarray(a0, dtype=np.float64)]
    for i in range(1, u.size):
        try:
            knots.append(actuation.ik(pts[i], seed=knots[-1]))
        except UnreachableError as exc:
            raise UnreachableError(
                f"path via-point {i} of {n_via} at ({pts[i, 0]:.6g}, {pts[i, 1]:.6g}) m: {exc}"
            ) from None
    return clamped_spline(t_knots_s=u * tf_s, q_knots=np.vstack(knots), v0=0.0, vf=0.0), pts[1:]


def straight_path(start_xy_m: F64, target_xy_m: F64) -> TipPath:
    """The straight tip line from start to target."""
    d = target_xy_m - start_xy_m
    return lambda s: start_xy_m[None, :] + np.asarray(s)[:, None] * d[None, :]


def _swim(start_xy_m: F64, target_xy_m: F64, path: SwimPath) -> TipPath:
    depth = float(target_xy_m[0] - start_xy_m[0])

    def pts(s: F64) -> F64:
        x = np.asarray(s) * depth
        return np.column_stack((start_xy_m[0] + x, start_xy_m[1] + path.y(x)))

    return pts


def _depth(start_xy_m: F64, target_xy_m: F64, strategy: str) -> float:
    depth = float(target_xy_m[0] - start_xy_m[0])
    if not depth > 1e-6:
        raise InputError(
            "target.x",
            float(target_xy_m[0]),
            f"strategy {strategy} follows y(x) forward: must exceed the start tip x {start_xy_m[0]:.6g} m "
            f"by > 1e-06 m (short by {start_xy_m[0] + 1e-6 - target_xy_m[0]:.3g} m)",
        )
    return depth


def wave_path(start_xy_m: F64, target_xy_m: F64, *, wave: TravellingWave | None = None) -> tuple[TipPath, SwimPath]:
    """Eq 4.2 with Eq 3.5's shape, amplitude scaled through the target.

    Raises
    ------
    InputError
        Target not ahead of the start tip, or at a node of the wave
        (sin(k D) ~ 0) with a lateral offset to reach.
    """
    wv = wave if wave is not None else TravellingWave()
    depth = _depth(start_xy_m, target_xy_m, "wave")
    offset = float(target_xy_m[1] - start_xy_m[1])
    shape = SwimPath(wv.c1, wv.c2, wv.k_per_m)
    y_unit = float(shape.y(depth))
    if abs(y_unit) < 1e-9 * depth:
        if offset == 0.0:
            return _swim(start_xy_m, target_xy_m, SwimPath(0.0, 0.0, wv.k_per_m)), SwimPath(0.0, 0.0, wv.k_per_m)
        raise InputError(
            "target.x",
            float(target_xy_m[0]),
            f"depth {depth:.6g} m is at a node of the wave (k = {wv.k_per_m:.6g} rad/m): it cannot reach "
            f"a lateral offset of {offset:.3g} m",
        )
    amp = offset / y_unit
    path = SwimPath(amp * wv.c1, amp * wv.c2, wv.k_per_m)
    return _swim(start_xy_m, target_xy_m, path), path


def min_energy_path(
    start_xy_m: F64, target_xy_m: F64, *, ei_nm2: float, link_lengths_m: ArrayLike
) -> tuple[TipPath, SwimPath]:
    """The least-bending-energy Eq 4.2 path to the target.

    k is bounded by the links (``k_bounds_from_links``). The thesis's
    |c1|, |c2| < 1 is not dimensionless (c2 is in 1/m) and, with x in metres,
    excludes every offset the prototype can reach at its short depths, so the
    bound is scaled as 20 / D (docs/errata/planner.md). The tip is moved by IK
    through via-points, so no follow-the-leader curvature bound applies.
    """
    depth = _depth(start_xy_m, target_xy_m, "min_energy")
    offset = float(target_xy_m[1] - start_xy_m[1])
    res = solve_min_energy_path(
        depth_m=depth,
        lateral_offset_m=offset,
        ei_nm2=ei_nm2,
        k_bounds=k_bounds_from_links(link_lengths_m),
        c_bound=max(1.0, 20.0 / depth),
    )
    if not res.success:
        raise UnreachableError(f"min_energy path to depth {depth:.6g} m, offset {offset:.3g} m: {res.message}")
    path = SwimPath(res.c1, res.c2, res.k)
    return _swim(start_xy_m, target_xy_m, path), path


def path_bending_energy(xy_m: F64, *, ei_nm2: float, n_segments: int = 64) -> float:
    """EI/2 int kappa^2 ds along a planar path, shape (K, 2) in order (J).

    The path is resampled at ``n_segments`` equal arc lengths (linear
    interpolation of the samples) and the curvature taken as each interior
    vertex's turning angle over the segment length, so int kappa^2 ds ~
    sum dtheta^2 / ds. The fixed resolution matters: a tip path that starts
    from rest under a joint-space cubic has curvature ~ s^(-1/2) at its ends
    (p ~ c t^2 + d t^3), whose energy integral diverges logarithmically, so
    this is the energy at a resolution of 1/n_segments of the path length.
    A straight path gives 0.
    """
    p = np.asarray(xy_m, dtype=np.float64)
    step = np.hypot(*np.diff(p, axis=0).T)
    s = np.concatenate(([0.0], np.cumsum(step)))
    if s[-1] <= 1e-9:
        return 0.0
    keep = np.concatenate(([True], step > 1e-12))
    su = np.linspace(0.0, s[-1], n_segments + 1)
    q = np.column_stack((np.interp(su, s[keep], p[keep, 0]), np.interp(su, s[keep], p[keep, 1])))
    d = np.diff(q, axis=0)
    ds = s[-1] / n_segments
    turn = np.arctan2(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0], np.sum(d[:-1] * d[1:], axis=1))
    # The n - 1 interior vertices stand for n - 1 of the n segment lengths: scale to the whole path.
    return float(0.5 * ei_nm2 * np.sum(turn * turn) / ds * n_segments / (n_segments - 1))


def build(
    *,
    strategy: str,
    actuation: Actuation,
    a0: F64,
    target_xy_m: F64,
    tf_s: float,
    a_goal: F64 | None = None,
    n_via: int = 16,
    n_hint: int | None = None,
) -> PlannedTrajectory:
    """Plan one strategy for duration ``tf_s`` (no limit checks: see ``plan.plan``).

    ``a_goal`` (actuator IK of the target) is reused by ``cubic`` when given;
    ``n_hint`` is passed to :func:`joint_hermite`.
    """
    prof = actuation.profile
    lengths = prof.geometry.lengths_m
    q0, _ = actuation.to_joints(a0[None, :], np.zeros((1, a0.size)))
    start_xy = tip_position(lengths, q0[0])
    if strategy == "cubic":
        goal = a_goal if a_goal is not None else actuation.ik(target_xy_m, seed=a0)
        act: Trajectory = cubic_actuator(a0=a0, a_goal=goal, tf_s=tf_s)
    elif strategy in ("spline", "wave", "min_energy"):
        if strategy == "spline":
            path = straight_path(start_xy, target_xy_m)
        elif strategy == "wave":
            path, _ = wave_path(start_xy, target_xy_m)
        else:
            path, _ = min_energy_path(
                start_xy, target_xy_m, ei_nm2=prof.flexural_rigidity_nm2,
                link_lengths_m=prof.geometry.link_lengths_m,
            )
        act, _ = via_point_actuator(actuation=actuation, path=path, a0=a0, tf_s=tf_s, n_via=n_via)
    else:
        raise InputError("strategy", strategy, f"expected one of {', '.join(STRATEGIES)}")
    joints, n_next = joint_hermite_sized(actuation, act, t0_s=0.0, tf_s=tf_s, n_hint=n_hint)
    tip = tip_position(lengths, joints.knot_q)
    heading = np.sum(joints.knot_q[:, 1:], axis=1)
    return PlannedTrajectory(
        strategy=strategy,
        joint_names=prof.joint_names,
        actuator_names=actuation.names,
        actuator=act,
        joints=joints,
        tip_xy_m=tip,
        tip_heading_rad=heading,
        target_xy_m=np.asarray(target_xy_m, dtype=np.float64),
        ei_nm2=prof.flexural_rigidity_nm2,
        lengths_m=lengths,
        n_intervals_hint=n_next,
    )
