"""IK of the coupled needle: one swim-wave motor sets every revolute angle.

theta = mechanism.joint_angles(phi), so the unknowns are the insertion x and the
motor angle phi and the system is square. The tip height depends on phi alone:
every root of y(phi) = y_target on the motor's travel is bracketed on a grid and
refined (Brent), and the insertion follows from the x equation. Among in-limit
roots the one nearest the seed (default phi = 0) is returned; otherwise
:class:`UnreachableError` says which limit blocks it and by how much.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from .errors import InputError, NeedleError, UnreachableError
from .ik_base import TOL_M, IkResult, check_target, limit_text
from .kinematics import forward_kinematics
from .profiles import RigProfile

__all__ = ["CoupledMechanism", "motor_angle_limits", "solve_ik_coupled"]

# Samples of the motor travel when bracketing roots of y(phi): two roots closer than
# 1/400 of the travel would be missed, far finer than any linkage's turning points.
_GRID = 401


@runtime_checkable
class CoupledMechanism(Protocol):
    """What the IK needs of a mechanism that drives every revolute joint from one motor.

    ``motor_angle_limits_rad`` may be an attribute, a property or a method
    returning ``(low, high)``; :func:`motor_angle_limits` reads any of them.
    """

    n_revolute: int

    def joint_angles(self, motor_angle_rad: float) -> NDArray[np.float64]:
        """Revolute angles theta2, theta3, ... (rad), shape (n_revolute,)."""
        ...

    def joint_angles_derivative(self, motor_angle_rad: float) -> NDArray[np.float64]:
        """d theta / d phi, shape (n_revolute,)."""
        ...

    @property
    def motor_angle_limits_rad(self) -> tuple[float, float]:
        """Travel of the motor (rad), low then high."""
        ...


def motor_angle_limits(mechanism: CoupledMechanism) -> tuple[float, float]:
    """``(low, high)`` motor limits, whether the mechanism exposes them as attribute or method."""
    lim = mechanism.motor_angle_limits_rad
    if callable(lim):
        lim = lim()
    lo, hi = float(lim[0]), float(lim[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputError("mechanism.motor_angle_limits_rad", (lo, hi), "expected finite low < high")
    return lo, hi


def _coupled_tip(
    lengths: NDArray[np.float64], theta: NDArray[np.float64]
) -> tuple[float, float]:
    """Tip offset from the first revolute joint (m), (dx, y), for revolute angles ``theta``."""
    phi = np.cumsum(theta)
    return float(np.sum(lengths[1:] * np.cos(phi))), float(np.sum(lengths[1:] * np.sin(phi)))


def _grid_heights(lengths: NDArray[np.float64], mechanism: CoupledMechanism,
                  grid: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tip height over the first revolute joint (m) at every motor angle of ``grid``.

    With the mechanism's ``joint_angles_array`` (a BarMechanism has it) the whole grid is one
    numpy evaluation. One angle at a time, a solve for the prototype took about 4.7 ms, nearly
    all of it here; a closed-loop correction falls back to this solve when its Newton step
    from the seed does not converge.
    """
    many = getattr(mechanism, "joint_angles_array", None)
    if many is None:
        return np.array([_coupled_tip(lengths, mechanism.joint_angles(float(p)))[1] for p in grid])
    theta = np.asarray(many(grid), dtype=np.float64)
    heights: NDArray[np.float64] = np.sum(lengths[1:] * np.sin(np.cumsum(theta, axis=1)), axis=1)
    return heights


def _y_roots(
    lengths: NDArray[np.float64], mechanism: CoupledMechanism, y_target: float, lo: float, hi: float
) -> tuple[list[float], int]:
    """Every motor angle in [lo, hi] with tip height y_target, refined to machine precision."""
    grid = np.linspace(lo, hi, _GRID)
    vals = _grid_heights(lengths, mechanism, grid) - y_target
    roots: list[float] = []
    iters = 0
    for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
        if fa == 0.0:
            roots.append(float(a))
        elif fa * fb < 0.0:
            r, info = brentq(
                lambda p: _coupled_tip(lengths, mechanism.joint_angles(p))[1] - y_target,
                float(a), float(b), xtol=1e-15, rtol=1e-15, full_output=True,
            )
            iters += info.iterations
            roots.append(float(r))
    if vals[-1] == 0.0:
        roots.append(float(hi))
    return roots, iters


def _beyond_motor_limits(
    lengths: NDArray[np.float64], mechanism: CoupledMechanism, y_target: float, lo: float, hi: float
) -> float | None:
    """The motor angle nearest the travel that would reach ``y_target``, if the mechanism can go there."""
    span = hi - lo
    found: list[float] = []
    for a, b in ((hi, hi + span), (lo - span, lo)):
        try:
            roots, _ = _y_roots(lengths, mechanism, y_target, a, b)
        except NeedleError:
            continue  # the mechanism itself cannot move that far: not a motor-limit question
        found.extend(roots)
    if not found:
        return None
    return min(found, key=lambda p: min(abs(p - lo), abs(p - hi)))


