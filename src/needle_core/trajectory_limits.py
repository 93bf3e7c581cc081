"""Limit checks of piecewise-cubic joint trajectories, with analytic extrema.

Re-exported by ``needle_core.trajectory``. Every trajectory there exposes
``segment_coefficients()``; on each cubic segment the position extrema are the
roots of the velocity, the velocity extremum is its vertex and the acceleration
(linear) peaks at the segment ends, so no sampling is needed. A trajectory
that Bernstein bounds of every segment already put inside every limit (the
usual case: a closed-loop correction checks two each time) is passed without
evaluating those candidates (``_clear``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import TrajectoryError

if TYPE_CHECKING:
    from .trajectory import Trajectory

__all__ = ["LimitViolation", "check_limits"]

F64 = NDArray[np.float64]


class LimitViolation(NamedTuple):
    """The worst excess of one joint over one limit."""

    joint: str
    kind: str
    t_s: float
    value: float
    limit: float
    excess: float

    @property
    def message(self) -> str:
        unit = "m" if self.joint == "insertion" else "rad"
        unit = {"position": unit, "velocity": f"{unit}/s", "acceleration": f"{unit}/s^2"}[self.kind]
        return (
            f"{self.joint}: {self.kind} {self.value:.6g} {unit} exceeds limit {self.limit:.6g} {unit}"
            f" by {self.excess:.3g} {unit} at t={self.t_s:.6g} s"
        )


def _extrema_candidates(a1: F64, a2: F64, a3: F64, h: F64) -> F64:
    """Local times (n, S, 5) where q or qd can be extreme on each segment (NaN = none).

    ``a1``, ``a2``, ``a3`` are the coefficients of every joint on every
    segment, shape (n, S); ``h`` the segment durations (S,). The candidates
    are both ends, the roots of the velocity and the vertex of the velocity.
    """
    # Roots of qd = a1 + 2 a2 tau + 3 a3 tau^2 (position extrema).
    qa, qb = 3.0 * a3, 2.0 * a2
    disc = qb * qb - 4.0 * qa * a1
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        lin = np.where(qb != 0.0, -a1 / qb, np.nan)
        cubic = np.abs(qa) > 1e-300
        r1 = np.where(cubic, (-qb + sq) / (2.0 * qa), lin)
        r2 = np.where(cubic, (-qb - sq) / (2.0 * qa), np.nan)
        # Vertex of qd (velocity extremum).
        rv = np.where(a3 != 0.0, -a2 / (3.0 * a3), np.nan)
    out = np.empty(a1.shape + (5,))
    out[..., 0] = 0.0
    out[..., 1] = h
    cand = out[..., 2:]
    cand[..., 0], cand[..., 1], cand[..., 2] = r1, r2, rv
    cand[~((cand >= 0.0) & (cand <= h[:, None]))] = np.nan
    return out


def _evaluate(coeffs: F64, breaks: F64) -> tuple[F64, F64, F64, F64, F64]:
    """q, qd, qdd, absolute time and validity at every candidate, each (n, S * 5)."""
    a0, a1, a2, a3 = (coeffs[:, j, :].T for j in range(4))  # each (n, S)
    tau = _extrema_candidates(a1, a2, a3, breaks[1:] - breaks[:-1])  # (n, S, 5)
    valid = ~np.isnan(tau)
    tt = np.where(valid, tau, 0.0)
    a0, a1, a2, a3 = (a[..., None] for a in (a0, a1, a2, a3))
    q = a0 + tt * (a1 + tt * (a2 + tt * a3))
    qd = a1 + tt * (2.0 * a2 + 3.0 * tt * a3)
    qdd = 2.0 * a2 + 6.0 * tt * a3
    t_abs = breaks[:-1, None] + tt
    n = coeffs.shape[2]
    return q.reshape(n, -1), qd.reshape(n, -1), qdd.reshape(n, -1), t_abs.reshape(n, -1), valid.reshape(n, -1)


_KINDS = ("position", "position", "velocity", "acceleration")

_CLEAR = 1e-9
"""How far (relative) inside every limit ``_clear`` must find a trajectory to skip the full check."""


def _clear(coeffs: F64, breaks: F64, pmin: F64, pmax: F64, vmax: F64, amax: F64) -> bool:
    """True when every limit certainly holds: a quick test that only ever passes a trajectory.

    Each segment in Bernstein form: the cubic lies within the hull of its four
    control points, its (quadratic) velocity within the hull of its three, and
    its acceleration, linear, peaks at an end. Each bound must lie inside its
    limit by ``_CLEAR`` of it (so a different order of rounding cannot pass
    what the full check would refuse); a trajectory that is not clear goes to
    the full check, which decides and names the excess.
    """
    a0, a1, a2, a3 = np.ascontiguousarray(coeffs.transpose(1, 0, 2))  # each (S, n)
    h = (breaks[1:] - breaks[:-1])[:, None]
    ha3 = h * a3
    acc = np.abs(np.concatenate((a2, a2 + 3.0 * ha3))).max(axis=0)  # half the ends' acceleration
    if not (acc <= (0.5 * (1.0 - _CLEAR)) * amax).all():
        return False
    ha2, hha3 = h * a2, h * ha3
    v_mid = a1 + ha2
    speed = np.abs(np.concatenate((a1, v_mid, v_mid + ha2 + 3.0 * hha3))).max(axis=0)
    if not (speed <= vmax * (1.0 - _CLEAR)).all():
        return False
    ctrl = np.concatenate((a0, a0 + h * a1 / 3.0, a0 + h * (a1 + v_mid) / 3.0, a0 + h * (v_mid + hha3)))
    margin = _CLEAR * np.maximum(np.abs(pmin), np.abs(pmax))
    return bool((ctrl.max(axis=0) <= pmax - margin).all() and (ctrl.min(axis=0) >= pmin + margin).all())


def check_limits(
    traj: "Trajectory",
    *,
    limits: object,
    names: Sequence[str],
    n_samples: int = 0,
) -> list[LimitViolation]:
    """Every joint's worst excess over its position, velocity and acceleration limits.

    Extrema are found analytically on each cubic segment (roots of the velocity
    for positions, the vertex of the velocity, segment ends for accelerations).
    ``n_samples`` > 0 adds that many uniformly spaced samples as extra
    candidates (a cross-check; not needed for exactness).

    Parameters
    ----------
    traj : Trajectory
    limits : needle_core.profiles.Limits
        ``position_min``, ``position_max``, ``velocity_max``, ``acceleration_max``.
    names : sequence of str, length n
        Joint names, used in the messages.

    Returns
    -------
    list of LimitViolation
        Empty when every limit holds; at most one entry per joint and limit,
        joint by joint in ``names`` order, each joint's in the order upper
        position, lower position, velocity, acceleration.
    """
    breaks, c = traj.segment_coefficients()
    n = c.shape[2]
    if len(names) != n:
        raise TrajectoryError(f"names: {len(names)} names for {n} joints")
    pmin = np.asarray(getattr(limits, "position_min"), dtype=np.float64)
    pmax = np.asarray(getattr(limits, "position_max"), dtype=np.float64)
    vmax = np.asarray(getattr(limits, "velocity_max"), dtype=np.float64)
    amax = np.asarray(getattr(limits, "acceleration_max"), dtype=np.float64)
    if n_samples == 0 and _clear(c, breaks, pmin, pmax, vmax, amax):
        return []
    qf, qdf, qddf, tf, vf = _evaluate(c, breaks)
    if n_samples > 0:
        ts = np.linspace(traj.t0_s, traj.tf_s, n_samples)
        s = traj.sample(ts)
        qf, qdf, qddf = (np.hstack((x, y.T)) for x, y in ((qf, s.q), (qdf, s.qd), (qddf, s.qdd)))
        tf = np.hstack((tf, np.broadcast_to(ts, (n, ts.size))))
        vf = np.hstack((vf, np.ones((n, ts.size), dtype=bool)))
    # (n, 4, M): excess over the upper and lower position, the speed and the acceleration limit.
    excess = np.stack((qf - pmax[:, None], pmin[:, None] - qf, np.abs(qdf) - vmax[:, None],
                       np.abs(qddf) - amax[:, None]), axis=1)
    excess = np.where(vf[:, None, :], excess, -np.inf)
    worst = np.argmax(excess, axis=2)  # (n, 4), the first of equal excesses
    worst_excess = np.max(excess, axis=2)
    out: list[LimitViolation] = []
    for i, k in zip(*np.nonzero(worst_excess > 1e-12)):
        j = int(worst[i, k])
        kind = _KINDS[k]
        value = float((qf, qf, qdf, qddf)[k][i, j])
        lim = float((pmax, pmin, vmax, amax)[k][i])
        lim_signed = math.copysign(lim, value) if kind != "position" else lim
        out.append(LimitViolation(names[i], kind, float(tf[i, j]), value, lim_signed, float(worst_excess[i, k])))
    return out
