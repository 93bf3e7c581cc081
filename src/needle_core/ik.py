"""Inverse kinematics of the active needle: independent joints and the coupled mechanism.

Independent joints (``thesis4``)
    q = [x, theta2, ..., theta_{n+1}] has n + 1 unknowns for two tip equations
    (three with a heading), so the chain is redundant (Ch 3.2.1.4). The
    redundancy is resolved by *minimum bending*: of all in-limit solutions the
    one with the smallest sum of squared revolute angles, found as a bounded
    constrained minimisation (SLSQP) and then polished with minimum-norm
    Gauss-Newton steps on the free joints until the tip is within ``tol_m``.
Coupled mechanism (``prototype``)
    One swim-wave motor sets every revolute angle, theta = f(phi), so the
    unknowns are x and phi and the system is square. The tip height depends on
    phi alone; every root of y(phi) = y_target is bracketed on a grid, refined,
    and the insertion follows from the x equation.

A target that cannot be reached raises :class:`UnreachableError` whose message
says why (outside the workspace by how much, behind the needle base, or which
limit blocks it and by how much). There is never a silent nearest guess.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from .errors import InputError, UnreachableError
from .ik_base import TOL_M, IkResult, check_target, limit_text
from .ik_coupled import CoupledMechanism, motor_angle_limits, solve_ik_coupled
from .kinematics import check_q, forward_kinematics, jacobian, tip_position
from .profiles import RigProfile

__all__ = [
    "IkResult",
    "CoupledMechanism",
    "solve_ik",
    "solve_ik_coupled",
    "solve_ik_for_profile",
    "motor_angle_limits",
]


# --------------------------------------------------------------------------- independent joints


def _annulus_sweep_distance(
    point: NDArray[np.float64], *, x0_lo: float, x0_hi: float, lengths: NDArray[np.float64]
) -> float:
    """Distance from ``point`` to the free-angle reach of a chain whose root slides on y = 0.

    The root (first revolute joint) lies anywhere on [x0_lo, x0_hi] x {0}; with
    joint angles unlimited the chain reaches the annulus r_in <= r <= r_out
    around the root, r_out = sum L, r_in = max(0, 2 max L - sum L). Returns 0
    inside the union of those annuli.
    """
    r_out = float(np.sum(lengths))
    r_in = max(0.0, 2.0 * float(np.max(lengths)) - r_out) if lengths.size else 0.0
    px, py = float(point[0]), float(point[1])
    nearest = min(max(px, x0_lo), x0_hi)
    d_near = math.hypot(px - nearest, py)
    if d_near > r_out:
        return d_near - r_out
    # The farthest root on the segment gives the largest radius; inside r_in of every root is a hole.
    d_far = max(math.hypot(px - x0_lo, py), math.hypot(px - x0_hi, py))
    if d_far < r_in:
        return r_in - d_far
    return 0.0


# --------------------------------------------------------------------------- independent joints


def _polish(
    lengths: NDArray[np.float64],
    q: NDArray[np.float64],
    goal: NDArray[np.float64],
    heading: float | None,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    tol_m: float,
) -> tuple[NDArray[np.float64], int]:
    """Minimum-norm Gauss-Newton on the joints not at a limit, until the residual is < tol/100."""
    q = np.clip(q, lo, hi)
    steps = 0
    for steps in range(1, 40):
        r = _residual(lengths, q, goal, heading)
        if np.linalg.norm(r) < 1e-2 * tol_m:
            return q, steps
        jac = _residual_jacobian(lengths, q, heading)
        free = (q > lo + 1e-12) & (q < hi - 1e-12)
        if not np.any(free):
            break
        dq = np.zeros_like(q)
        dq[free] = -np.linalg.lstsq(jac[:, free], r, rcond=None)[0]
        q = np.clip(q + dq, lo, hi)
    return q, steps


def _residual(
    lengths: NDArray[np.float64], q: NDArray[np.float64], goal: NDArray[np.float64], heading: float | None
) -> NDArray[np.float64]:
    r = tip_position(lengths, q) - goal[:2]
    if heading is None:
        return r
    return np.append(r, np.sum(q[1:]) - heading)


def _residual_jacobian(
    lengths: NDArray[np.float64], q: NDArray[np.float64], heading: float | None
) -> NDArray[np.float64]:
    jac = jacobian(lengths, q)
    if heading is None:
        return jac
    row = np.ones((1, q.shape[0]))
    row[0, 0] = 0.0
    return np.vstack((jac, row))


def _default_seeds(
    lengths: NDArray[np.float64], goal: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> list[NDArray[np.float64]]:
    """A bent guess toward the target, its mirror and the straight needle."""
    n = lengths.shape[0] - 1
    reach = float(np.sum(lengths[1:]))
    bend = math.asin(max(-1.0, min(1.0, goal[1] / reach))) if reach > 0 else 0.0
    seeds = []
    for sign in (1.0, -1.0, 0.0):
        theta = np.full(n, sign * bend / max(n, 1) * 1.5)
        x = goal[0] - lengths[0] - float(np.sum(lengths[1:] * np.cos(np.cumsum(theta))))
        seeds.append(np.clip(np.concatenate(([x], theta)), lo, hi))
    return seeds


def _min_bending(
    lengths: NDArray[np.float64],
    goal: NDArray[np.float64],
    heading: float | None,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    seed: NDArray[np.float64],
) -> tuple[NDArray[np.float64], int]:
    """SLSQP: minimise 0.5 |theta|^2 subject to the tip (and heading) equations and the bounds."""

    def cost(q: NDArray[np.float64]) -> float:
        return 0.5 * float(q[1:] @ q[1:])

    def cost_grad(q: NDArray[np.float64]) -> NDArray[np.float64]:
        g = q.copy()
        g[0] = 0.0
        return g

    cons = {
        "type": "eq",
        "fun": lambda q: _residual(lengths, q, goal, heading),
        "jac": lambda q: _residual_jacobian(lengths, q, heading),
    }
    res = minimize(
        cost,
        seed,
        jac=cost_grad,
        method="SLSQP",
        bounds=list(zip(lo, hi)),
        constraints=[cons],
        options={"maxiter": 200, "ftol": 1e-14},
    )
    return np.asarray(res.x, dtype=np.float64), int(res.nit)


def _violation(q: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.float64]:
    """How far each joint lies outside its limits, as a fraction of its range (m and rad made comparable)."""
    return (np.maximum(q - hi, 0.0) + np.maximum(lo - q, 0.0)) / (hi - lo)


def _least_violation(
    lengths: NDArray[np.float64],
    goal: NDArray[np.float64],
    heading: float | None,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    seed: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The configuration reaching the target that exceeds the joint limits least (squared, per range)."""
    span = hi - lo

    def cost(q: NDArray[np.float64]) -> float:
        over = _violation(q, lo, hi)
        return float(over @ over) + 1e-6 * float(q[1:] @ q[1:])

    def cost_grad(q: NDArray[np.float64]) -> NDArray[np.float64]:
        g = 2.0 * (np.maximum(q - hi, 0.0) - np.maximum(lo - q, 0.0)) / span**2
        g[1:] += 2e-6 * q[1:]
        return g

    cons = {
        "type": "eq",
        "fun": lambda q: _residual(lengths, q, goal, heading),
        "jac": lambda q: _residual_jacobian(lengths, q, heading),
    }
    res = minimize(cost, seed, jac=cost_grad, method="SLSQP", constraints=[cons],
                   options={"maxiter": 300, "ftol": 1e-14})
    return np.asarray(res.x, dtype=np.float64)


