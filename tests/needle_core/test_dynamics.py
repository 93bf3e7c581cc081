"""Lagrangian dynamics against closed forms, finite differences, energy conservation and round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from needle_core.dynamics import (
    DynamicsParams,
    christoffel_symbols,
    coriolis_matrix,
    forward_dynamics,
    gravity_vector,
    inertia_matrix,
    inverse_dynamics,
    kinetic_energy,
    potential_energy,
    thesis_inertia_matrix_literal,
    tip_jacobian,
)
from needle_core.errors import InputError
from needle_core.kinematics import forward_kinematics, jacobian, tip_position
from needle_core.profiles import load_profile

G0 = 9.81


def _params(name: str, *, gravity: float = 0.0, rotational: bool = True) -> DynamicsParams:
    base = DynamicsParams.from_profile(load_profile(name), rotational_inertia=rotational)
    return DynamicsParams.build(
        lengths_m=base.lengths_m, masses_kg=base.masses_kg, inertias_kgm2=base.inertias_kgm2, gravity_mps2=gravity
    )


def _uneven() -> DynamicsParams:
    """Five links of unequal lengths and masses: nothing cancels by symmetry."""
    return DynamicsParams.build(
        lengths_m=[0.04, 0.05, 0.03, 0.07, 0.02, 0.06],
        masses_kg=[0.2, 0.015, 0.01, 0.03, 0.005, 0.02],
        gravity_mps2=G0,
    )


ALL = [("thesis4", lambda: _params("thesis4", gravity=G0)), ("prototype", lambda: _params("prototype", gravity=G0)), ("uneven", _uneven)]


def _kinetic_from_fk(par: DynamicsParams, q: NDArray[np.float64], qd: NDArray[np.float64]) -> float:
    """KE summed body by body from FK centre velocities (central differences) and link rates."""
    h = 1e-6
    fp = forward_kinematics(par.lengths_m, q + h * qd)
    fm = forward_kinematics(par.lengths_m, q - h * qd)
    v = (fp.centres_m - fm.centres_m) / (2 * h)
    omega = np.cumsum(qd[1:])
    return 0.5 * float(np.sum(par.masses_kg * np.sum(v**2, axis=1))) + 0.5 * float(np.sum(par.inertias_kgm2 * omega**2))


@pytest.mark.parametrize(("name", "make"), ALL)
def test_inertia_matrix_is_symmetric_positive_definite_and_gives_the_body_kinetic_energy(name: str, make) -> None:
    par = make()
    rng = np.random.default_rng(1)
    for _ in range(30):
        q = rng.uniform(-math.pi, math.pi, size=par.n_joints)
        qd = rng.normal(size=par.n_joints)
        d = inertia_matrix(par, q)
        np.testing.assert_allclose(d, d.T, atol=1e-18)
        assert np.min(np.linalg.eigvalsh(d)) > 0.0
        assert kinetic_energy(par, q, qd) == pytest.approx(_kinetic_from_fk(par, q, qd), rel=1e-8)


def test_carrier_row_holds_the_total_mass_and_the_coupling() -> None:
    par = _params("thesis4")
    q = np.array([0.02, 0.3, -0.2, 0.4])
    d = inertia_matrix(par, q)
    assert d[0, 0] == pytest.approx(4 * 0.014175, rel=1e-12)
    # D[0, j] = sum_i m_i dx_ci/dq_j: the x-rows of the centre Jacobians, by finite differences.
    h = 1e-7
    for j in range(1, 4):
        e = np.zeros(4)
        e[j] = h
        dx = (forward_kinematics(par.lengths_m, q + e).centres_m[:, 0] - forward_kinematics(par.lengths_m, q - e).centres_m[:, 0]) / (2 * h)
        assert d[0, j] == pytest.approx(float(par.masses_kg @ dx), rel=1e-7)
    assert np.all(np.abs(d[0, 1:]) > 1e-5)


@pytest.mark.parametrize(("name", "make"), ALL)
def test_ddot_minus_2c_is_skew_symmetric(name: str, make) -> None:
    par = make()
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, size=par.n_joints)
        qd = rng.normal(size=par.n_joints)
        d_dot = (inertia_matrix(par, q + h * qd) - inertia_matrix(par, q - h * qd)) / (2 * h)
        n = d_dot - 2.0 * coriolis_matrix(par, q, qd)
        scale = float(np.max(np.abs(d_dot)))
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-8 * scale)


@pytest.mark.parametrize(("name", "make"), ALL)
def test_christoffel_symbols_match_finite_difference_derivatives_of_d(name: str, make) -> None:
    par = make()
    rng = np.random.default_rng(3)
    n1 = par.n_joints
    h = 1e-6
    q = rng.uniform(-math.pi, math.pi, size=n1)
    qd = rng.normal(size=n1)
    dd = np.empty((n1, n1, n1))
    for i in range(n1):
        e = np.zeros(n1)
        e[i] = h
        dd[i] = (inertia_matrix(par, q + e) - inertia_matrix(par, q - e)) / (2 * h)
    # Eq 3.28, c_ijk = 1/2 (d_kj,i + d_ki,j - d_ij,k)
    c_fd = 0.5 * (np.einsum("ikj->ijk", dd) + np.einsum("jki->ijk", dd) - np.einsum("kij->ijk", dd))
    c = christoffel_symbols(par, q)
    np.testing.assert_allclose(c, c_fd, atol=1e-8 * float(np.max(np.abs(c))))
    np.testing.assert_allclose(coriolis_matrix(par, q, qd), np.einsum("ijk,i->kj", c, qd), atol=1e-15)


def _free_motion_energy_drift(par: DynamicsParams, q0: NDArray[np.float64], qd0: NDArray[np.float64]) -> tuple[float, float]:
    n1 = par.n_joints
    zero = np.zeros(n1)

    def rhs(_t: float, s: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate((s[n1:], forward_dynamics(par, s[:n1], s[n1:], zero)))

    sol = solve_ivp(rhs, (0.0, 5.0), np.concatenate((q0, qd0)), method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success
    energy = np.array([kinetic_energy(par, s[:n1], s[n1:]) + potential_energy(par, s[:n1]) for s in sol.y.T])
    momentum = np.array([(inertia_matrix(par, s[:n1]) @ s[n1:])[0] for s in sol.y.T])
    drift = float(np.max(np.abs(energy - energy[0])) / abs(energy[0]))
    p_drift = float(np.max(np.abs(momentum - momentum[0])))
    return drift, p_drift


def test_energy_is_conserved_without_gravity() -> None:
    par = _params("thesis4")
    drift, p_drift = _free_motion_energy_drift(par, np.array([0.01, 0.2, -0.1, 0.3]), np.array([0.01, 1.0, -2.0, 1.5]))
    assert drift < 1e-6
    # No force along x: the x momentum (D qd)[0] is conserved too.
    assert p_drift < 1e-12


def test_energy_is_conserved_with_gravity() -> None:
    par = _params("thesis4", gravity=G0)
    # Swinging about the hanging pose (theta2 = -pi/2): large swings of these light links whip the
    # last link to ~200 rad/s and only make the test slow, not stricter.
    q0 = np.array([0.0, -math.pi / 2 + 0.4, 0.3, -0.2])
    drift, _ = _free_motion_energy_drift(par, q0, np.array([0.0, 0.5, -0.5, 1.0]))
    assert drift < 1e-6
    assert potential_energy(par, q0) < 0.0  # gravity is really acting


def test_energy_is_conserved_for_the_uneven_five_link_chain() -> None:
    par = _uneven()
    par = DynamicsParams.build(lengths_m=par.lengths_m, masses_kg=par.masses_kg)
    drift, _ = _free_motion_energy_drift(par, np.array([0.0, 0.5, 0.2, -0.3, 0.4, 0.1]), np.array([0.02, 0.3, -0.2, 0.5, 0.0, -0.4]))
    assert drift < 1e-6


@pytest.mark.parametrize(("name", "make"), ALL)
def test_inverse_and_forward_dynamics_round_trip(name: str, make) -> None:
    par = make()
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, size=par.n_joints)
        qd = rng.normal(size=par.n_joints)
        qdd = rng.normal(size=par.n_joints)
        force = rng.normal(size=2)
        tau = inverse_dynamics(par, q, qd, qdd, tip_force_xy_n=force)
        np.testing.assert_allclose(forward_dynamics(par, q, qd, tau, tip_force_xy_n=force), qdd, rtol=1e-9, atol=1e-9)


def test_single_link_pendulum_on_a_cart_closed_form() -> None:
    m0, m, l0, length, g = 0.3, 0.05, 0.04, 0.08, G0
    inertia = m * length**2 / 12
    par = DynamicsParams.build(lengths_m=[l0, length], masses_kg=[m0, m], gravity_mps2=g)
    assert par.inertias_kgm2[0] == pytest.approx(inertia)
    rng = np.random.default_rng(5)
    r = length / 2
    for _ in range(20):
        x, th = rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)
        xd, thd, xdd, thdd = rng.normal(size=4)
        s, c = math.sin(th), math.cos(th)
        # Cart-pendulum with the pivot at the cart's front: centre at (x + l0 + r cos th, r sin th).
        f_x = (m0 + m) * xdd - m * r * s * thdd - m * r * c * thd**2
        tau_th = (m * r**2 + inertia) * thdd - m * r * s * xdd + m * g * r * c
        tau = inverse_dynamics(par, [x, th], [xd, thd], [xdd, thdd])
        np.testing.assert_allclose(tau, [f_x, tau_th], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(
            inertia_matrix(par, [x, th]), [[m0 + m, -m * r * s], [-m * r * s, m * r**2 + inertia]], rtol=1e-12, atol=1e-18
        )
        assert potential_energy(par, [x, th]) == pytest.approx(m * g * r * s, rel=1e-12, abs=1e-18)


def test_gravity_vector_is_the_gradient_of_the_potential() -> None:
    par = _params("thesis4", gravity=G0)
    q = np.array([0.01, 0.4, -0.3, 0.2])
    h = 1e-6
    fd = np.array([(potential_energy(par, q + h * e) - potential_energy(par, q - h * e)) / (2 * h) for e in np.eye(4)])
    np.testing.assert_allclose(gravity_vector(par, q), fd, atol=1e-10)
    assert gravity_vector(par, q)[0] == 0.0
    np.testing.assert_allclose(gravity_vector(_params("thesis4"), q), 0.0)


def test_static_tip_force_matches_virtual_work() -> None:
    par = _params("thesis4")
    q = np.array([0.02, 0.3, -0.2, 0.1])
    force = np.array([-0.94, 0.3])  # tissue resisting the insertion (Ch 5.3 cutting force) plus a side load
    zero = np.zeros(4)
    tau = inverse_dynamics(par, q, zero, zero, tip_force_xy_n=force)
    np.testing.assert_allclose(tau, -jacobian(par.lengths_m, q).T @ force, atol=1e-15)
    np.testing.assert_allclose(tip_jacobian(par, q), jacobian(par.lengths_m, q), atol=1e-16)
    assert tau[0] == pytest.approx(0.94)  # the stage pushes back on the tissue with 0.94 N
    # Virtual work: for a small displacement the actuators' work equals the work against F.
    rng = np.random.default_rng(6)
    for _ in range(10):
        dq = 1e-6 * rng.normal(size=4)
        dp = (tip_position(par.lengths_m, q + dq) - tip_position(par.lengths_m, q - dq)) / 2
        assert float(tau @ dq) == pytest.approx(-float(force @ dp), rel=1e-8)


def test_params_from_profile_use_the_profile_masses_and_inertias() -> None:
    p = load_profile("prototype")
    par = DynamicsParams.from_profile(p)
    np.testing.assert_allclose(par.masses_kg, p.link_masses_kg)
    np.testing.assert_allclose(par.inertias_kgm2, p.link_inertias_kgm2)
    np.testing.assert_allclose(DynamicsParams.from_profile(p, rotational_inertia=False).inertias_kgm2, 0.0)
    # A profile is accepted wherever params are.
    np.testing.assert_allclose(inertia_matrix(p, [0.0, 0.1, 0.2]), inertia_matrix(par, [0.0, 0.1, 0.2]))


def test_bad_inputs_are_input_errors() -> None:
    par = _params("thesis4")
    with pytest.raises(InputError, match=r"q: got \[0.0, 0.0\], expected 4 finite values"):
        inertia_matrix(par, [0.0, 0.0])
    with pytest.raises(InputError, match="qd"):
        coriolis_matrix(par, np.zeros(4), [0.0, math.nan, 0.0, 0.0])
    with pytest.raises(InputError, match="masses_kg"):
        DynamicsParams.build(lengths_m=[0.05, 0.05], masses_kg=[0.1])
    with pytest.raises(InputError, match="lengths_m"):
        DynamicsParams.build(lengths_m=[0.05, -0.05], masses_kg=[0.1, 0.1])
    with pytest.raises(InputError, match="tip_force_xy_n"):
        inverse_dynamics(par, np.zeros(4), np.zeros(4), np.zeros(4), tip_force_xy_n=[1.0])


# --------------------------------------------------------------------------- Eq 3.27 as printed


def _correct_eq327(m: NDArray[np.float64], length: float, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The revolute block of D for three equal links, point masses, derived by hand (thesis naming b = q[2], c = q[3])."""
    _, m1, m2, m3 = m
    b, c = q[2], q[3]
    l2 = length**2
    cb, cc, cbc = math.cos(b), math.cos(c), math.cos(b + c)
    d11 = m1 * l2 / 4 + m2 * l2 * (5 / 4 + cb) + m3 * l2 * (9 / 4 + 2 * cb + cc + cbc)
    d12 = m2 * l2 * (1 / 4 + cb / 2) + m3 * l2 * (5 / 4 + cb + cc + cbc / 2)
    d13 = m3 * l2 * (1 / 4 + cc / 2 + cbc / 2)
    d22 = m2 * l2 / 4 + m3 * l2 * (5 / 4 + cc)
    d23 = m3 * l2 * (1 / 4 + cc / 2)
    d33 = m3 * l2 / 4
    return np.array([[d11, d12, d13], [d12, d22, d23], [d13, d23, d33]])


