"""Exact step times of one stepper motor from a piecewise cubic Hermite path.

The path of one actuator is given in (micro)step units as Hermite knots
``(t_s, pos_steps, vel_steps_per_s)``; between two knots the position is the
unique cubic matching both positions and both velocities.

Step convention (Klipper's itersolve): the motor's integer position is the
commanded position rounded to the nearest step, so a step is emitted each time
the commanded position crosses a half-step boundary ``n + 0.5``. Precisely,
with ``N`` the motor position, a forward step is emitted at the first instant
the position exceeds ``N + 0.5`` and a backward step at the first instant it
falls below ``N - 0.5``. A path that turns around between two boundaries
emits nothing, and one that merely touches a boundary without passing it
emits nothing either; the direction of each step is the sign of the path's
velocity at its boundary crossing.

Algorithm (vectorised): each segment's cubic is split at the roots of its
derivative into monotonic pieces; the motor position at the end of each piece
follows from the piece's end value and direction alone (``ceil(p - 1/2)``
going up, ``floor(p + 1/2)`` going down), so every boundary of every piece is
known at once. All crossings are then solved together, in cache-sized blocks:
a first guess from the distance travelled (sampled per piece, inverted by
linear interpolation), two Halley updates (third order), and a bracketed
Halley/bisection solve for any crossing whose final Newton step still exceeds
``SOLVE_TOL_S`` (those near turning points, where the velocity vanishes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import TrajectoryError

__all__ = [
    "SOLVE_TOL_S",
    "ActuatorTrack",
    "StepSchedule",
    "hermite_coefficients",
    "evaluate_track",
    "solve_step_times",
    "solve_step_times_scalar",
    "positions_from_schedule",
]

SOLVE_TOL_S = 1e-10
"""Convergence tolerance of a crossing time (s); well inside the 1 ns target."""

_BLOCK = 1 << 15  # steps solved per block: keeps the working arrays in cache
_SAMPLES = 8  # samples per monotonic piece for the first guesses
_EDGE = 1e-9  # derivative roots this close (relative) to a knot are the knot


@dataclass(frozen=True)
class ActuatorTrack:
    """Hermite knots of one actuator, in (micro)step units.

    Parameters
    ----------
    t_s : ndarray, shape (K,)
        Knot times (s), finite and strictly increasing, K >= 2.
    pos_steps : ndarray, shape (K,)
        Commanded position at each knot (steps, not rounded).
    vel_steps_per_s : ndarray, shape (K,)
        Commanded velocity at each knot (steps/s).
    """

    t_s: NDArray[np.float64]
    pos_steps: NDArray[np.float64]
    vel_steps_per_s: NDArray[np.float64]

    def __post_init__(self) -> None:
        arrays = []
        for name in ("t_s", "pos_steps", "vel_steps_per_s"):
            a = np.array(getattr(self, name), dtype=np.float64).reshape(-1)
            a.setflags(write=False)
            if not np.all(np.isfinite(a)):
                bad = int(np.flatnonzero(~np.isfinite(a))[0])
                raise TrajectoryError(f"ActuatorTrack.{name}[{bad}]: got {a[bad]!r}, every value must be finite")
            arrays.append(a)
            object.__setattr__(self, name, a)
        k = arrays[0].shape[0]
        if k < 2:
            raise TrajectoryError(f"ActuatorTrack.t_s: got {k} knot(s), need at least 2")
        for name, a in zip(("pos_steps", "vel_steps_per_s"), arrays[1:]):
            if a.shape[0] != k:
                raise TrajectoryError(f"ActuatorTrack.{name}: got {a.shape[0]} values, t_s has {k}")
        dt = np.diff(arrays[0])
        if np.any(dt <= 0.0):
            i = int(np.flatnonzero(dt <= 0.0)[0]) + 1
            raise TrajectoryError(
                f"ActuatorTrack.t_s[{i}]: got {arrays[0][i]!r} s after {arrays[0][i - 1]!r} s, must be strictly increasing"
            )

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


class StepSchedule(NamedTuple):
    """Step times and directions of one motor.

    Attributes
    ----------
    times_s : ndarray of float64, shape (M,)
        Time of every step (s, on the track's clock), non-decreasing.
    directions : ndarray of int8, shape (M,)
        +1 (forward) or -1 (backward) for each step.
    start_position_steps : int
        Motor position before the first step.
    end_position_steps : int
        Motor position after the last step, ``start + sum(directions)``.
    """

    times_s: NDArray[np.float64]
    directions: NDArray[np.int8]
    start_position_steps: int
    end_position_steps: int


def hermite_coefficients(track: ActuatorTrack) -> NDArray[np.float64]:
    """Power-basis coefficients of every segment in local time ``u = t - t_k``.

    Returns
    -------
    ndarray, shape (K - 1, 4)
        ``(a, b, c, d)`` with ``p(u) = a + b u + c u^2 + d u^3`` (steps, s).
    """
    h = np.diff(track.t_s)
    p0, p1 = track.pos_steps[:-1], track.pos_steps[1:]
    v0, v1 = track.vel_steps_per_s[:-1], track.vel_steps_per_s[1:]
    slope = (p1 - p0) / h
    c = (3.0 * slope - 2.0 * v0 - v1) / h
    d = (v0 + v1 - 2.0 * slope) / (h * h)
    return np.column_stack((p0, v0, c, d))


def evaluate_track(track: ActuatorTrack, t_s: ArrayLike) -> NDArray[np.float64]:
    """Commanded position (steps) at times ``t_s`` (clamped to the track's span)."""
    t = np.clip(np.asarray(t_s, dtype=np.float64), track.t_s[0], track.t_s[-1])
    seg = np.clip(np.searchsorted(track.t_s, t, side="right") - 1, 0, track.t_s.shape[0] - 2)
    co = hermite_coefficients(track)[seg]
    u = t - track.t_s[seg]
    return co[..., 0] + u * (co[..., 1] + u * (co[..., 2] + u * co[..., 3]))


def _default_start(p0: float) -> int:
    return int(math.floor(p0 + 0.5))


def _check_start(track: ActuatorTrack, start: int | None) -> int:
    p0 = float(track.pos_steps[0])
    if start is None:
        return _default_start(p0)
    if abs(p0 - start) > 0.5:
        raise TrajectoryError(
            f"start_position_steps: got {start}, the track starts at {p0:.6g} steps; "
            f"must be within 0.5 step of it (off by {abs(p0 - start):.6g})"
        )
    return int(start)


def _monotonic_pieces(track: ActuatorTrack, co: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Split every segment at its derivative's roots: (segment, ua, ub, pa, pb) per piece."""
    h = np.diff(track.t_s)
    n = h.shape[0]
    a3, b2, c1 = 3.0 * co[:, 3], 2.0 * co[:, 2], co[:, 1]
    roots = np.full((n, 2), np.nan)
    # Derivative 3d u^2 + 2c u + b; near-linear cases are those where the quadratic
    # term cannot move the derivative by a relative 1e-12 across the segment.
    scale = np.abs(b2) * h + np.abs(c1)
    quad = np.abs(a3) * h * h > 1e-12 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b2 * b2 - 4.0 * a3 * c1
        sq = np.sqrt(np.where(disc > 0.0, disc, 0.0))
        # Numerically stable pair of roots.
        qq = -0.5 * (b2 + np.copysign(sq, b2))
        r1 = np.where(quad & (disc > 0.0), qq / a3, np.nan)
        r2 = np.where(quad & (disc > 0.0), c1 / qq, np.nan)
        lin = ~quad & (b2 != 0.0)
        r1 = np.where(lin, -c1 / b2, r1)
    roots[:, 0], roots[:, 1] = r1, r2
    # Roots within rounding of a knot are the knot itself (a path arriving at rest):
    # splitting there would evaluate the cubic instead of using the exact knot value.
    edge = _EDGE * h[:, None]
    roots[~((roots > edge) & (roots < h[:, None] - edge))] = np.nan
    roots.sort(axis=1)
    bounds = np.column_stack((np.zeros(n), roots, h))  # (n, 4), NaN roots sort last
    bounds = np.sort(bounds, axis=1)
    valid = ~np.isnan(bounds)
    # Pieces are consecutive finite breakpoints; h was placed among them by sorting.
    ua = bounds[:, :-1]
    ub = bounds[:, 1:]
    ok = valid[:, 1:]
    seg = np.broadcast_to(np.arange(n)[:, None], ua.shape)[ok]
    ua, ub = ua[ok], ub[ok]
    c: NDArray[np.float64] = co[seg]

    def poly(u: NDArray[np.float64]) -> NDArray[np.float64]:
        return c[:, 0] + u * (c[:, 1] + u * (c[:, 2] + u * c[:, 3]))

    # Exact knot values at the ends of segments (no re-evaluation rounding).
    pa = np.where(ua == 0.0, track.pos_steps[seg], poly(ua))
    pb = np.where(ub == h[seg], track.pos_steps[seg + 1], poly(ub))
    return seg, ua, ub, pa, pb


def _piece_states(pa: NDArray[np.float64], pb: NDArray[np.float64], start: int) -> tuple[NDArray[np.int64], ...]:
    """Direction of every piece and the motor position before and after it."""
    direction = np.sign(pb - pa).astype(np.int64)
    after = np.where(direction > 0, np.ceil(pb - 0.5), np.floor(pb + 0.5)).astype(np.int64)
    # A flat piece keeps the previous state: forward-fill from the last moving piece.
    moving = direction != 0
    idx = np.where(moving, np.arange(pa.shape[0]), -1)
    np.maximum.accumulate(idx, out=idx)
    filled = np.where(idx >= 0, after[np.maximum(idx, 0)], start)
    before = np.concatenate(([start], filled[:-1]))
    return direction, before, filled


def _solve_block(
    g0: NDArray[np.float64],
    g1: NDArray[np.float64],
    g2: NDArray[np.float64],
    g3: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    u: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Roots of the increasing cubics ``g(u) = g0 + g1 u + g2 u^2 + g3 u^3`` in [lo, hi]."""
    active = np.arange(u.shape[0])
    for it in range(100):
        uu = u[active]
        a0, a1, a2, a3 = g0[active], g1[active], g2[active], g3[active]
        lo_a, hi_a = lo[active], hi[active]
        g = a0 + uu * (a1 + uu * (a2 + uu * a3))
        gp = a1 + uu * (2.0 * a2 + 3.0 * a3 * uu)
        gpp = 2.0 * a2 + 6.0 * a3 * uu
        neg = g < 0.0
        lo_a = np.where(neg, uu, lo_a)
        hi_a = np.where(neg, hi_a, uu)
        with np.errstate(divide="ignore", invalid="ignore"):
            new = uu - 2.0 * g * gp / (2.0 * gp * gp - g * gpp)
        # A vanishing derivative stalls Halley (zero update far from the root): bisect.
        bad = ~((new >= lo_a) & (new <= hi_a)) | ~(gp > 0.0)
        new = np.where(bad, 0.5 * (lo_a + hi_a), new)
        new = np.where(g == 0.0, uu, new)
        lo[active], hi[active], u[active] = lo_a, hi_a, new
        newton_ok = np.abs(g) <= SOLVE_TOL_S * gp
        done = ((np.abs(new - uu) <= SOLVE_TOL_S) & newton_ok) | (hi_a - lo_a <= SOLVE_TOL_S) | (g == 0.0)
        if it >= 1 and active.shape[0] > 0:
            active = active[~done]
        if active.shape[0] == 0:
            break
    return u


def solve_step_times(track: ActuatorTrack, *, start_position_steps: int | None = None) -> StepSchedule:
    """Every step time of ``track``, vectorised (see the module docstring).

    Parameters
    ----------
    track : ActuatorTrack
        Hermite knots in step units.
    start_position_steps : int, optional
        Motor position at ``t_s[0]``; default ``floor(pos_steps[0] + 1/2)``. It
        must lie within half a step of the track's first position.

    Returns
    -------
    StepSchedule
        Crossing times solved to ``SOLVE_TOL_S``.

    Notes
    -----
    First guesses come from inverting, by linear interpolation, the distance
    travelled (steps, summed over all pieces, so monotonic in time) sampled at
    ``_SAMPLES`` points per piece; two Halley updates then converge almost every
    crossing, and the few that do not (near turning points, where the velocity
    vanishes) are finished by the bracketed solver.
    """
    start = _check_start(track, start_position_steps)
    co = hermite_coefficients(track)
    seg, ua, ub, pa, pb = _monotonic_pieces(track, co)
    direction, before, after = _piece_states(pa, pb, start)
    counts = np.abs(after - before) * (direction != 0)
    total = int(counts.sum())
    end = int(after[-1]) if after.shape[0] else start
    if total == 0:
        return StepSchedule(np.zeros(0), np.zeros(0, dtype=np.int8), start, end)
    s = direction.astype(np.float64)
    c = co[seg] * s[:, None]
    t0 = track.t_s[seg]
    # Distance travelled before each piece, and at sample points within it.
    travel = np.abs(pb - pa)
    offset = np.cumsum(travel) - travel
    frac = np.linspace(0.0, 1.0, _SAMPLES + 1)
    us = ua[:, None] + (ub - ua)[:, None] * frac
    ps = c[:, 0:1] + us * (c[:, 1:2] + us * (c[:, 2:3] + us * c[:, 3:4]))
    arc_s = (ps - (s * pa)[:, None] + offset[:, None]).reshape(-1)
    np.maximum.accumulate(arc_s, out=arc_s)
    t_samples = (t0[:, None] + us).reshape(-1)
    # Per piece: g(u) = s (p(u) - B_k) = c0 - s before - 1/2 - k, and arc(B_k) = base + k.
    g0_base = c[:, 0] - s * before - 0.5
    arc_base = offset + s * (before - pa) + 0.5
    cum = np.cumsum(counts)
    first = cum - counts
    times = np.empty(total)
    for b0 in range(0, total, _BLOCK):
        b1 = min(total, b0 + _BLOCK)
        p0 = int(np.searchsorted(cum, b0, side="right"))
        p1 = int(np.searchsorted(cum, b1 - 1, side="right")) + 1
        sub = np.minimum(cum[p0:p1], b1) - np.maximum(first[p0:p1], b0)
        k = np.arange(b0, b1, dtype=np.float64) - np.repeat(first[p0:p1], sub)
        g0 = np.repeat(g0_base[p0:p1], sub) - k
        g1 = np.repeat(c[p0:p1, 1], sub)
        g2 = np.repeat(c[p0:p1, 2], sub)
        g3 = np.repeat(c[p0:p1, 3], sub)
        tb = np.repeat(t0[p0:p1], sub)
        # Only this block's pieces' samples: a short, cache-resident table.
        rows = slice(p0 * (_SAMPLES + 1), p1 * (_SAMPLES + 1))
        u = np.interp(np.repeat(arc_base[p0:p1], sub) + k, arc_s[rows], t_samples[rows]) - tb
        for _ in range(2):
            g = g0 + u * (g1 + u * (g2 + u * g3))
            gp = g1 + u * (2.0 * g2 + 3.0 * g3 * u)
            gpp = 2.0 * g2 + 6.0 * g3 * u
            with np.errstate(divide="ignore", invalid="ignore"):
                u -= 2.0 * g * gp / (2.0 * gp * gp - g * gpp)
        # Accept where the Newton step from the result is below tolerance.
        g = g0 + u * (g1 + u * (g2 + u * g3))
        gp = g1 + u * (2.0 * g2 + 3.0 * g3 * u)
        pieces = np.repeat(np.arange(p0, p1), sub)
        lo, hi = ua[pieces], ub[pieces]
        bad = ~(np.abs(g) <= SOLVE_TOL_S * gp) | ~(u >= lo) | ~(u <= hi)
        if np.any(bad):
            i = np.flatnonzero(bad)
            guess = np.clip(np.nan_to_num(u[i], nan=0.0), lo[i], hi[i])
            u[i] = _solve_block(g0[i], g1[i], g2[i], g3[i], lo[i].copy(), hi[i].copy(), guess)
        times[b0:b1] = tb + u
    dirs = np.repeat(direction.astype(np.int8), counts)
    return StepSchedule(times, dirs, start, end)


# --------------------------------------------------------------------- reference


def _scalar_roots(b: float, c: float, d: float, h: float) -> list[float]:
    """Roots of ``b + 2c u + 3d u^2`` in (0, h), by the quadratic formula."""
    A, B, C = 3.0 * d, 2.0 * c, b
    out: list[float] = []
    if abs(A) * h * h > 1e-12 * (abs(B) * h + abs(C)):
        disc = B * B - 4.0 * A * C
        if disc > 0.0:
            sq = math.sqrt(disc)
            out = [(-B - sq) / (2.0 * A), (-B + sq) / (2.0 * A)]
    elif B != 0.0:
        out = [-C / B]
    edge = _EDGE * h
    return sorted(r for r in out if edge < r < h - edge)


def solve_step_times_scalar(track: ActuatorTrack, *, start_position_steps: int | None = None) -> StepSchedule:
    """Plain-Python reference: per-boundary bisection, one step at a time.

    Same convention as :func:`solve_step_times`; slow, for tests and the
    benchmark baseline. Each crossing is bisected to a bracket of 1e-12 s.
    """
    state = _check_start(track, start_position_steps)
    start = state
    times: list[float] = []
    dirs: list[int] = []
    t: list[float] = track.t_s.tolist()
    p: list[float] = track.pos_steps.tolist()
    v: list[float] = track.vel_steps_per_s.tolist()
    for i in range(len(t) - 1):
        h = t[i + 1] - t[i]
        slope = (p[i + 1] - p[i]) / h
        a, b = p[i], v[i]
        c = (3.0 * slope - 2.0 * v[i] - v[i + 1]) / h
        d = (v[i] + v[i + 1] - 2.0 * slope) / (h * h)

        def f(u: float) -> float:
            return a + u * (b + u * (c + u * d))

        cuts = [0.0] + _scalar_roots(b, c, d, h) + [h]
        for j in range(len(cuts) - 1):
            ua, ub = cuts[j], cuts[j + 1]
            pa = p[i] if ua == 0.0 else f(ua)
            pb = p[i + 1] if ub == h else f(ub)
            if pb > pa:
                while state + 0.5 < pb:
                    times.append(t[i] + _bisect(f, state + 0.5, ua, ub, 1))
                    dirs.append(1)
                    state += 1
            elif pb < pa:
                while state - 0.5 > pb:
                    times.append(t[i] + _bisect(f, state - 0.5, ua, ub, -1))
                    dirs.append(-1)
                    state -= 1
    return StepSchedule(np.array(times, dtype=np.float64), np.array(dirs, dtype=np.int8), start, state)


def _bisect(f: Callable[[float], float], target: float, lo: float, hi: float, sign: int) -> float:
    for _ in range(200):
        if hi - lo <= 1e-12:
            break
        mid = 0.5 * (lo + hi)
        if sign * (f(mid) - target) < 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def positions_from_schedule(schedule: StepSchedule, t_s: ArrayLike) -> NDArray[np.int64]:
    """Motor position (steps) at sample times ``t_s``, counting steps at or before each."""
    t = np.asarray(t_s, dtype=np.float64)
    cum = np.concatenate(([0], np.cumsum(schedule.directions.astype(np.int64))))
    n = np.searchsorted(schedule.times_s, t, side="right")
    return schedule.start_position_steps + cum[n]