def _describe(goal: NDArray[np.float64], heading: float | None) -> str:
    where = f"target ({goal[0]:.6g}, {goal[1]:.6g}) m"
    return where if heading is None else f"{where} with heading {heading:.6g} rad"


def _outside_workspace(
    profile: RigProfile,
    goal: NDArray[np.float64],
    heading: float | None,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    tol_m: float,
) -> str | None:
    """The reason if the target lies outside the reach of the chain with free angles, else None."""
    lengths = profile.geometry.lengths_m
    x0_lo, x0_hi = lo[0] + lengths[0], hi[0] + lengths[0]
    if heading is None:
        point, chain = goal, lengths[1:]
    else:
        # The last link is fixed by the heading: its root must be reachable by the rest.
        point = goal - lengths[-1] * np.array([math.cos(heading), math.sin(heading)])
        chain = lengths[1:-1]
    if chain.size:
        gap = _annulus_sweep_distance(point, x0_lo=x0_lo, x0_hi=x0_hi, lengths=chain)
    else:
        gap = math.hypot(point[0] - min(max(point[0], x0_lo), x0_hi), point[1])
    if gap > tol_m:
        return f"{_describe(goal, heading)} is outside the workspace by {gap:.3g} m (stroke {lo[0]:.6g}..{hi[0]:.6g} m)"
    return None


