"""Energy-optimal swim-wave paths: the thesis's Ch 4 method and a well-posed version.

The thesis's method (Ch 4.1.3-4.2) minimises the bending energy of Eq 4.6 over
(c1, c2, k) under the tip-force constraint Eq 4.5, for every 1 cm of depth,
with k in [20, 120] and |c1|, |c2| < 1, starting each increment from the
previous one. ``solve_thesis_increments`` does exactly that. The problem is
ill-posed: Eq 4.5 is y'''/y = const, unchanged when (c1, c2) are scaled
together, while the energy scales with their square, so the infimum is the
straight needle c1 = c2 = 0 and where a solver stops depends on its tolerances
and iteration cap. Eq 4.7's (0.01, -0.04, 71) is one such stopping point, and
it meets Eq 4.5 only for EI ~ 1.8e-6 N m^2 (``eq_4_7_assessment``).

The well-posed problem the planner's ``min_energy`` strategy executes
(``solve_min_energy_path``) fixes the scale by asking the path to reach a
lateral offset at the target depth, y(D) = delta, and bounds the curvature
(joint limits) and the lateral tissue force. Lengths are in metres: with x in
m, Eq 4.7 deflects the tip by about 0.1 mm at 24 cm, which is what Ch 4.2
reports ("in order of 0.1mm"); with x in cm it would be tens of centimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from .energy import (
    bending_energy,
    bending_energy_and_gradient,
    bending_energy_true_curvature,
    bending_gram,
    eq_4_3_stiffness,
    eq_4_5_bracket,
    eq_4_5_residual,
)
from .errors import InputError
from .wave import SwimPath

__all__ = [
    "THESIS_EQ_4_7",
    "THESIS_K_BOUNDS",
    "COLLAPSE_C",
    "PathProblem",
    "PathResult",
    "Eq47Assessment",
    "solve_path",
    "solve_thesis_increments",
    "eq_4_7_assessment",
    "k_bounds_from_links",
    "curvature_limit_from_joints",
    "solve_min_energy_path",
]

F64 = NDArray[np.float64]

THESIS_EQ_4_7 = (0.01, -0.04, 71.0)
"""Eq 4.7's (c1, c2, k) at 24 cm."""
THESIS_K_BOUNDS = (20.0, 120.0)
COLLAPSE_C = 1e-9
"""Below this |c1|, |c2| an increment has fallen to the straight needle."""


@dataclass(frozen=True)
class PathProblem:
    """One increment of the thesis's method: minimise Eq 4.6 on [0, D] under Eq 4.5 at x = D.

    Attributes
    ----------
    depth_m : float
        Insertion depth D (m).
    ei_nm2 : float
        Flexural rigidity (N m^2).
    kelvin : tuple of float
        (E1 N/m, E2 N/m, eta N s/m, tau s); Ch 4.2 takes all four as 1.
    k_bounds : tuple of float
        Wave-number range (rad/m).
    c_bound : float
        |c1|, |c2| <= c_bound.
    literal : bool
        Eq 4.5 as printed (divided by y, exponent E2^2/eta) or as derived.
    """

    depth_m: float
    ei_nm2: float
    kelvin: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    k_bounds: tuple[float, float] = THESIS_K_BOUNDS
    c_bound: float = 1.0
    literal: bool = True


class PathResult(NamedTuple):
    """Outcome of one path optimisation.

    ``constraint_residual`` is Eq 4.5's residual at the tip for the thesis's
    method (N/m literal, N derived), and the largest constraint violation (m or
    1/m) for the min-energy path.
    """

    success: bool
    c1: float
    c2: float
    k: float
    cost_j: float
    iterations: int
    constraint_residual: float
    message: str
    depth_m: float = float("nan")


