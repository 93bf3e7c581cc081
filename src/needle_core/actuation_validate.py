"""The driver's image of a joint trajectory, and every check it must pass.

:class:`JointTrajectoryData` is the ROS-free image of a
``trajectory_msgs/JointTrajectory``; :func:`validate_trajectory` rejects a
malformed or unsafe one with a message naming the field or joint, the value
and the limit. Between knots the driver follows the cubic Hermite through the
knots' positions and velocities, so the position, speed and acceleration
limits are checked analytically within every segment, not only at the knots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import LimitError, MechanismError, TrajectoryError
from .mechanism import BarMechanism
from .profiles import RigProfile

__all__ = [
    "JointTrajectoryData",
    "TrajectoryBounds",
    "validate_trajectory",
    "as_arrays",
    "segment_coefficients",
    "segment_extremes",
    "segment_peaks",
]


@dataclass(frozen=True)
class JointTrajectoryData:
    """A joint trajectory as received, before validation.

    Parameters
    ----------
    joint_names : tuple of str
        Names of the columns, any order of the profile's joints.
    t_s : array_like, shape (K,)
        ``time_from_start`` of every point (s).
    positions : array_like, shape (K, n)
        Per point, one value per name (m for ``insertion``, rad otherwise). May
        be ragged as received; validation reports the point and its length.
    velocities : array_like, shape (K, n), optional
        Required by the driver (the Hermite segments need them); a point with
        an empty list counts as missing.
    accelerations : array_like, shape (K, n), optional
        Optional; checked for finiteness, length and the acceleration limit.
    """

    joint_names: tuple[str, ...]
    t_s: Any
    positions: Any
    velocities: Any = None
    accelerations: Any = None


@dataclass(frozen=True)
class TrajectoryBounds:
    """Size and shape bounds on an accepted trajectory."""

    max_points: int = 100_000
    max_duration_s: float = 3600.0
    min_interval_s: float = 1e-3
    start_tolerance: float = 1e-3
    rest_fraction: float = 1e-6
    moving_start: bool = False
    """A splice: the trajectory continues a running one, so it may start moving."""


def _matrix(field: str, rows: Any, k: int, names: tuple[str, ...], *, optional: bool) -> NDArray[np.float64] | None:
    """Rows as a (K, n) float array, naming the point whose length is wrong."""
    n = len(names)
    if rows is None:
        if optional:
            return None
        raise TrajectoryError(f"{field}: missing; the driver needs a velocity for every joint at every point")
    if isinstance(rows, np.ndarray) and rows.ndim == 2:
        if rows.shape[0] != k:
            raise TrajectoryError(f"{field}: got {rows.shape[0]} points, t_s has {k}")
        if rows.shape[1] != n:
            raise TrajectoryError(f"{field}[0]: got {rows.shape[1]} values, expected {n} (one per joint name)")
        return np.asarray(rows, dtype=np.float64)
    rows = list(rows)
    if len(rows) != k:
        raise TrajectoryError(f"{field}: got {len(rows)} points, t_s has {k}")
    lengths = [len(r) for r in rows]
    if optional and all(m == 0 for m in lengths):
        return None
    for i, m in enumerate(lengths):
        if m == 0:
            raise TrajectoryError(f"{field}[{i}]: missing at point {i} (t = point {i}); given at other points")
        if m != n:
            raise TrajectoryError(f"{field}[{i}]: got {m} values, expected {n} (one per joint name {list(names)})")
    return np.asarray(rows, dtype=np.float64)


def _finite(field: str, a: NDArray[np.float64], names: tuple[str, ...] | None) -> None:
    bad = ~np.isfinite(a)
    if np.any(bad):
        idx = np.argwhere(bad)[0]
        where = f"{field}[{idx[0]}]" + (f"[{names[idx[1]]}]" if names is not None else "")
        raise TrajectoryError(f"{where}: got {float(a[tuple(idx)])!r}, every value must be finite")


def as_arrays(
    traj: JointTrajectoryData, *, profile: RigProfile
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
    """Structural checks, then ``(t_s, positions, velocities, accelerations)`` in profile order.

    Raises
    ------
    TrajectoryError
        Names missing, unknown, duplicated or miscounted; no or one point;
        ragged or non-finite values; times negative, unsorted, repeated.
    """
    expected = profile.joint_names
    names = tuple(traj.joint_names)
    if not names:
        raise TrajectoryError(f"joint_names: empty, expected {list(expected)}")
    for i, nm in enumerate(names):
        if not isinstance(nm, str) or not nm:
            raise TrajectoryError(f"joint_names[{i}]: got {nm!r}, expected a joint name of {list(expected)}")
    dup = sorted({nm for nm in names if names.count(nm) > 1})
    if dup:
        raise TrajectoryError(f"joint_names: {dup[0]!r} appears {names.count(dup[0])} times")
    unknown = [nm for nm in names if nm not in expected]
    if unknown:
        raise TrajectoryError(f"joint_names: unknown joint {unknown[0]!r}; profile {profile.name!r} has {list(expected)}")
    missing = [nm for nm in expected if nm not in names]
    if missing:
        raise TrajectoryError(f"joint_names: missing {missing}; every one of {list(expected)} is required")
    if len(names) != len(expected):
        raise TrajectoryError(f"joint_names: got {len(names)} names, expected {len(expected)}")
    t = np.asarray(traj.t_s, dtype=np.float64)
    if t.ndim != 1:
        raise TrajectoryError(f"t_s: got shape {t.shape}, expected one time per point")
    k = t.shape[0]
    if k == 0:
        raise TrajectoryError("points: empty trajectory, at least 2 points are needed")
    if k == 1:
        raise TrajectoryError("points: only 1 point; at least 2 are needed (the driver does not jump)")
    _finite("t_s", t, None)
    pos = _matrix("positions", traj.positions, k, names, optional=False)
    vel = _matrix("velocities", traj.velocities, k, names, optional=False)
    acc = _matrix("accelerations", traj.accelerations, k, names, optional=True)
    assert pos is not None and vel is not None
    _finite("positions", pos, names)
    _finite("velocities", vel, names)
    if acc is not None:
        _finite("accelerations", acc, names)
    if t[0] < 0.0:
        raise TrajectoryError(f"t_s[0]: got {float(t[0])!r} s, time_from_start must be >= 0")
    dt = np.diff(t)
    if np.any(dt < 0.0):
        i = int(np.flatnonzero(dt < 0.0)[0]) + 1
        raise TrajectoryError(f"t_s[{i}]: got {float(t[i])!r} s after {float(t[i - 1])!r} s; times must increase")
    if np.any(dt == 0.0):
        i = int(np.flatnonzero(dt == 0.0)[0]) + 1
        raise TrajectoryError(f"t_s[{i}]: {float(t[i])!r} s repeats the previous point's time")
    order = [names.index(nm) for nm in expected]
    return t, pos[:, order], vel[:, order], (acc[:, order] if acc is not None else None)


def segment_coefficients(t: NDArray[np.float64], p: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Hermite power-basis coefficients per segment and column: a, b, c, d each (K-1, n)."""
    h = np.diff(t)[:, None]
    slope = np.diff(p, axis=0) / h
    c = (3.0 * slope - 2.0 * v[:-1] - v[1:]) / h
    d = (v[:-1] + v[1:] - 2.0 * slope) / (h * h)
    return p[:-1], v[:-1], c, d


