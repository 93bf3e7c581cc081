"""Lagrangian dynamics of the active needle (Eq 3.14-3.29, derived again, any number of links).

Bodies: the carrier (mass m_0) translates with the insertion x; revolute link i
(i = 1..n, length L_i, mass m_i, inertia I_i = m_i L_i^2 / 12 about its centre)
has the absolute angle phi_i = theta_2 + ... + theta_{i+1} and its centre of mass
at its middle (Ch 3.2.2). Every link also translates with x, so the carrier row
of D is not the printed [m_0, 0, 0, 0] of Eq 3.27: D[0, 0] is the total mass
and D[0, j] couples x with the joint angles.

The derivation is done in the absolute coordinates p = [x, phi_1, ..., phi_n],
where the inertia matrix has the closed form

    D_p[0, 0] = sum_i m_i,   D_p[0, k] = -s_k sin(phi_k),
    D_p[k, l] = P_kl cos(phi_k - phi_l) + delta_kl I_k,

with the constant lever sums s_k = sum_i m_i a_ik and P_kl = sum_i m_i a_ik a_il
(a_ik = L_k for k < i, L_i / 2 for k = i, else 0). The joint coordinates are the
constant linear map p = B q (B = diag(1, T), T lower-triangular ones), so
D = B^T D_p B and, because Christoffel symbols are tensorial under a constant
change of coordinates, C = B^T C_p B with C_p from Eq 3.28 applied to the
analytic derivatives of D_p. Gravity (optional, along -y in a vertical plane):
U = g sum_i m_i y_i, G = B^T dU/dp.

Sign of the tip force: ``tip_force_xy_n`` is the force the surroundings exert
on the tip (tissue resistance points along -x). Then

    D qdd + C qd + G = tau + J^T F,

so the actuators must supply tau = D qdd + C qd + G - J^T F; Eq 3.22's
tau = J^T F is the same statement with F the force the tip applies to the tissue.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .profiles import RigProfile

__all__ = [
    "DynamicsParams",
    "inertia_matrix",
    "coriolis_matrix",
    "gravity_vector",
    "inverse_dynamics",
    "forward_dynamics",
    "kinetic_energy",
    "potential_energy",
    "tip_jacobian",
    "christoffel_symbols",
    "thesis_inertia_matrix_literal",
]


@dataclass(frozen=True, eq=False)
class DynamicsParams:
    """Masses, lengths and the precomputed constants of the equations of motion.

    Build once (``DynamicsParams.from_profile``) and reuse: every function below
    then costs a few small numpy operations.

    Attributes
    ----------
    lengths_m : ndarray, shape (n + 1,)
        Carrier, then every revolute link (m).
    masses_kg : ndarray, shape (n + 1,)
        Carrier (with payload), then every revolute link (kg).
    inertias_kgm2 : ndarray, shape (n,)
        Each revolute link's inertia about its centre (kg m^2).
    gravity_mps2 : float
        Gravity along -y (m/s^2); 0 for a horizontal plane.
    total_mass_kg, lever_kgm, lever2_kgm2 :
        sum m_i; s_k (shape (n,), kg m); P_kl (shape (n, n), kg m^2).
    """

    lengths_m: NDArray[np.float64]
    masses_kg: NDArray[np.float64]
    inertias_kgm2: NDArray[np.float64]
    gravity_mps2: float
    total_mass_kg: float
    lever_kgm: NDArray[np.float64]
    lever2_kgm2: NDArray[np.float64]

    @property
    def n_joints(self) -> int:
        return int(self.lengths_m.shape[0])

    @classmethod
    def build(
        cls,
        *,
        lengths_m: ArrayLike,
        masses_kg: ArrayLike,
        inertias_kgm2: ArrayLike | None = None,
        gravity_mps2: float = 0.0,
    ) -> "DynamicsParams":
        """Validate the arrays and precompute s and P.

        ``inertias_kgm2`` defaults to m L^2 / 12 of each revolute link; pass
        zeros for the thesis's point masses.
        """
        lengths = np.asarray(lengths_m, dtype=np.float64).reshape(-1)
        masses = np.asarray(masses_kg, dtype=np.float64).reshape(-1)
        if lengths.shape[0] < 1 or masses.shape != lengths.shape:
            raise InputError("masses_kg", list(masses), f"expected {lengths.shape[0]} values, one per body")
        if not (np.all(np.isfinite(lengths)) and np.all(lengths > 0.0)):
            raise InputError("lengths_m", list(lengths), "every length must be finite and > 0")
        if not (np.all(np.isfinite(masses)) and np.all(masses >= 0.0)):
            raise InputError("masses_kg", list(masses), "every mass must be finite and >= 0")
        links = lengths[1:]
        inertias = (
            masses[1:] * links**2 / 12.0
            if inertias_kgm2 is None
            else np.asarray(inertias_kgm2, dtype=np.float64).reshape(-1)
        )
        if inertias.shape != links.shape or not (np.all(np.isfinite(inertias)) and np.all(inertias >= 0.0)):
            raise InputError("inertias_kgm2", list(inertias), f"expected {links.shape[0]} finite values >= 0")
        if not (np.isfinite(gravity_mps2) and gravity_mps2 >= 0.0):
            raise InputError("gravity_mps2", gravity_mps2, "expected a finite value >= 0 m/s^2")
        n = links.shape[0]
        # a[i, k]: lever of link i's centre about joint k (link k's length, half of it for k = i).
        a = np.tril(np.broadcast_to(links, (n, n))).copy()
        a[np.diag_indices(n)] = 0.5 * links
        m = masses[1:]
        return cls(
            lengths_m=lengths,
            masses_kg=masses,
            inertias_kgm2=inertias,
            gravity_mps2=float(gravity_mps2),
            total_mass_kg=float(np.sum(masses)),
            lever_kgm=a.T @ m,
            lever2_kgm2=(a.T * m) @ a,
        )

    @classmethod
    def from_profile(cls, profile: RigProfile, *, rotational_inertia: bool = True) -> "DynamicsParams":
        """Parameters of a rig: lengths, ``link_masses_kg``, ``link_inertias_kgm2``, ``gravity_mps2``."""
        inertias = profile.link_inertias_kgm2 if rotational_inertia else np.zeros(profile.n_revolute)
        return cls.build(
            lengths_m=profile.geometry.lengths_m,
            masses_kg=profile.link_masses_kg,
            inertias_kgm2=inertias,
            gravity_mps2=profile.gravity_mps2,
        )


ParamsLike = Union[DynamicsParams, RigProfile]


def _params(p: ParamsLike) -> DynamicsParams:
    return p if isinstance(p, DynamicsParams) else DynamicsParams.from_profile(p)


def _vec(v: ArrayLike, n: int, field: str) -> NDArray[np.float64]:
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.shape[0] != n or not np.all(np.isfinite(arr)):
        raise InputError(field, [float(x) for x in arr], f"expected {n} finite values")
    return arr


def _to_p(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """q -> p = B q: the angles become cumulative."""
    out = v.copy()
    out[1:] = np.cumsum(v[1:])
    return out


def _congruence(mat_p: NDArray[np.float64]) -> NDArray[np.float64]:
    """B^T M B for B = diag(1, T): reverse cumulative sums along both axes of the angle block."""
    m = mat_p.copy()
    m[1:, :] = np.cumsum(m[:0:-1, :], axis=0)[::-1]
    m[:, 1:] = np.cumsum(m[:, :0:-1], axis=1)[:, ::-1]
    return m


def _bt(vec_p: NDArray[np.float64]) -> NDArray[np.float64]:
    """B^T v."""
    out = vec_p.copy()
    out[1:] = np.cumsum(vec_p[:0:-1])[::-1]
    return out


def _inertia_p(par: DynamicsParams, phi: NDArray[np.float64]) -> NDArray[np.float64]:
    n = phi.shape[0]
    d = np.empty((n + 1, n + 1))
    d[0, 0] = par.total_mass_kg
    d[0, 1:] = d[1:, 0] = -par.lever_kgm * np.sin(phi)
    d[1:, 1:] = par.lever2_kgm2 * np.cos(phi[:, None] - phi[None, :])
    d[1:, 1:] += np.diag(par.inertias_kgm2)
    return d


def _inertia_p_derivative(par: DynamicsParams, phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """dD_p/dp_r as an array [r, a, b] of shape (n + 1, n + 1, n + 1); nothing depends on x."""
    n = phi.shape[0]
    dd = np.zeros((n + 1, n + 1, n + 1))
    idx = np.arange(n)
    # d(-s_k sin phi_k)/d phi_r = -s_k cos phi_k delta_kr
    dd[idx + 1, 0, idx + 1] = dd[idx + 1, idx + 1, 0] = -par.lever_kgm * np.cos(phi)
    # d(P_kl cos(phi_k - phi_l))/d phi_r = -P_kl sin(phi_k - phi_l) (delta_kr - delta_lr)
    h = -par.lever2_kgm2 * np.sin(phi[:, None] - phi[None, :])
    dd[idx + 1, idx + 1, 1:] += h
    dd[idx + 1, 1:, idx + 1] -= h.T
    return dd


def _coriolis_p(par: DynamicsParams, phi: NDArray[np.float64], pd: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq 3.28 contracted in closed form in the absolute coordinates.

    Substituting the derivatives of D_p into the Christoffel sum gives
    C_p[0, k] = -s_k cos(phi_k) pd_k, C_p[k, l] = P_kl sin(phi_k - phi_l) pd_l
    and zeros in column 0 (tests check it against the full symbol tensor).
    """
    n = phi.shape[0]
    c = np.zeros((n + 1, n + 1))
    c[0, 1:] = -par.lever_kgm * np.cos(phi) * pd[1:]
    c[1:, 1:] = par.lever2_kgm2 * np.sin(phi[:, None] - phi[None, :]) * pd[None, 1:]
    return c