def _residual_and_jac(p: PathProblem, v: F64) -> tuple[float, F64]:
    c1, c2, k = (float(t) for t in v)
    e1, e2, eta, tau = p.kelvin
    x = p.depth_m
    r = float(eq_4_5_residual(c1=c1, c2=c2, k=k, x_m=x, ei_nm2=p.ei_nm2, e1=e1, e2=e2, eta=eta, tau_s=tau, literal=p.literal))
    s, c = math.sin(k * x), math.cos(k * x)
    amp, damp = c1 * x + c2 * x * x, c1 + 2.0 * c2 * x
    y = amp * s
    d3 = 6 * c2 * k * c - 3 * k * k * damp * s - k**3 * amp * c
    dy = np.array([x * s, x * x * s, amp * x * c])
    dd3 = np.array(
        [
            -3 * k * k * s - k**3 * x * c,
            6 * k * c - 6 * k * k * x * s - k**3 * x * x * c,
            6 * c2 * c - 6 * c2 * k * x * s - 6 * k * damp * s - 3 * k * k * damp * x * c
            - 3 * k * k * amp * c + k**3 * amp * x * s,
        ]
    )
    if p.literal:
        jac = p.ei_nm2 * (dd3 * y - d3 * dy) / (y * y)
    else:
        stiff = eq_4_3_stiffness(e1=e1, e2=e2, eta=eta, tau_s=tau)
        jac = p.ei_nm2 * dd3 - stiff * dy
    return r, jac


def solve_path(problem: PathProblem, *, x0: Sequence[float], max_iter: int = 200) -> PathResult:
    """Solve one increment with SLSQP (exact gradients of Eq 4.6 and Eq 4.5)."""
    p = problem
    _positive("depth_m", p.depth_m)
    _positive("ei_nm2", p.ei_nm2)
    scale = 1.0 / max(bending_energy(c1=x0[0], c2=x0[1], k=x0[2], depth_m=p.depth_m, ei_nm2=p.ei_nm2), 1e-300)

    def fun(v: F64) -> tuple[float, F64]:
        eg = bending_energy_and_gradient(c1=v[0], c2=v[1], k=v[2], depth_m=p.depth_m, ei_nm2=p.ei_nm2)
        return eg.energy_j * scale, eg.gradient * scale

    def cons(v: F64) -> float:
        return _residual_and_jac(p, v)[0]

    def cons_jac(v: F64) -> F64:
        return _residual_and_jac(p, v)[1]

    cb = p.c_bound

    def stop_when_collapsed(xk: F64) -> None:
        # Past this point SLSQP only shrinks (c1, c2) further toward 0.
        if max(abs(xk[0]), abs(xk[1])) < COLLAPSE_C:
            raise StopIteration

    res = minimize(
        fun,
        np.asarray(x0, dtype=np.float64),
        jac=True,
        method="SLSQP",
        bounds=[(-cb, cb), (-cb, cb), p.k_bounds],
        constraints=[{"type": "eq", "fun": cons, "jac": cons_jac}],
        options={"maxiter": max_iter, "ftol": 1e-12},
        callback=stop_when_collapsed,
    )
    c1, c2, k = (float(t) for t in res.x)
    resid = cons(res.x)
    cost = bending_energy(c1=c1, c2=c2, k=k, depth_m=p.depth_m, ei_nm2=p.ei_nm2)
    ok = bool(res.success)
    msg = str(res.message)
    if max(abs(c1), abs(c2)) < COLLAPSE_C:
        ok = False
        msg = f"collapsed to the straight needle (|c| < {COLLAPSE_C:g}): Eq 4.5 is scale-invariant; {msg}"
    return PathResult(ok, c1, c2, k, cost, int(res.nit), float(resid), msg, p.depth_m)