def test_thesis_literal_eq_3_27_against_the_derivation() -> None:
    par = _params("thesis4", rotational=False)
    m, length = par.masses_kg, 0.05
    rng = np.random.default_rng(9)
    for _ in range(10):
        q = rng.uniform(-1.0, 1.0, size=4)
        correct = inertia_matrix(par, q)
        hand = _correct_eq327(m, length, q)
        np.testing.assert_allclose(correct[1:, 1:], hand, rtol=1e-12)
        lit = thesis_inertia_matrix_literal(masses_kg=m, length_m=length, q=q)
        # Carrier: the thesis keeps m_0 alone and no coupling; every link moves with x.
        assert lit[0, 0] == m[0] and correct[0, 0] == pytest.approx(float(np.sum(m)))
        np.testing.assert_array_equal(lit[0, 1:], 0.0)
        assert np.all(np.abs(correct[0, 1:]) > 0.0)
        # k33 and k44 are right.
        assert lit[2, 2] == pytest.approx(hand[1, 1], rel=1e-12)
        assert lit[3, 3] == pytest.approx(hand[2, 2], rel=1e-12)
        # k24 and k34 are four times the correct entries.
        assert lit[1, 3] == pytest.approx(4 * hand[0, 2], rel=1e-12)
        assert lit[2, 3] == pytest.approx(4 * hand[1, 2], rel=1e-12)
        # k22 has m3 L^2 cos(theta_2) where 2 m3 L^2 cos(theta_2) belongs.
        assert hand[0, 0] - lit[1, 1] == pytest.approx(m[3] * length**2 * math.cos(q[2]), rel=1e-10)
        # As printed it is symmetric (k23 = k32, k24 = k42, k34 = k43) ...
        np.testing.assert_array_equal(lit, lit.T)


