"""Limit checks of piecewise-cubic joint trajectories, with analytic extrema.

Re-exported by ``needle_core.trajectory``. Every trajectory there exposes
``segment_coefficients()``; on each cubic segment the position extrema are the
roots of the velocity, the velocity extremum is its vertex and the acceleration
(linear) peaks at the segment ends, so no sampling is needed.
"""

from __future__ import annotations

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


def _extrema_candidates(c: F64, h: F64) -> F64:
    """Local times (S, n, 4) where q or qd can be extreme on each segment (NaN = none)."""
    a1, a2, a3 = c[:, 1, :], c[:, 2, :], c[:, 3, :]
    hh = np.broadcast_to(h[:, None], a1.shape)
    # Roots of qd = a1 + 2 a2 tau + 3 a3 tau^2 (position extrema).
    qa, qb = 3.0 * a3, 2.0 * a2
    disc = qb * qb - 4.0 * qa * a1
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        lin = np.where(qb != 0.0, -a1 / qb, np.nan)
        r1 = np.where(np.abs(qa) > 1e-300, (-qb + sq) / (2.0 * qa), lin)
        r2 = np.where(np.abs(qa) > 1e-300, (-qb - sq) / (2.0 * qa), np.nan)
        # Vertex of qd (velocity extremum).
        rv = np.where(a3 != 0.0, -a2 / (3.0 * a3), np.nan)
    cand = np.stack((r1, r2, rv), axis=-1)
    cand = np.where((cand >= 0.0) & (cand <= hh[..., None]), cand, np.nan)
    return np.concatenate((np.zeros(a1.shape + (1,)), hh[..., None], cand), axis=-1)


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
        Empty when every limit holds; at most one entry per joint and limit.
    """
    breaks, c = traj.segment_coefficients()
    n = c.shape[2]
    if len(names) != n:
        raise TrajectoryError(f"names: {len(names)} names for {n} joints")
    h = np.diff(breaks)
    tau = _extrema_candidates(c, h)  # (S, n, C)
    a = [c[:, j, :][..., None] for j in range(4)]
    tt = np.nan_to_num(tau, nan=0.0)
    q = a[0] + tt * (a[1] + tt * (a[2] + tt * a[3]))
    qd = a[1] + tt * (2.0 * a[2] + 3.0 * tt * a[3])
    qdd = 2.0 * a[2] + 6.0 * tt * a[3]
    valid = ~np.isnan(tau)
    t_abs = breaks[:-1, None, None] + tt
    # (S, n, C) -> (n, S*C)
    flat = [np.moveaxis(v, 1, 0).reshape(n, -1) for v in (q, qd, qdd, t_abs, valid)]
    qf, qdf, qddf, tf, vf = flat
    if n_samples > 0:
        ts = np.linspace(traj.t0_s, traj.tf_s, n_samples)
        s = traj.sample(ts)
        qf, qdf, qddf = (np.hstack((x, y.T)) for x, y in ((qf, s.q), (qdf, s.qd), (qddf, s.qdd)))
        tf = np.hstack((tf, np.broadcast_to(ts, (n, ts.size))))
        vf = np.hstack((vf, np.ones((n, ts.size), dtype=bool)))
    pmin = np.asarray(getattr(limits, "position_min"), dtype=np.float64)
    pmax = np.asarray(getattr(limits, "position_max"), dtype=np.float64)
    vmax = np.asarray(getattr(limits, "velocity_max"), dtype=np.float64)
    amax = np.asarray(getattr(limits, "acceleration_max"), dtype=np.float64)
    out: list[LimitViolation] = []
    for i, name in enumerate(names):
        checks = (
            ("position", qf[i] - pmax[i], qf[i], pmax[i]),
            ("position", pmin[i] - qf[i], qf[i], pmin[i]),
            ("velocity", np.abs(qdf[i]) - vmax[i], qdf[i], vmax[i]),
            ("acceleration", np.abs(qddf[i]) - amax[i], qddf[i], amax[i]),
        )
        for kind, excess, value, lim in checks:
            ex = np.where(vf[i], excess, -np.inf)
            j = int(np.argmax(ex))
            if ex[j] > 1e-12:
                lim_signed = float(np.copysign(lim, value[j])) if kind != "position" else float(lim)
                out.append(LimitViolation(name, kind, float(tf[i, j]), float(value[j]), lim_signed, float(ex[j])))
    return out