def solve_thesis_increments(
    *,
    depth_max_m: float = 0.24,
    step_m: float = 0.01,
    ei_nm2: float,
    kelvin: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
    x0: Sequence[float] = (0.1, 0.1, 70.0),
    literal: bool = True,
    max_iter: int = 200,
) -> list[PathResult]:
    """The thesis's method as written: one solve per ``step_m`` of depth, warm-started.

    Each increment starts from the previous increment's result, except after an
    increment that collapsed to c = 0 (``COLLAPSE_C``), which restarts from ``x0``.

    Returns
    -------
    list of PathResult
        One per depth step_m, 2 step_m, ..., depth_max_m.
    """
    _positive("depth_max_m", depth_max_m)
    _positive("step_m", step_m)
    n = int(round(depth_max_m / step_m))
    if n < 1 or abs(n * step_m - depth_max_m) > 1e-9:
        raise InputError("step_m", step_m, f"must divide depth_max_m={depth_max_m} m into whole steps")
    out: list[PathResult] = []
    guess = tuple(float(v) for v in x0)
    for i in range(1, n + 1):
        prob = PathProblem(i * step_m, ei_nm2, kelvin, literal=literal)
        r = solve_path(prob, x0=guess, max_iter=max_iter)
        out.append(r)
        # A collapsed increment leaves no direction to warm-start from.
        collapsed = max(abs(r.c1), abs(r.c2)) < COLLAPSE_C
        guess = tuple(float(v) for v in x0) if collapsed else (r.c1, r.c2, r.k)
    return out


class Eq47Assessment(NamedTuple):
    """Eq 4.7's (c1, c2, k) checked against Eq 4.5 at one depth."""

    depth_m: float
    residual_n_per_m: float
    ei_to_satisfy_nm2: float  # NaN when no positive EI satisfies Eq 4.5
    tip_deflection_m: float
    energy_j: float


def eq_4_7_assessment(
    *, ei_nm2: float, depth_m: float = 0.24, kelvin: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
) -> Eq47Assessment:
    """Residual of Eq 4.5 (printed form) for Eq 4.7, and the EI that would zero it.

    Eq 4.5 is linear in EI, EI * bracket = stiffness, so EI = stiffness / bracket.
    """
    c1, c2, k = THESIS_EQ_4_7
    e1, e2, eta, tau = kelvin
    stiff = eq_4_3_stiffness(e1=e1, e2=e2, eta=eta, tau_s=tau, exponent="eq_4_5")
    br = float(eq_4_5_bracket(c1=c1, c2=c2, k=k, x_m=depth_m))
    ei_star = stiff / br if br > 0.0 else float("nan")
    return Eq47Assessment(
        depth_m,
        ei_nm2 * br - stiff,
        ei_star,
        float(SwimPath(c1, c2, k).y(depth_m)),
        bending_energy(c1=c1, c2=c2, k=k, depth_m=depth_m, ei_nm2=ei_nm2),
    )


def _positive(name: str, v: float) -> None:
    if not (math.isfinite(v) and v > 0.0):
        raise InputError(name, v, "must be finite and > 0")


def k_bounds_from_links(link_lengths_m: ArrayLike) -> tuple[float, float]:
    """Wave-number range from the rotating links: wavelength between L and 3 L.

    L is the rotating links' total length: the needle can hold at most one
    wavelength (k <= 2 pi / L) and a wave much longer than 3 L would leave the
    links nearly straight (k >= 2 pi / (3 L)). The thesis's [20, 120] rad/m
    corresponds to wavelengths 5.2-31 cm.
    """
    lengths = np.asarray(link_lengths_m, dtype=np.float64).reshape(-1)
    if lengths.size == 0 or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0.0):
        raise InputError("link_lengths_m", lengths.tolist(), "need one or more finite lengths > 0 m")
    total = float(lengths.sum())
    return 2.0 * math.pi / (3.0 * total), 2.0 * math.pi / total


def curvature_limit_from_joints(*, link_lengths_m: ArrayLike, joint_max_rad: ArrayLike) -> float:
    """Largest path curvature the links can follow: min over joints of theta_max / L (1/m)."""
    lengths = np.asarray(link_lengths_m, dtype=np.float64).reshape(-1)
    th = np.abs(np.asarray(joint_max_rad, dtype=np.float64).reshape(-1))
    if lengths.shape != th.shape or np.any(lengths <= 0.0):
        raise InputError("joint_max_rad", th.tolist(), f"need one limit per link ({lengths.size})")
    return float(np.min(th / lengths))