def _gravity_p(par: DynamicsParams, phi: NDArray[np.float64]) -> NDArray[np.float64]:
    g = np.zeros(phi.shape[0] + 1)
    g[1:] = par.gravity_mps2 * par.lever_kgm * np.cos(phi)
    return g


def _tip_jacobian(par: DynamicsParams, phi: NDArray[np.float64]) -> NDArray[np.float64]:
    links = par.lengths_m[1:]
    j = np.zeros((2, phi.shape[0] + 1))
    j[0, 0] = 1.0
    j[0, 1:] = np.cumsum((-links * np.sin(phi))[::-1])[::-1]
    j[1, 1:] = np.cumsum((links * np.cos(phi))[::-1])[::-1]
    return j


def _bias(
    par: DynamicsParams, qa: NDArray[np.float64], qda: NDArray[np.float64], tip_force_xy_n: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(D, C qd + G - J^T F, phi) at one state: the shared work of both dynamics directions."""
    phi = np.cumsum(qa[1:])
    pd = _to_p(qda)
    d = _congruence(_inertia_p(par, phi))
    bias = _bt(_coriolis_p(par, phi, pd) @ pd + _gravity_p(par, phi))
    if tip_force_xy_n is not None:
        bias -= _tip_jacobian(par, phi).T @ _vec(tip_force_xy_n, 2, "tip_force_xy_n")
    return d, bias, phi


def inertia_matrix(params: ParamsLike, q: ArrayLike) -> NDArray[np.float64]:
    """Joint-space inertia matrix D(q), symmetric positive definite.

    Parameters
    ----------
    params : DynamicsParams or RigProfile
    q : array_like, shape (n + 1,)
        Insertion (m), then theta2, ... (rad).

    Returns
    -------
    ndarray, shape (n + 1, n + 1)
        kg for the x-x entry, kg m for x-theta, kg m^2 for theta-theta.
    """
    par = _params(params)
    qa = _vec(q, par.n_joints, "q")
    return _congruence(_inertia_p(par, np.cumsum(qa[1:])))


def christoffel_symbols(params: ParamsLike, q: ArrayLike) -> NDArray[np.float64]:
    """Christoffel symbols of the first kind, c[i, j, k] = 1/2 (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k).

    From the analytic derivatives of D (Eq 3.28), transformed to joint
    coordinates. C[k, j] = sum_i c[i, j, k] qd_i.

    Returns
    -------
    ndarray, shape (n + 1, n + 1, n + 1)
    """
    par = _params(params)
    qa = _vec(q, par.n_joints, "q")
    dd_p = _inertia_p_derivative(par, np.cumsum(qa[1:]))
    # dD/dq_j = sum_r dD/dp_r T[r, j]; D = B^T D_p B on the two matrix axes.
    n1 = par.n_joints
    b = np.eye(n1)
    b[1:, 1:] = np.tril(np.ones((n1 - 1, n1 - 1)))
    dd = np.einsum("rab,ri,ak,bl->ikl", dd_p, b, b, b)
    sym = np.einsum("ikj->ijk", dd) + np.einsum("jki->ijk", dd) - np.einsum("kij->ijk", dd)
    return np.asarray(0.5 * sym, dtype=np.float64)


def coriolis_matrix(params: ParamsLike, q: ArrayLike, qd: ArrayLike) -> NDArray[np.float64]:
    """Coriolis/centrifugal matrix C(q, qd) from the Christoffel symbols of Eq 3.28.

    C[k, j] = sum_i 1/2 (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) qd_i, with the
    derivatives of D taken analytically (contracted in closed form, see
    ``_coriolis_p``; equal to :func:`christoffel_symbols` contracted with qd).
    dD/dt - 2 C is skew-symmetric.

    Returns
    -------
    ndarray, shape (n + 1, n + 1)
        C qd is in N (x row) and N m (angle rows).
    """
    par = _params(params)
    n1 = par.n_joints
    qa = _vec(q, n1, "q")
    return _congruence(_coriolis_p(par, np.cumsum(qa[1:]), _to_p(_vec(qd, n1, "qd"))))


def gravity_vector(params: ParamsLike, q: ArrayLike) -> NDArray[np.float64]:
    """G(q) = dU/dq for gravity g along -y (zeros when ``gravity_mps2`` is 0).

    Returns
    -------
    ndarray, shape (n + 1,)
        N (x entry, always 0) and N m.
    """
    par = _params(params)
    qa = _vec(q, par.n_joints, "q")
    return _bt(_gravity_p(par, np.cumsum(qa[1:])))


def tip_jacobian(params: ParamsLike, q: ArrayLike) -> NDArray[np.float64]:
    """d(x_tip, y_tip)/dq, shape (2, n + 1) (the same matrix as kinematics.jacobian)."""
    par = _params(params)
    qa = _vec(q, par.n_joints, "q")
    return _tip_jacobian(par, np.cumsum(qa[1:]))


def inverse_dynamics(
    params: ParamsLike,
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    tip_force_xy_n: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Actuator effort tau = D qdd + C qd + G - J^T F.

    Parameters
    ----------
    q, qd, qdd : array_like, shape (n + 1,)
        Position (m, rad), velocity (m/s, rad/s), acceleration (m/s^2, rad/s^2).
    tip_force_xy_n : array_like, shape (2,), optional
        Force of the surroundings on the tip (N).

    Returns
    -------
    ndarray, shape (n + 1,)
        Stage force (N), then joint torques (N m).
    """
    par = _params(params)
    n1 = par.n_joints
    d, bias, _ = _bias(par, _vec(q, n1, "q"), _vec(qd, n1, "qd"), tip_force_xy_n)
    return d @ _vec(qdd, n1, "qdd") + bias


def forward_dynamics(
    params: ParamsLike,
    q: ArrayLike,
    qd: ArrayLike,
    tau: ArrayLike,
    tip_force_xy_n: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Joint acceleration qdd = D^-1 (tau + J^T F - C qd - G), shape (n + 1,).

    Same units as :func:`inverse_dynamics`; ``tau`` is the stage force (N)
    then the joint torques (N m).
    """
    par = _params(params)
    n1 = par.n_joints
    d, bias, _ = _bias(par, _vec(q, n1, "q"), _vec(qd, n1, "qd"), tip_force_xy_n)
    return np.asarray(np.linalg.solve(d, _vec(tau, n1, "tau") - bias), dtype=np.float64)


def kinetic_energy(params: ParamsLike, q: ArrayLike, qd: ArrayLike) -> float:
    """k = 1/2 qd^T D(q) qd (J), Eq 3.20."""
    par = _params(params)
    qda = _vec(qd, par.n_joints, "qd")
    return 0.5 * float(qda @ inertia_matrix(par, q) @ qda)


def potential_energy(params: ParamsLike, q: ArrayLike) -> float:
    """u = g sum_i m_i y_i (J), zero at the straight needle and when g = 0."""
    par = _params(params)
    qa = _vec(q, par.n_joints, "q")
    return par.gravity_mps2 * float(par.lever_kgm @ np.sin(np.cumsum(qa[1:])))


def thesis_inertia_matrix_literal(*, masses_kg: ArrayLike, length_m: float, q: ArrayLike) -> NDArray[np.float64]:
    """Eq 3.27 exactly as printed, for the errata comparison only (do not simulate with it).

    Reading: rows and columns are q = [x, theta2, theta3, theta4]; inside the
    entries the thesis names the angles as in Eq 3.23 (theta_1 the first
    revolute joint), so its cos(theta_2) is ``cos(q[2])`` and cos(theta_3) is
    ``cos(q[3])``. Point masses, equal links of length L.

    What is wrong with it (see docs/errata/kinematics-dynamics.md): the carrier
    row and column are [m_0, 0, 0, 0] although every link translates with x;
    the off-diagonal entries are four times the correct ones (and k_22 has
    cos(theta_2) where 2 cos(theta_2) belongs), so the matrix is symmetric as
    printed but not the inertia of any mass distribution and, at some
    configurations, not positive definite.

    Parameters
    ----------
    masses_kg : array_like, shape (4,)
        m_0 (carrier), m_1, m_2, m_3.
    length_m : float
        L, every link.
    q : array_like, shape (4,)
    """
    m0, m1, m2, m3 = _vec(masses_kg, 4, "masses_kg")
    qa = _vec(q, 4, "q")
    c2, c3, c23 = np.cos(qa[2]), np.cos(qa[3]), np.cos(qa[2] + qa[3])
    l2 = float(length_m) ** 2
    k22 = m1 * l2 / 4 + m2 * l2 * (5 / 4 + c2) + m3 * l2 * (9 / 4 + c2 + c3 + c23)
    k23 = 2 * m2 * l2 * c2 + 2 * m3 * l2 * (5 / 4 + c2 + c3 + c23)
    k32 = k23
    k33 = m2 * l2 / 4 + m3 * l2 * (5 / 4 + c3)
    k24 = 2 * m3 * l2 * (0.5 + c3 + c23)
    k34 = 2 * m3 * l2 * (0.5 + c3)
    k42 = 2 * m3 * l2 * (0.5 + c3 + c23)
    k43 = 2 * m3 * l2 * (0.5 + c3)
    k44 = m3 * l2 / 4
    return np.array(
        [
            [m0, 0.0, 0.0, 0.0],
            [0.0, k22, k23, k24],
            [0.0, k32, k33, k34],
            [0.0, k42, k43, k44],
        ]
    )
