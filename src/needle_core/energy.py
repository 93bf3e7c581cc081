"""Bending energy of the swim-wave path (Eq 4.6) and the tissue constraint (Eq 4.3-4.5).

Closed form of Eq 4.6
---------------------
On the path y = (c1 x + c2 x^2) sin(kx) the second derivative is linear in the
amplitude coefficients, y'' = c1 phi1(x) + c2 phi2(x), with

    phi1 = -k^2 x sin(kx) + 2k cos(kx),
    phi2 = (2 - k^2 x^2) sin(kx) + 4k x cos(kx),

so U = EI/2 int_0^D y''^2 dx = EI/2 c^T G(k, D) c with the Gram matrix
G_ij = int_0^D phi_i phi_j dx. Each product of two terms p(x) sin + q(x) cos is

    (p1 p2 + q1 q2)/2 + (q1 q2 - p1 p2)/2 cos(2kx) + (p1 q2 + q1 p2)/2 sin(2kx),

and every piece integrates exactly with the repeated-parts recurrence

    int p(x) e^{i w x} dx = e^{i w x} sum_j (-1)^j p^(j)(x) / (i w)^(j+1),

the series ending after deg p + 1 terms (deg p <= 4 here). The k-derivative of
G is exact in the same way (d/dk of p sin(kx) + q cos(kx) is again of that
form), which gives the optimiser an exact gradient.

Tissue model
------------
Eq 4.3 prints the cutting force as V = y (E1 + E2 + E2^2/eta exp(-E2 tau/eta)).
The model of Fig 4.2 (a spring E1 in parallel with a Maxwell arm E2 + eta) is a
standard linear solid, not a Kelvin-Voigt element; its stiffness after a step
displacement is E1 + E2 exp(-E2 t / eta) (``sls_relaxation_stiffness``). The
printed E2^2/eta term has units of stiffness per second and equals
-d/dt of the relaxing term E2 exp(-E2 t/eta). Eq 4.5 (V = EI y''' substituted)
then prints the exponent as -E2^2 tau/eta. Both readings are kept.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import quad

from .errors import InputError
from .wave import SwimPath

__all__ = [
    "EnergyGradient",
    "bending_gram",
    "bending_energy",
    "bending_energy_and_gradient",
    "bending_energy_quadrature",
    "bending_energy_true_curvature",
    "sls_relaxation_stiffness",
    "eq_4_3_stiffness",
    "kelvin_force_eq_4_3",
    "eq_4_5_bracket",
    "eq_4_5_residual",
]

F64 = NDArray[np.float64]
_GL_X, _GL_W = np.polynomial.legendre.leggauss(32)
_LX, _LW = np.polynomial.legendre.leggauss(16)


def _check(depth_m: float, k: float) -> None:
    if not (math.isfinite(depth_m) and depth_m > 0.0):
        raise InputError("depth_m", depth_m, "must be a finite depth > 0 m")
    if not math.isfinite(k):
        raise InputError("k", k, "must be finite")


def _trig_moments(omega: float, depth_m: float, n_max: int) -> tuple[F64, F64, F64]:
    """int_0^D x^n dx, int_0^D x^n cos(wx) dx, int_0^D x^n sin(wx) dx for n = 0..n_max.

    J_n = int_0^D x^n e^{iwx} dx obeys J_n = D^n e^{iwD}/(iw) - n/(iw) J_{n-1}
    (one integration by parts), stable while w D > n. Below w D = 8 the
    recurrence loses digits; there a 32-point Gauss-Legendre rule, exact to
    rounding for so smooth an integrand, gives the moments instead.
    """
    n = np.arange(n_max + 1)
    plain = depth_m ** (n + 1) / (n + 1)
    if abs(omega) * depth_m < 8.0:
        x = 0.5 * depth_m * (_GL_X + 1.0)
        w = 0.5 * depth_m * _GL_W
        xp = x[None, :] ** n[:, None]
        return plain, xp @ (w * np.cos(omega * x)), xp @ (w * np.sin(omega * x))
    iw = 1j * omega
    e = complex(np.exp(iw * depth_m))
    j = np.empty(n_max + 1, dtype=np.complex128)
    j[0] = (e - 1.0) / iw
    for m in range(1, n_max + 1):
        j[m] = (depth_m**m * e - m * j[m - 1]) / iw
    return plain, j.real.copy(), j.imag.copy()


def _basis(k: float) -> tuple[F64, F64]:
    """Sin and cos polynomial coefficients (4, 4) of phi1, phi2, dphi1/dk, dphi2/dk.

    Row r is function r, column m the coefficient of x^m; function r is
    sum_m (S[r, m] sin(kx) + C[r, m] cos(kx)) x^m. The k-derivative of
    ps sin(kx) + pc cos(kx) is (dps/dk - x pc) sin + (dpc/dk + x ps) cos.
    """
    kk = k * k
    s = np.array(
        [
            [0.0, -kk, 0.0, 0.0],
            [2.0, 0.0, -kk, 0.0],
            [0.0, -2.0 * k - 2.0 * k, 0.0, 0.0],
            [0.0, 0.0, -2.0 * k - 4.0 * k, 0.0],
        ]
    )
    c = np.array(
        [
            [2.0 * k, 0.0, 0.0, 0.0],
            [0.0, 4.0 * k, 0.0, 0.0],
            [2.0, 0.0, -kk, 0.0],
            [0.0, 4.0 + 2.0, 0.0, -kk],
        ]
    )
    return s, c


def bending_gram(*, k: float, depth_m: float) -> tuple[F64, F64]:
    """Gram matrix G (2, 2) of y'' over [0, D] and its exact k-derivative (2, 2).

    U = EI/2 [c1 c2] G [c1 c2]^T (Eq 4.6). With sin^2 = (1 - cos 2kx)/2,
    cos^2 = (1 + cos 2kx)/2 and sin cos = sin(2kx)/2 every entry is a
    combination of the moments of ``_trig_moments`` at w = 2k.
    """
    _check(depth_m, k)
    s, c = _basis(k)
    plain, mc, ms = _trig_moments(2.0 * k, depth_m, 6)
    idx = np.add.outer(np.arange(4), np.arange(4))
    h0, hc, hs = plain[idx], mc[idx], ms[idx]
    full = 0.5 * (s @ (h0 - hc) @ s.T + c @ (h0 + hc) @ c.T + s @ hs @ c.T + c @ hs @ s.T)
    g = full[:2, :2]
    gk = full[2:, :2] + full[:2, 2:]
    return g.copy(), gk.copy()


def bending_energy(*, c1: float, c2: float, k: float, depth_m: float, ei_nm2: float) -> float:
    """Eq 4.6 in closed form: U = EI/2 int_0^D y''(x)^2 dx (J).

    Parameters
    ----------
    c1, c2, k : float
        Path parameters of Eq 4.2 (c2 in 1/m, k in rad/m).
    depth_m : float
        Upper limit D of the integral (m), > 0.
    ei_nm2 : float
        Flexural rigidity EI (N m^2).
    """
    g, _ = bending_gram(k=k, depth_m=depth_m)
    c = np.array([c1, c2])
    return float(0.5 * ei_nm2 * c @ g @ c)


class EnergyGradient(NamedTuple):
    energy_j: float
    gradient: F64  # (3,): dU/dc1, dU/dc2, dU/dk


def bending_energy_and_gradient(*, c1: float, c2: float, k: float, depth_m: float, ei_nm2: float) -> EnergyGradient:
    """Eq 4.6 and its exact gradient with respect to (c1, c2, k)."""
    g, gk = bending_gram(k=k, depth_m=depth_m)
    c = np.array([c1, c2])
    grad = np.empty(3)
    grad[:2] = ei_nm2 * (g @ c)
    grad[2] = 0.5 * ei_nm2 * (c @ gk @ c)
    return EnergyGradient(float(0.5 * ei_nm2 * c @ g @ c), grad)


def bending_energy_quadrature(*, c1: float, c2: float, k: float, depth_m: float, ei_nm2: float) -> float:
    """Eq 4.6 by adaptive quadrature (scipy.integrate.quad): the reference for the closed form."""
    _check(depth_m, k)
    path = SwimPath(c1, c2, k)
    val, _ = quad(lambda x: float(path.d2y(x)) ** 2, 0.0, depth_m, epsabs=0.0, epsrel=1e-13, limit=500)
    return float(0.5 * ei_nm2 * val)


def _panels(k: float, depth_m: float) -> tuple[F64, F64]:
    """Composite Gauss-Legendre nodes and weights on [0, D], a panel per ~half wave."""
    n_panels = max(4, int(math.ceil(abs(k) * depth_m / 1.5)) + 2)
    edges = np.linspace(0.0, depth_m, n_panels + 1)
    half = 0.5 * np.diff(edges)
    mid = 0.5 * (edges[:-1] + edges[1:])
    x = (mid[:, None] + half[:, None] * _LX[None, :]).ravel()
    w = (half[:, None] * _LW[None, :]).ravel()
    return x, w


def bending_energy_true_curvature(
    *, c1: float, c2: float, k: float, depth_m: float, ei_nm2: float, per_arc_length: bool = True
) -> float:
    """Bending energy with the true curvature kappa = y'' / (1 + y'^2)^(3/2) (J).

    With ``per_arc_length`` (the elastica's energy) U = EI/2 int kappa^2 ds,
    ds = sqrt(1 + y'^2) dx; otherwise EI/2 int kappa^2 dx. Composite 16-point
    Gauss-Legendre with a panel per 1.5 rad of kx (converged to ~1e-12 relative
    for the paths of Ch 4). For small slopes both tend to Eq 4.6.
    """
    _check(depth_m, k)
    x, w = _panels(k, depth_m)
    path = SwimPath(c1, c2, k)
    yp = path.dy(x)
    kap = path.d2y(x) / (1.0 + yp * yp) ** 1.5
    dens = kap * kap * (np.sqrt(1.0 + yp * yp) if per_arc_length else 1.0)
    return float(0.5 * ei_nm2 * np.dot(w, dens))


# --------------------------------------------------------------------------- tissue


def _check_tissue(e1: float, e2: float, eta: float, tau_s: ArrayLike) -> None:
    for name, v in (("e1", e1), ("e2", e2), ("eta", eta)):
        if not (math.isfinite(v) and v >= 0.0):
            raise InputError(name, v, "must be finite and >= 0")
    if eta == 0.0:
        raise InputError("eta", eta, "must be > 0 N s/m")
    if not np.all(np.asarray(tau_s) >= 0.0):
        raise InputError("tau_s", np.asarray(tau_s).tolist(), "must be >= 0 s")


def sls_relaxation_stiffness(*, e1: float, e2: float, eta: float, t_s: ArrayLike) -> F64:
    """Standard-linear-solid stiffness E1 + E2 exp(-E2 t / eta) after a step displacement (N/m).

    Parameters
    ----------
    e1 : float
        Equilibrium spring (N/m), in parallel with the Maxwell arm.
    e2 : float
        Maxwell-arm spring (N/m).
    eta : float
        Maxwell-arm dashpot (N s/m); relaxation time eta / E2.
    t_s : array_like
        Time since the step (s), >= 0.
    """
    _check_tissue(e1, e2, eta, t_s)
    return e1 + e2 * np.exp(-e2 * np.asarray(t_s, dtype=np.float64) / eta)


def eq_4_3_stiffness(*, e1: float, e2: float, eta: float, tau_s: float, exponent: str = "eq_4_3") -> float:
    """Eq 4.3's printed stiffness E1 + E2 + E2^2/eta exp(-a tau) (dimensionally inconsistent).

    ``exponent="eq_4_3"`` uses a = E2/eta as Eq 4.3 prints; ``"eq_4_5"`` uses
    a = E2^2/eta as Eq 4.5 prints. With every property 1 (Ch 4.2) they agree.
    """
    _check_tissue(e1, e2, eta, tau_s)
    if exponent not in ("eq_4_3", "eq_4_5"):
        raise InputError("exponent", exponent, "one of 'eq_4_3', 'eq_4_5'")
    a = e2 / eta if exponent == "eq_4_3" else e2 * e2 / eta
    return float(e1 + e2 + e2 * e2 / eta * math.exp(-a * tau_s))


def kelvin_force_eq_4_3(*, y_m: ArrayLike, e1: float, e2: float, eta: float, tau_s: float) -> F64:
    """Eq 4.3 as printed: V = y (E1 + E2 + E2^2/eta exp(-E2 tau/eta)) (N)."""
    return np.asarray(y_m, dtype=np.float64) * eq_4_3_stiffness(e1=e1, e2=e2, eta=eta, tau_s=tau_s)


def eq_4_5_bracket(*, c1: float, c2: float, k: float, x_m: ArrayLike) -> F64:
    """Eq 4.5's bracket (6 c2 k/A - k^3) cot(kx) - 3 k^2 A'/A (1/m^3).

    It equals y'''(x) / y(x) on the path of Eq 4.2 exactly (test_energy checks
    it), so Eq 4.5 is EI y'''/y - stiffness = 0: Eq 4.4 = Eq 4.3 divided by y.
    """
    x = np.asarray(x_m, dtype=np.float64)
    amp = c1 * x + c2 * x * x
    damp = c1 + 2.0 * c2 * x
    with np.errstate(divide="ignore", invalid="ignore"):
        return (6.0 * c2 * k / amp - k**3) / np.tan(k * x) - 3.0 * k * k * damp / amp


def eq_4_5_residual(
    *,
    c1: float,
    c2: float,
    k: float,
    x_m: ArrayLike,
    ei_nm2: float,
    e1: float,
    e2: float,
    eta: float,
    tau_s: float,
    literal: bool,
) -> F64:
    """Residual of the tip-force constraint Eq 4.5.

    ``literal=True``: the printed form, EI * bracket - (E1 + E2 + E2^2/eta
    exp(-E2^2 tau/eta)), in N/m; undefined where y = 0 (at x = 0 and where
    sin(kx) or c1 + c2 x vanish).
    ``literal=False``: derived from Eq 4.3 and Eq 4.4 without dividing by y,
    EI y'''(x) - y(x) (E1 + E2 + E2^2/eta exp(-E2 tau/eta)), in N; defined everywhere.
    """
    if literal:
        stiff = eq_4_3_stiffness(e1=e1, e2=e2, eta=eta, tau_s=tau_s, exponent="eq_4_5")
        return ei_nm2 * eq_4_5_bracket(c1=c1, c2=c2, k=k, x_m=x_m) - stiff
    stiff = eq_4_3_stiffness(e1=e1, e2=e2, eta=eta, tau_s=tau_s, exponent="eq_4_3")
    path = SwimPath(c1, c2, k)
    return ei_nm2 * path.d3y(x_m) - path.y(x_m) * stiff