def _scan_k(depth_m: float, offset_m: float, k_bounds: tuple[float, float], c_bound: float, n: int) -> list[tuple[float, F64]]:
    """Exact minimum of Eq 4.6 over the box |c| <= c_bound with y(D) = offset, on a k grid.

    For fixed k, y(D) = offset is a line a.c = offset in the (c1, c2) plane and
    the energy a quadratic c^T G c: along c = c_p + t n (n normal to a) it is a
    parabola in t, minimised in closed form and clipped to the box.
    """
    out: list[tuple[float, F64]] = []
    d = depth_m
    for k in np.linspace(k_bounds[0], k_bounds[1], n):
        s = math.sin(k * d)
        if abs(s) < 1e-9:
            continue
        a = np.array([d * s, d * d * s])
        cp = offset_m * a / float(a @ a)
        nv = np.array([d * d, -d])
        lo, hi = -math.inf, math.inf
        for ci, ni in zip(cp, nv):
            t1, t2 = sorted(((-c_bound - ci) / ni, (c_bound - ci) / ni))
            lo, hi = max(lo, t1), min(hi, t2)
        if lo > hi:
            continue
        g, _ = bending_gram(k=float(k), depth_m=d)
        curv = float(nv @ g @ nv)
        t = -float(nv @ g @ cp) / curv if curv > 0.0 else lo
        c = cp + min(max(t, lo), hi) * nv
        out.append((float(c @ g @ c), np.array([c[0], c[1], k])))
    out.sort(key=lambda item: item[0])
    return out