def test_thesis_literal_eq_3_27_is_not_positive_definite() -> None:
    par = _params("thesis4", rotational=False)
    lit = thesis_inertia_matrix_literal(masses_kg=par.masses_kg, length_m=0.05, q=np.zeros(4))
    # ... but not an inertia: a kinetic energy 1/2 qd^T D qd can be negative.
    assert np.min(np.linalg.eigvalsh(lit)) < 0.0
    qd = np.linalg.eigh(lit)[1][:, 0]
    assert 0.5 * qd @ lit @ qd < 0.0
    assert np.min(np.linalg.eigvalsh(inertia_matrix(par, np.zeros(4)))) > 0.0


def test_eq_3_25_printed_v2_squared_is_not_the_speed_of_link_2() -> None:
    """Eq 3.25 prints v2^2 = L^2 t1'^2 + L^2/4 (t1'^2 + t2'^2)^2 + L^2 cos(t1) t1'(t1' + t2')."""
    length = 0.05
    par = DynamicsParams.build(lengths_m=[length] * 4, masses_kg=[1.0, 0.0, 1.0, 0.0], inertias_kgm2=[0.0] * 3)
    q = np.array([0.0, 0.4, 0.7, 0.0])
    qd = np.array([0.0, 1.3, -0.6, 0.0])
    t1, t2 = q[1], q[2]
    t1d, t2d = qd[1], qd[2]
    # Only link 2 has mass, and the carrier does not move: KE = 1/2 v2^2.
    v2_sq = 2.0 * (kinetic_energy(par, q, qd) - 0.5 * 1.0 * qd[0] ** 2)
    derived = length**2 * t1d**2 + length**2 / 4 * (t1d + t2d) ** 2 + length**2 * math.cos(t2) * t1d * (t1d + t2d)
    printed = length**2 * t1d**2 + length**2 / 4 * (t1d**2 + t2d**2) ** 2 + length**2 * math.cos(t1) * t1d * (t1d + t2d)
    assert v2_sq == pytest.approx(derived, rel=1e-12)
    assert abs(printed - derived) > 0.05 * derived


def test_eq_3_29_first_row_is_not_zero() -> None:
    """Eq 3.29 prints C with a zero first row; the links' centripetal pull acts on the carrier."""
    par = _params("thesis4")
    q = np.array([0.0, 0.3, 0.2, -0.1])
    qd = np.array([0.0, 1.0, 0.5, -0.5])
    c = coriolis_matrix(par, q, qd)
    np.testing.assert_array_equal(c[:, 0], 0.0)  # the first column is zero, as printed
    # Row 0 of C qd: d/dt of the carrier-row momentum at fixed x, -sum_i m_i (centre x acceleration, velocity part).
    h = 1e-4
    centre_x = lambda qq: forward_kinematics(par.lengths_m, qq).centres_m[1:, 0]  # noqa: E731
    acc = (centre_x(q + h * qd) - 2 * centre_x(q) + centre_x(q - h * qd)) / h**2
    assert (c @ qd)[0] == pytest.approx(float(par.masses_kg[1:] @ acc), rel=1e-6)
    assert abs((c @ qd)[0]) > 1e-4