def _explain_independent(
    profile: RigProfile,
    goal: NDArray[np.float64],
    heading: float | None,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    tol_m: float,
) -> str:
    """Why no in-limit configuration reaches the target."""
    outside = _outside_workspace(profile, goal, heading, lo, hi, tol_m)
    if outside is not None:
        return outside
    lengths = profile.geometry.lengths_m
    x0_lo = lo[0] + lengths[0]
    what = _describe(goal, heading)
    if goal[0] < x0_lo:
        return (
            f"{what} is behind the needle base: {x0_lo - goal[0]:.3g} m behind the first revolute joint "
            f"at the shortest insertion ({x0_lo:.6g} m)"
        )
    best: NDArray[np.float64] | None = None
    for seed in _default_seeds(lengths, goal, np.full_like(lo, -math.pi), np.full_like(hi, math.pi)):
        cand = _least_violation(lengths, goal, heading, lo, hi, seed)
        if np.linalg.norm(_residual(lengths, cand, goal, heading)) > 1e3 * tol_m:
            continue
        if best is None or np.sum(_violation(cand, lo, hi) ** 2) < np.sum(_violation(best, lo, hi) ** 2):
            best = cand
    if best is not None:
        over = _violation(best, lo, hi)
        order = [int(j) for j in np.argsort(-over) if over[j] > 1e-9]
        if order:
            texts = [
                str(limit_text(profile.joint_names[j], float(best[j]), float(lo[j]), float(hi[j]), "m" if j == 0 else "rad"))
                for j in order
            ]
            return f"{what} is blocked by joint limits (least excess shown): " + "; ".join(texts)
    return f"{what}: the solver found no in-limit configuration within {tol_m:.3g} m"


def solve_ik(
    *,
    profile: RigProfile,
    target_xy_m: ArrayLike,
    heading_rad: float | None = None,
    q_seed: ArrayLike | None = None,
    tol_m: float = TOL_M,
) -> IkResult:
    """Minimum-bending IK of a chain with independent joints.

    Parameters
    ----------
    profile : RigProfile
        An independent-joint profile (``profile.coupled`` is False).
    target_xy_m : array_like, shape (2,)
        Tip target (m), world frame.
    heading_rad : float, optional
        Tip heading (rad from the world x axis): the sum of revolute angles,
        not reduced modulo 2 pi.
    q_seed : array_like, shape (n + 1,), optional
        Starting configuration; by default a few guesses are tried.
    tol_m : float
        Largest accepted tip error (m); also the heading tolerance (rad).

    Returns
    -------
    IkResult
        The in-limit solution of least sum of squared revolute angles found.

    Raises
    ------
    UnreachableError
        With the reason: outside the workspace, behind the base, or a joint limit.
    InputError
        Malformed target or seed, or a coupled profile.
    """
    if profile.coupled:
        raise InputError("profile", profile.name, "solve_ik needs independent joints; use solve_ik_coupled")
    goal = check_target(target_xy_m)
    if heading_rad is not None and not math.isfinite(heading_rad):
        raise InputError("heading_rad", heading_rad, "expected a finite angle in rad")
    lengths = profile.geometry.lengths_m
    lo, hi = (np.asarray(v, dtype=np.float64) for v in (profile.limits.position_min, profile.limits.position_max))
    n_eq = 2 if heading_rad is None else 3
    if lengths.shape[0] < n_eq:
        raise InputError("heading_rad", heading_rad, f"{profile.name} has too few joints for {n_eq} equations")
    outside = _outside_workspace(profile, goal, heading_rad, lo, hi, tol_m)
    if outside is not None:
        raise UnreachableError(outside)
    seeds = _default_seeds(lengths, goal, lo, hi)
    if q_seed is not None:
        seeds.insert(0, np.clip(check_q(q_seed, lengths.shape[0], field="q_seed"), lo, hi))
    best: tuple[float, NDArray[np.float64], int] | None = None
    total_iter = 0
    for seed in seeds:
        q, nit = _min_bending(lengths, goal, heading_rad, lo, hi, seed)
        q, polish_steps = _polish(lengths, q, goal, heading_rad, lo, hi, tol_m)
        total_iter += nit + polish_steps
        err = _residual(lengths, q, goal, heading_rad)
        if np.linalg.norm(err[:2]) <= tol_m and (heading_rad is None or abs(err[2]) <= tol_m):
            cost = float(q[1:] @ q[1:])
            if best is None or cost < best[0] - 1e-12:
                best = (cost, q, total_iter)
    if best is None:
        raise UnreachableError(_explain_independent(profile, goal, heading_rad, lo, hi, tol_m))
    q = best[1]
    tip = forward_kinematics(lengths, q).tip
    residual = math.hypot(tip.x_m - goal[0], tip.y_m - goal[1])
    return IkResult(q=q, tip=tip, residual_m=residual, iterations=total_iter)


def solve_ik_for_profile(
    *,
    profile: RigProfile,
    target_xy_m: ArrayLike,
    heading_rad: float | None = None,
    mechanism: CoupledMechanism | None = None,
) -> IkResult:
    """Dispatch on ``profile.coupled``: :func:`solve_ik_coupled` (needs ``mechanism``) or :func:`solve_ik`."""
    if profile.coupled:
        if mechanism is None:
            raise InputError("mechanism", None, f"{profile.name} is coupled: a CoupledMechanism is required")
        if heading_rad is not None:
            raise InputError("heading_rad", heading_rad, f"{profile.name} has one swim-wave motor: heading is not free")
        return solve_ik_coupled(profile=profile, target_xy_m=target_xy_m, mechanism=mechanism)
    return solve_ik(profile=profile, target_xy_m=target_xy_m, heading_rad=heading_rad)