def solve_ik_coupled(
    *,
    profile: RigProfile,
    target_xy_m: ArrayLike,
    mechanism: CoupledMechanism,
    seed: float | None = None,
    tol_m: float = TOL_M,
) -> IkResult:
    """IK of the coupled needle: insertion x and swim-wave motor angle phi.

    Parameters
    ----------
    profile : RigProfile
        Geometry and joint limits; ``profile.n_revolute`` must equal
        ``mechanism.n_revolute``.
    target_xy_m : array_like, shape (2,)
        Tip target (m).
    mechanism : CoupledMechanism
        theta = mechanism.joint_angles(phi).
    seed : float, optional
        Preferred motor angle (rad): of several solutions the nearest is
        returned; by default the one of smallest |phi|.
    tol_m : float
        Largest accepted tip error (m).

    Raises
    ------
    UnreachableError
        Outside the motor's reach in y, the insertion beyond the stroke (or
        behind the base), or a revolute angle beyond its limit; with how much.
    """
    goal = check_target(target_xy_m)
    if mechanism.n_revolute != profile.n_revolute:
        raise InputError("mechanism.n_revolute", mechanism.n_revolute, f"expected {profile.n_revolute} for {profile.name}")
    lengths = profile.geometry.lengths_m
    lo_q, hi_q = (np.asarray(v, dtype=np.float64) for v in (profile.limits.position_min, profile.limits.position_max))
    m_lo, m_hi = motor_angle_limits(mechanism)
    roots, iters = _y_roots(lengths, mechanism, float(goal[1]), m_lo, m_hi)
    where = f"target ({goal[0]:.6g}, {goal[1]:.6g}) m"
    if not roots:
        beyond = _beyond_motor_limits(lengths, mechanism, float(goal[1]), m_lo, m_hi)
        if beyond is not None:
            side = m_hi if beyond > m_hi else m_lo
            raise UnreachableError(
                f"{where} is blocked by the motor limit: motor angle {beyond:.6g} rad is beyond "
                f"limit {side:.6g} rad by {abs(beyond - side):.3g} rad"
            )
        ys = _grid_heights(lengths, mechanism, np.linspace(m_lo, m_hi, _GRID))
        y_min, y_max = float(ys.min()), float(ys.max())
        gap = goal[1] - y_max if goal[1] > y_max else y_min - goal[1]
        raise UnreachableError(
            f"{where} is outside the workspace by {gap:.3g} m: the motor's travel "
            f"{m_lo:.6g}..{m_hi:.6g} rad reaches tip heights {y_min:.6g}..{y_max:.6g} m"
        )
    feasible: list[tuple[float, NDArray[np.float64]]] = []
    blocked: list[tuple[float, str]] = []
    for phi in roots:
        theta = np.asarray(mechanism.joint_angles(phi), dtype=np.float64)
        dx, _ = _coupled_tip(lengths, theta)
        q = np.concatenate(([goal[0] - lengths[0] - dx], theta))
        over = np.maximum(q - hi_q, 0.0) + np.maximum(lo_q - q, 0.0)
        if np.all(over <= 1e-12):
            feasible.append((phi, np.clip(q, lo_q, hi_q)))
            continue
        j = int(np.argmax(over))
        if j == 0 and q[0] < lo_q[0]:
            reason = (f"{where} is behind the needle base: insertion would be {q[0]:.6g} m, "
                      f"{lo_q[0] - q[0]:.3g} m behind the stroke's start {lo_q[0]:.6g} m")
        elif j == 0:
            reason = (f"{where} is outside the workspace by {q[0] - hi_q[0]:.3g} m: "
                      + str(limit_text("insertion", float(q[0]), float(lo_q[0]), float(hi_q[0]), "m")))
        else:
            reason = (f"{where} is blocked by a joint limit at motor angle {phi:.6g} rad: "
                      + str(limit_text(profile.joint_names[j], float(q[j]), float(lo_q[j]), float(hi_q[j]), "rad")))
        blocked.append((float(over[j]), reason))
    if not feasible:
        raise UnreachableError(min(blocked)[1])
    ref = 0.0 if seed is None else float(seed)
    phi, q = min(feasible, key=lambda f: abs(f[0] - ref))
    tip = forward_kinematics(lengths, q).tip
    residual = math.hypot(tip.x_m - goal[0], tip.y_m - goal[1])
    if residual > tol_m:
        raise UnreachableError(f"{where}: root refinement stopped {residual:.3g} m from the target (> {tol_m:.3g} m)")
    return IkResult(q=q, tip=tip, residual_m=residual, iterations=iters, motor_angle_rad=phi)