def _segment_candidates(t: NDArray[np.float64], p: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Per segment and column: where the extremes may lie and the values there.

    ``(h, cand, vals, uvc, speeds, accs)``: the segments' lengths; the position candidates
    (the ends and the derivative's roots, local time) and the positions there; the speed
    candidates (the ends and the velocity's turning point) and the speeds there; the
    accelerations at both ends (linear within a segment). Each stacked on axis 0.
    """
    a, b, c, d = segment_coefficients(t, p, v)
    h = np.diff(t)[:, None] * np.ones_like(a)
    # Candidates for position extremes: the ends and the derivative's roots.
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = c * c - 3.0 * d * b
        sq = np.sqrt(np.where(disc > 0.0, disc, 0.0))
        r1 = np.where(d != 0.0, (-c - sq) / (3.0 * d), np.where(c != 0.0, -b / (2.0 * c), 0.0))
        r2 = np.where(d != 0.0, (-c + sq) / (3.0 * d), 0.0)
        uv = np.where(d != 0.0, -c / (3.0 * d), 0.0)
    zero = np.zeros_like(a)
    cand = np.stack([zero, h, np.clip(r1, 0.0, h), np.clip(r2, 0.0, h)], axis=0)
    cand = np.nan_to_num(cand, nan=0.0)
    vals = a + cand * (b + cand * (c + cand * d))
    uvc = np.stack([zero, h, np.clip(np.nan_to_num(uv), 0.0, h)], axis=0)
    speeds = np.abs(b + uvc * (2.0 * c + 3.0 * d * uvc))
    accs = np.abs(np.stack([2.0 * c, 2.0 * c + 6.0 * d * h], axis=0))
    return h, cand, vals, uvc, speeds, accs


def segment_extremes(t: NDArray[np.float64], p: NDArray[np.float64], v: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """Analytic extremes of every Hermite segment, per column.

    Returns
    -------
    dict
        ``pos_min``, ``pos_max``, ``speed``, ``accel`` with shape (K-1, n), and
        ``pos_min_t``, ``pos_max_t``, ``speed_t``, ``accel_t`` (s) where they occur.
    """
    h, cand, vals, uvc, speeds, accs = _segment_candidates(t, p, v)
    i_min, i_max = vals.argmin(axis=0), vals.argmax(axis=0)
    i_sp = speeds.argmax(axis=0)
    i_ac = accs.argmax(axis=0)
    t0 = t[:-1][:, None]

    def pick(arr: NDArray[np.float64], idx: NDArray[np.intp]) -> NDArray[np.float64]:
        picked: NDArray[np.float64] = np.take_along_axis(arr, idx[None], axis=0)[0]
        return picked

    return {
        "pos_min": pick(vals, i_min),
        "pos_min_t": t0 + pick(cand, i_min),
        "pos_max": pick(vals, i_max),
        "pos_max_t": t0 + pick(cand, i_max),
        "speed": pick(speeds, i_sp),
        "speed_t": t0 + pick(uvc, i_sp),
        "accel": pick(accs, i_ac),
        "accel_t": t0 + pick(np.stack([np.zeros_like(h), h], axis=0), i_ac),
    }


def segment_peaks(t: NDArray[np.float64], p: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Over all segments, per column: ``(pos_min, pos_max, speed, accel)``, each shape (n,).

    The same values as :func:`segment_extremes` reduced over the segments, without the
    times and per-segment picks that only a message needs.
    """
    _, _, vals, _, speeds, accs = _segment_candidates(t, p, v)
    return vals.min(axis=(0, 1)), vals.max(axis=(0, 1)), speeds.max(axis=(0, 1)), accs.max(axis=(0, 1))


def _unit(j: int) -> str:
    return "m" if j == 0 else "rad"


def _limits(t: NDArray[np.float64], pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64] | None, profile: RigProfile, *, check_rates: bool) -> None:
    lo, hi, vmax, amax = profile.limits.as_arrays()
    # Every check at once: a trajectory within its limits (every closed-loop correction) costs
    # a few array passes; one that is not is checked again below, in order, for the message.
    pmin, pmax, speed, accel = segment_peaks(t, pos, vel)
    fine = bool(np.all(pos.min(axis=0) >= lo) and np.all(pos.max(axis=0) <= hi)
                and np.all(pmin >= lo - 1e-12) and np.all(pmax <= hi + 1e-12))
    if fine and check_rates:
        fine = bool(np.all(np.abs(vel).max(axis=0) <= vmax) and np.all(speed <= vmax * (1.0 + 1e-9))
                    and (acc is None or np.all(np.abs(acc).max(axis=0) <= amax))
                    and np.all(accel <= amax * (1.0 + 1e-9)))
    if not fine:
        _limit_problem(t, pos, vel, acc, profile, check_rates=check_rates)


def _limit_problem(t: NDArray[np.float64], pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64] | None, profile: RigProfile, *, check_rates: bool) -> None:
    """Raise for the first limit broken, joint by joint (the order the messages follow)."""
    names = profile.joint_names
    lo, hi, vmax, amax = profile.limits.as_arrays()
    for j, nm in enumerate(names):
        u = _unit(j)
        k = int(np.argmin(pos[:, j]))
        if pos[k, j] < lo[j]:
            raise LimitError(f"{nm}: {pos[k, j]:.6g} {u} at point {k} is below the travel minimum {lo[j]:.6g} {u} by {lo[j] - pos[k, j]:.3g} {u}")
        k = int(np.argmax(pos[:, j]))
        if pos[k, j] > hi[j]:
            raise LimitError(f"{nm}: {pos[k, j]:.6g} {u} at point {k} exceeds the travel maximum {hi[j]:.6g} {u} by {pos[k, j] - hi[j]:.3g} {u}")
    ext = segment_extremes(t, pos, vel)
    for j, nm in enumerate(names):
        u = _unit(j)
        s = int(np.argmin(ext["pos_min"][:, j]))
        if ext["pos_min"][s, j] < lo[j] - 1e-12:
            raise LimitError(f"{nm}: the segment after point {s} dips to {ext['pos_min'][s, j]:.6g} {u} at t = {ext['pos_min_t'][s, j]:.6g} s, below the travel minimum {lo[j]:.6g} {u} (overshoot between knots)")
        s = int(np.argmax(ext["pos_max"][:, j]))
        if ext["pos_max"][s, j] > hi[j] + 1e-12:
            raise LimitError(f"{nm}: the segment after point {s} rises to {ext['pos_max'][s, j]:.6g} {u} at t = {ext['pos_max_t'][s, j]:.6g} s, above the travel maximum {hi[j]:.6g} {u} (overshoot between knots)")
    if not check_rates:
        return
    for j, nm in enumerate(names):
        u = _unit(j)
        k = int(np.argmax(np.abs(vel[:, j])))
        if abs(vel[k, j]) > vmax[j]:
            raise LimitError(f"{nm}: velocity {vel[k, j]:.6g} {u}/s at point {k} exceeds the limit {vmax[j]:.6g} {u}/s by {abs(vel[k, j]) - vmax[j]:.3g} {u}/s")
        s = int(np.argmax(ext["speed"][:, j]))
        if ext["speed"][s, j] > vmax[j] * (1.0 + 1e-9):
            raise LimitError(f"{nm}: speed {ext['speed'][s, j]:.6g} {u}/s within the segment after point {s} (t = {ext['speed_t'][s, j]:.6g} s) exceeds the limit {vmax[j]:.6g} {u}/s")
        if acc is not None:
            k = int(np.argmax(np.abs(acc[:, j])))
            if abs(acc[k, j]) > amax[j]:
                raise LimitError(f"{nm}: acceleration {acc[k, j]:.6g} {u}/s^2 given at point {k} exceeds the limit {amax[j]:.6g} {u}/s^2")
        s = int(np.argmax(ext["accel"][:, j]))
        if ext["accel"][s, j] > amax[j] * (1.0 + 1e-9):
            raise LimitError(f"{nm}: acceleration {ext['accel'][s, j]:.6g} {u}/s^2 within the segment after point {s} (t = {ext['accel_t'][s, j]:.6g} s) exceeds the limit {amax[j]:.6g} {u}/s^2")


def _coupling(t: NDArray[np.float64], pos: NDArray[np.float64], vel: NDArray[np.float64], profile: RigProfile, mechanism: BarMechanism) -> None:
    names = profile.joint_names[1:]
    th = pos[:, 1:]
    tol = profile.mechanism.tolerance_rad
    reach = np.abs(mechanism.joint_ratios) * mechanism.max_base_angle_rad
    over = np.abs(th) - reach[None, :]
    if np.any(over > tol):
        k, j = np.unravel_index(int(np.argmax(over)), over.shape)
        raise MechanismError(f"{names[j]}: {th[k, j]:.6g} rad at point {k} is beyond the mechanism's reach {reach[j]:.6g} rad (crank dead centre) by {over[k, j]:.3g} rad")
    _, res = mechanism.motor_angle_array(th)
    worst = int(np.argmax(res))
    if res[worst] > tol:
        raise MechanismError(f"{', '.join(names)}: {np.array2string(th[worst], precision=6)} rad at point {worst} cannot be produced by the single swim-wave motor: residual {res[worst]:.3g} rad exceeds tolerance {tol:.3g} rad (joint ratios {list(mechanism.joint_ratios)})")
    a, b, c, d = segment_coefficients(t, th, vel[:, 1:])
    hm = 0.5 * np.diff(t)[:, None]
    mid = a + hm * (b + hm * (c + hm * d))
    _, res = mechanism.motor_angle_array(mid)
    s = int(np.argmax(res))
    if res[s] > tol:
        raise MechanismError(f"{', '.join(names)}: midway through the segment after point {s} the joints are {np.array2string(mid[s], precision=6)} rad, residual {res[s]:.3g} rad from the single-motor mechanism exceeds tolerance {tol:.3g} rad (inconsistent velocities)")


def validate_trajectory(
    traj: JointTrajectoryData,
    *,
    profile: RigProfile,
    current_q: ArrayLike | None = None,
    start_tolerance: float | None = None,
    mechanism: BarMechanism | None = None,
    bounds: TrajectoryBounds = TrajectoryBounds(),
    check_rates: bool = True,
    unactuated: str = "reject",
) -> None:
    """Raise on the first problem of ``traj``; return None if the driver can run it.

    Parameters
    ----------
    traj : JointTrajectoryData
    profile : RigProfile
    current_q : array_like, shape (n_joints,), optional
        Where the rig is now (profile order); the first point must be within
        ``start_tolerance`` (m or rad) of it in every joint.
    start_tolerance : float, optional
        Default ``bounds.start_tolerance``.
    mechanism : BarMechanism, optional
        Coupled profiles: default ``BarMechanism.from_profile(profile)``.
    bounds : TrajectoryBounds
    check_rates : bool
        Check the velocity and acceleration limits (off while time scaling).
    unactuated : {'reject', 'ignore'}
        Independent-joint profiles: the driver has no revolute actuator, so
        revolute motion is rejected unless ``'ignore'``.

    Raises
    ------
    TrajectoryError, LimitError, MechanismError
        With a message naming the field or joint, the value and the limit.
    """
    t, pos, vel, acc = as_arrays(traj, profile=profile)
    names = profile.joint_names
    k = t.shape[0]
    if k > bounds.max_points:
        raise TrajectoryError(f"points: got {k}, more than the limit of {bounds.max_points}")
    if t[-1] > bounds.max_duration_s:
        raise TrajectoryError(f"t_s[-1]: {t[-1]:.6g} s is longer than the limit of {bounds.max_duration_s:.6g} s")
    dt = np.diff(t)
    i = int(np.argmin(dt))
    if dt[i] < bounds.min_interval_s:
        raise TrajectoryError(f"t_s[{i + 1}]: {dt[i]:.3g} s after point {i}, shorter than the minimum interval {bounds.min_interval_s:.3g} s")
    vmax = profile.limits.as_arrays()[2]
    ends = (("final", k - 1),) if bounds.moving_start else (("first", 0), ("final", k - 1))
    for end, row in ends:
        j = int(np.argmax(np.abs(vel[row]) / vmax))
        if abs(vel[row, j]) > bounds.rest_fraction * vmax[j]:
            raise TrajectoryError(f"velocities[{row}][{names[j]}]: {vel[row, j]:.6g} {_unit(j)}/s at the {end} point; the trajectory must {'start' if row == 0 else 'end'} at rest (|v| <= {bounds.rest_fraction * vmax[j]:.3g})")
    _limits(t, pos, vel, acc, profile, check_rates=check_rates)
    if profile.coupled:
        mech = mechanism if mechanism is not None else BarMechanism.from_profile(profile)
        if mech.n_revolute != profile.n_revolute:
            raise MechanismError(f"mechanism: drives {mech.n_revolute} joints, profile {profile.name!r} has {profile.n_revolute}")
        _coupling(t, pos, vel, profile, mech)
    elif profile.n_revolute and unactuated == "reject":
        span = pos[:, 1:].max(axis=0) - pos[:, 1:].min(axis=0)
        moving = np.maximum(span, np.abs(vel[:, 1:]).max(axis=0))
        j = int(np.argmax(moving))
        if moving[j] > profile.mechanism.tolerance_rad:
            raise MechanismError(f"{names[j + 1]}: moves by {span[j]:.6g} rad, but profile {profile.name!r} has independent joints and the driver has no actuator for them (unactuated='reject'; tolerance {profile.mechanism.tolerance_rad:.3g} rad)")
    elif unactuated not in ("reject", "ignore"):
        raise TrajectoryError(f"unactuated: got {unactuated!r}, expected 'reject' or 'ignore'")
    if current_q is not None:
        q = np.asarray(current_q, dtype=np.float64).reshape(-1)
        if q.shape[0] != len(names):
            raise TrajectoryError(f"current_q: got {q.shape[0]} values, expected {len(names)} ({list(names)})")
        _finite("current_q", q[None, :], names)
        tol = bounds.start_tolerance if start_tolerance is None else float(start_tolerance)
        off = np.abs(pos[0] - q)
        j = int(np.argmax(off))
        if off[j] > tol:
            raise TrajectoryError(f"positions[0][{names[j]}]: {pos[0, j]:.6g} {_unit(j)} starts {off[j]:.3g} {_unit(j)} from the current position {q[j]:.6g} {_unit(j)}, more than the start tolerance {tol:.3g}")