def solve_min_energy_path(
    *,
    depth_m: float,
    lateral_offset_m: float,
    ei_nm2: float,
    k_bounds: tuple[float, float],
    max_curvature_per_m: float | None = None,
    max_tissue_force_n: float | None = None,
    tissue_stiffness_n_per_m: float | None = None,
    c_bound: float = 1.0,
    n_check: int = 49,
) -> PathResult:
    """Least bending energy (true curvature) path of Eq 4.2 reaching y(D) = lateral offset.

    Parameters
    ----------
    depth_m : float
        Target depth D (m).
    lateral_offset_m : float
        Required y(D) (m); y(0) = 0 holds by the form of Eq 4.2.
    ei_nm2 : float
        Flexural rigidity (N m^2).
    k_bounds : tuple of float
        Wave-number range (rad/m), e.g. ``k_bounds_from_links``.
    max_curvature_per_m : float, optional
        |kappa(x)| bound on [0, D] (``curvature_limit_from_joints``).
    max_tissue_force_n, tissue_stiffness_n_per_m : float, optional
        Lateral tissue force bound: stiffness * |y(x)| <= max force on [0, D].
    c_bound : float
        |c1|, |c2| <= c_bound (the thesis's bound is 1).
    n_check : int
        Points on [0, D] where the inequality bounds are enforced.

    Returns
    -------
    PathResult
        ``success`` False with a message naming the binding limit when infeasible.
    """
    _positive("depth_m", depth_m)
    _positive("ei_nm2", ei_nm2)
    if not math.isfinite(lateral_offset_m):
        raise InputError("lateral_offset_m", lateral_offset_m, "must be finite")
    lo, hi = (float(v) for v in k_bounds)
    if not (0.0 < lo < hi and math.isfinite(hi)):
        raise InputError("k_bounds", k_bounds, "need 0 < k_min < k_max (rad/m)")
    y_max = math.inf
    if max_tissue_force_n is not None:
        if tissue_stiffness_n_per_m is None:
            raise InputError("tissue_stiffness_n_per_m", None, "needed with max_tissue_force_n")
        _positive("max_tissue_force_n", max_tissue_force_n)
        _positive("tissue_stiffness_n_per_m", tissue_stiffness_n_per_m)
        y_max = max_tissue_force_n / tissue_stiffness_n_per_m
        if abs(lateral_offset_m) > y_max:
            return PathResult(False, 0.0, 0.0, lo, math.nan, 0, abs(lateral_offset_m) - y_max,
                              f"lateral_offset_m: {lateral_offset_m} m needs a tissue force "
                              f"{abs(lateral_offset_m) * tissue_stiffness_n_per_m:.4g} N, limit "
                              f"{max_tissue_force_n:.4g} N", depth_m)
    if max_curvature_per_m is not None:
        _positive("max_curvature_per_m", max_curvature_per_m)
    if lateral_offset_m == 0.0:
        return PathResult(True, 0.0, 0.0, lo, 0.0, 0, 0.0, "straight path", depth_m)

    xs = np.linspace(0.0, depth_m, n_check)[1:]

    def cost(v: F64) -> float:
        return bending_energy_true_curvature(c1=v[0], c2=v[1], k=v[2], depth_m=depth_m, ei_nm2=ei_nm2)

    def tip(v: F64) -> float:
        return float(SwimPath(v[0], v[1], v[2]).y(depth_m)) - lateral_offset_m

    def tip_jac(v: F64) -> F64:
        c1, c2, k = v
        s, c = math.sin(k * depth_m), math.cos(k * depth_m)
        return np.array([depth_m * s, depth_m**2 * s, (c1 * depth_m + c2 * depth_m**2) * depth_m * c])

    def ineq(v: F64) -> F64:
        path = SwimPath(v[0], v[1], v[2])
        parts = []
        if max_curvature_per_m is not None:
            parts.append(1.0 - (path.curvature(xs) / max_curvature_per_m) ** 2)
        if math.isfinite(y_max):
            parts.append(1.0 - (path.y(xs) / y_max) ** 2)
        return np.concatenate(parts)

    def violation(v: F64) -> float:
        worst = abs(tip(v))
        path = SwimPath(v[0], v[1], v[2])
        if max_curvature_per_m is not None:
            worst = max(worst, float(np.max(np.abs(path.curvature(xs)))) - max_curvature_per_m)
        if math.isfinite(y_max):
            worst = max(worst, float(np.max(np.abs(path.y(xs)))) - y_max)
        return max(worst, 0.0)

    cons: list[dict[str, object]] = [{"type": "eq", "fun": tip, "jac": tip_jac}]
    if max_curvature_per_m is not None or math.isfinite(y_max):
        cons.append({"type": "ineq", "fun": ineq})
    starts = _scan_k(depth_m, lateral_offset_m, (lo, hi), c_bound, 48)
    if not starts:
        return PathResult(False, 0.0, 0.0, lo, math.nan, 0, abs(lateral_offset_m),
                          f"lateral_offset_m: {lateral_offset_m} m not reachable at depth {depth_m} m with "
                          f"|c1|, |c2| <= {c_bound} and k in [{lo:.4g}, {hi:.4g}] rad/m", depth_m)
    best: PathResult | None = None
    scale = 1.0 / max(starts[0][0] * 0.5 * ei_nm2, 1e-300)
    for _, v0 in starts[:3]:
        res = minimize(lambda v: cost(v) * scale, v0, method="SLSQP",
                       bounds=[(-c_bound, c_bound), (-c_bound, c_bound), (lo, hi)],
                       constraints=cons, options={"maxiter": 200, "ftol": 1e-12})
        viol = violation(res.x)
        ok = bool(res.success) and viol < 1e-7
        r = PathResult(ok, float(res.x[0]), float(res.x[1]), float(res.x[2]), cost(res.x), int(res.nit),
                       viol, str(res.message) if ok else f"{res.message}; constraint violation {viol:.3g}", depth_m)
        if best is None or (r.success, -r.cost_j) > (best.success, -best.cost_j):
            best = r
    assert best is not None
    return best
