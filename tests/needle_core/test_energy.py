"""Eq 4.6's closed form against quadrature; the SLS tissue model against its ODE; Eq 4.5's algebra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from needle_core.energy import (
    bending_energy,
    bending_energy_and_gradient,
    bending_energy_quadrature,
    bending_energy_true_curvature,
    eq_4_3_stiffness,
    eq_4_5_bracket,
    eq_4_5_residual,
    kelvin_force_eq_4_3,
    sls_relaxation_stiffness,
)
from needle_core.errors import InputError
from needle_core.wave import SwimPath

EI = 137.8125  # prototype: 70 GPa x 0.007 x 0.015^3 / 12
CASES = [
    (0.01, -0.04, 71.0, 0.24),  # Eq 4.7
    (1.0, 1.0, 2 * math.pi / 0.15, 0.15),
    (0.3, -0.2, 20.0, 0.30),
    (0.5, 0.5, 0.5, 0.2),  # small k: the Gauss-Legendre branch
    (0.2, 0.1, 16.6, 0.24),  # 2kD just under 8
    (0.2, 0.1, 16.7, 0.24),  # just over 8
    (-0.7, 0.9, 120.0, 0.01),
    (0.05, -0.3, 120.0, 0.30),
]


@pytest.mark.parametrize("c1,c2,k,depth", CASES)
def test_closed_form_matches_quadrature(c1: float, c2: float, k: float, depth: float) -> None:
    closed = bending_energy(c1=c1, c2=c2, k=k, depth_m=depth, ei_nm2=EI)
    ref, _ = quad(lambda x: float(SwimPath(c1, c2, k).d2y(x)) ** 2, 0.0, depth, epsabs=0, epsrel=1e-13, limit=500)
    assert closed == pytest.approx(0.5 * EI * ref, rel=1e-9)
    assert bending_energy_quadrature(c1=c1, c2=c2, k=k, depth_m=depth, ei_nm2=EI) == pytest.approx(closed, rel=1e-9)


@pytest.mark.parametrize("c1,c2,k,depth", CASES)
def test_gradient_matches_central_differences(c1: float, c2: float, k: float, depth: float) -> None:
    g = bending_energy_and_gradient(c1=c1, c2=c2, k=k, depth_m=depth, ei_nm2=EI).gradient
    base = np.array([c1, c2, k])
    for i in range(3):
        h = 1e-6 * max(1.0, abs(base[i]))
        up, dn = base.copy(), base.copy()
        up[i] += h
        dn[i] -= h
        fd = (bending_energy(c1=up[0], c2=up[1], k=up[2], depth_m=depth, ei_nm2=EI)
              - bending_energy(c1=dn[0], c2=dn[1], k=dn[2], depth_m=depth, ei_nm2=EI)) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-6, abs=1e-9 * max(1.0, abs(fd)))


def test_energy_is_quadratic_in_the_amplitudes() -> None:
    u1 = bending_energy(c1=0.01, c2=-0.04, k=71.0, depth_m=0.24, ei_nm2=EI)
    u3 = bending_energy(c1=0.03, c2=-0.12, k=71.0, depth_m=0.24, ei_nm2=EI)
    assert u3 == pytest.approx(9.0 * u1, rel=1e-13)


def test_true_curvature_energy_against_quadrature_and_small_slope_limit() -> None:
    c1, c2, k, d = 0.5, -1.0, 40.0, 0.2
    p = SwimPath(c1, c2, k)
    ref, _ = quad(lambda x: float(p.curvature(x)) ** 2 * math.sqrt(1 + float(p.dy(x)) ** 2), 0, d,
                  epsabs=0, epsrel=1e-12, limit=500)
    got = bending_energy_true_curvature(c1=c1, c2=c2, k=k, depth_m=d, ei_nm2=EI)
    assert got == pytest.approx(0.5 * EI * ref, rel=1e-9)
    ref_dx, _ = quad(lambda x: float(p.curvature(x)) ** 2, 0, d, epsabs=0, epsrel=1e-12, limit=500)
    assert bending_energy_true_curvature(c1=c1, c2=c2, k=k, depth_m=d, ei_nm2=EI, per_arc_length=False) == \
        pytest.approx(0.5 * EI * ref_dx, rel=1e-9)
    small = bending_energy_true_curvature(c1=1e-5, c2=-4e-5, k=71.0, depth_m=0.24, ei_nm2=EI)
    assert small == pytest.approx(bending_energy(c1=1e-5, c2=-4e-5, k=71.0, depth_m=0.24, ei_nm2=EI), rel=1e-6)


def test_sls_relaxation_matches_its_ode() -> None:
    # Spring E1 in parallel with a Maxwell arm (E2 + eta), held at a unit step
    # displacement: the arm's force f obeys df/dt = -(E2/eta) f, f(0) = E2.
    e1, e2, eta = 2.0, 3.0, 1.5
    t = np.linspace(0.0, 3.0, 13)
    sol = solve_ivp(lambda _t, f: -(e2 / eta) * f, (0.0, 3.0), [e2], t_eval=t, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(sls_relaxation_stiffness(e1=e1, e2=e2, eta=eta, t_s=t), e1 + sol.y[0], rtol=1e-9)
    assert float(sls_relaxation_stiffness(e1=e1, e2=e2, eta=eta, t_s=0.0)) == pytest.approx(e1 + e2)
    assert float(sls_relaxation_stiffness(e1=e1, e2=e2, eta=eta, t_s=1e3)) == pytest.approx(e1)


def test_printed_eq_4_3_differs_from_the_sls() -> None:
    # At tau = 0 the printed stiffness is E1 + E2 + E2^2/eta, not the SLS's E1 + E2;
    # its extra term is -d/dt of the relaxing term E2 exp(-E2 t/eta).
    e1, e2, eta = 2.0, 3.0, 1.5
    assert eq_4_3_stiffness(e1=e1, e2=e2, eta=eta, tau_s=0.0) == pytest.approx(e1 + e2 + e2**2 / eta)
    tau, h = 0.7, 1e-6
    relax = lambda t: e2 * math.exp(-e2 * t / eta)  # noqa: E731
    extra = eq_4_3_stiffness(e1=e1, e2=e2, eta=eta, tau_s=tau) - e1 - e2
    assert extra == pytest.approx(-(relax(tau + h) - relax(tau - h)) / (2 * h), rel=1e-8)
    np.testing.assert_allclose(kelvin_force_eq_4_3(y_m=[0.0, 2e-3], e1=1, e2=1, eta=1, tau_s=1),
                               [0.0, 2e-3 * (2 + math.exp(-1))])


def test_eq_4_5_exponent_slip_matters_only_off_unity() -> None:
    unity = dict(e1=1.0, e2=1.0, eta=1.0, tau_s=1.0)
    assert eq_4_3_stiffness(**unity, exponent="eq_4_3") == eq_4_3_stiffness(**unity, exponent="eq_4_5")
    other = dict(e1=1.0, e2=2.0, eta=1.0, tau_s=1.0)
    assert eq_4_3_stiffness(**other, exponent="eq_4_3") == pytest.approx(1 + 2 + 4 * math.exp(-2))
    assert eq_4_3_stiffness(**other, exponent="eq_4_5") == pytest.approx(1 + 2 + 4 * math.exp(-4))


def test_eq_4_5_bracket_is_third_derivative_over_y() -> None:
    c1, c2, k = 0.01, -0.04, 71.0
    p = SwimPath(c1, c2, k)
    x = np.array([0.03, 0.11, 0.24, 0.29])
    h = 1e-4
    # Fourth-order central difference of y'' for y''' (independent of d3y).
    fd3 = (-p.d2y(x + 2 * h) + 8 * p.d2y(x + h) - 8 * p.d2y(x - h) + p.d2y(x - 2 * h)) / (12 * h)
    np.testing.assert_allclose(eq_4_5_bracket(c1=c1, c2=c2, k=k, x_m=x), fd3 / p.y(x), rtol=1e-6)


def test_eq_4_5_residual_forms() -> None:
    kw = dict(ei_nm2=EI, e1=1.0, e2=1.0, eta=1.0, tau_s=1.0)
    c1, c2, k, x = 0.01, -0.04, 71.0, 0.24
    lit = float(eq_4_5_residual(c1=c1, c2=c2, k=k, x_m=x, literal=True, **kw))
    der = float(eq_4_5_residual(c1=c1, c2=c2, k=k, x_m=x, literal=False, **kw))
    p = SwimPath(c1, c2, k)
    # With unity properties the two forms differ only by the factor y(x).
    assert der == pytest.approx(lit * float(p.y(x)), rel=1e-10)
    # Scale invariance of the printed form, and c = 0 satisfies the derived one.
    assert float(eq_4_5_residual(c1=3 * c1, c2=3 * c2, k=k, x_m=x, literal=True, **kw)) == pytest.approx(lit, rel=1e-12)
    assert float(eq_4_5_residual(c1=0.0, c2=0.0, k=k, x_m=x, literal=False, **kw)) == 0.0


def test_bad_energy_inputs_raise() -> None:
    with pytest.raises(InputError, match="depth_m"):
        bending_energy(c1=1, c2=1, k=40, depth_m=0.0, ei_nm2=1.0)
    with pytest.raises(InputError, match="eta"):
        sls_relaxation_stiffness(e1=1, e2=1, eta=0.0, t_s=1.0)
    with pytest.raises(InputError, match="tau_s"):
        sls_relaxation_stiffness(e1=1, e2=1, eta=1.0, t_s=-1.0)
