"""Lateral needle-tissue interaction: a beam of links on a standard-linear-solid foundation.

Tissue model
    The thesis calls its tissue a "Kelvin model, also known as the standard linear
    model" (Ch 2.3, 4.1.3). Eq 4.3 is the relaxation response of a *standard linear
    solid* (spring E1 in parallel with a Maxwell arm, spring E2 in series with a
    dashpot eta), not a Kelvin-Voigt element (spring parallel to dashpot). We
    implement the SLS as an internal-variable ODE per tissue cell, per metre of
    needle (a Winkler-type foundation):

        f = -(E1 u + E2 (u - d)) ds,    eta dd/dt = E2 (u - d),

    u the needle's lateral displacement from the track (where the tip first cut
    that tissue), d the dashpot's displacement. Integrated with backward Euler
    (unconditionally stable, never creates energy; see ``test_energy``).

Beam model
    The revolute links are Euler-Bernoulli beam elements (EI, Eq 4.4) along the arc
    length, clamped at the first revolute joint: the steppers hold the joints and
    the carrier rides on the stage, so bending is the only compliance. The
    deflection w is normal to each link's centreline. Point loads are resolved
    exactly to first order through the kinked chain: a force F on link k acts on
    the straightened beam as F.n_k at its point plus F.(n_{j-1} - n_j) at every
    joint j <= k, which reproduces the statics (r - r(s)) x F at every section.
    The foundation couples to w as if n were the world y axis (cos of a few
    degrees: an error below 0.3 % for the 2 deg actuation of Ch 5.4).

Solving
    Each step solves (K + diag(k_eff)) x = b with K the constant, clamped beam
    stiffness and k_eff the backward-Euler foundation stiffness of the nodes in
    tissue. The matrix changes only when a node enters or leaves tissue or a
    layer, so its Cholesky factor is cached per pattern.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dpotrs as _dpotrs
from numpy.typing import NDArray

from .profile import SlsParams, TissueProfile

__all__ = [
    "LateralResult",
    "BeamModel",
    "LateralModel",
    "beam_stiffness",
    "sls_relaxation_n_per_m2",
    "thesis_eq_4_3_literal",
]

_F64 = NDArray[np.float64]


def sls_relaxation_n_per_m2(t_s: float, params: SlsParams) -> float:
    """Relaxation modulus of the SLS after a step displacement at t = 0: E1 + E2 exp(-E2 t / eta)."""
    return params.e1_n_per_m2 + params.e2_n_per_m2 * math.exp(-params.e2_n_per_m2 * t_s / params.eta_ns_per_m2)


def thesis_eq_4_3_literal(*, y_m: float, tau_s: float, params: SlsParams) -> float:
    """Eq 4.3 as printed: V = y (E1 + E2 + E2^2/eta exp(-E2/eta tau)).

    Kept to compare with the thesis: it does not relax to E1 y (it tends to
    (E1 + E2) y) and adds a term with units of stiffness per second, so it is
    not the SLS response that the code integrates (docs/errata/tissue.md).
    """
    e1, e2, eta = params.e1_n_per_m2, params.e2_n_per_m2, params.eta_ns_per_m2
    return y_m * (e1 + e2 + e2 * e2 / eta * math.exp(-e2 / eta * tau_s))


def beam_stiffness(element_lengths_m: _F64, ei_nm2: float) -> _F64:
    """Assembled Euler-Bernoulli stiffness, DOFs (w_0, theta_0, w_1, ...), shape (2n+2, 2n+2)."""
    n = element_lengths_m.shape[0]
    k = np.zeros((2 * n + 2, 2 * n + 2))
    for e, h in enumerate(element_lengths_m):
        ke = (ei_nm2 / h**3) * np.array(
            [
                [12.0, 6 * h, -12.0, 6 * h],
                [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                [-12.0, -6 * h, 12.0, -6 * h],
                [6 * h, 2 * h * h, -6 * h, 4 * h * h],
            ]
        )
        k[2 * e : 2 * e + 4, 2 * e : 2 * e + 4] += ke
    return k


class BeamModel:
    """The revolute links as one clamped beam along the arc length.

    Parameters
    ----------
    link_lengths_m : sequence of float, shape (n,)
        Revolute link lengths (m); the carrier is rigid and not part of the beam.
    ei_nm2 : float
        Flexural rigidity (N m^2).
    element_m : float
        Target element length (m); every link gets a whole number of elements.
    """

    def __init__(self, *, link_lengths_m: Sequence[float], ei_nm2: float, element_m: float = 0.004) -> None:
        self.link_lengths_m = np.asarray(link_lengths_m, dtype=np.float64)
        self.ei_nm2 = float(ei_nm2)
        per_link = [max(1, int(round(l / element_m))) for l in self.link_lengths_m]
        h = np.concatenate([np.full(m, l / m) for m, l in zip(per_link, self.link_lengths_m)])
        self.element_lengths_m: _F64 = h
        self.node_s_m: _F64 = np.concatenate(([0.0], np.cumsum(h)))
        self.link_start_s_m: _F64 = np.concatenate(([0.0], np.cumsum(self.link_lengths_m)[:-1]))
        link_of_node = [0]
        for k, m in enumerate(per_link):
            link_of_node += [k] * m
        self.node_link = np.asarray(link_of_node, dtype=np.intp)
        self.node_offset_m: _F64 = self.node_s_m - self.link_start_s_m[self.node_link]
        lumped = np.zeros(self.node_s_m.shape[0])
        lumped[:-1] += 0.5 * h
        lumped[1:] += 0.5 * h
        self.lumped_m: _F64 = lumped
        self.k_full: _F64 = beam_stiffness(h, self.ei_nm2)
        self.k_free: _F64 = np.ascontiguousarray(self.k_full[2:, 2:])

    @property
    def n_nodes(self) -> int:
        return int(self.node_s_m.shape[0])

    def node_positions(self, joints_m: _F64, phi_rad: _F64) -> tuple[_F64, _F64]:
        """World positions (N, 2) and unit normals (N, 2) of the beam nodes, rigid shape.

        ``joints_m`` is FkResult.joints_m; row 1 is the first revolute joint.
        """
        starts = joints_m[1 + self.node_link]
        ang = phi_rad[self.node_link]
        t = np.column_stack((np.cos(ang), np.sin(ang)))
        n = np.column_stack((-t[:, 1], t[:, 0]))
        return starts + self.node_offset_m[:, None] * t, n

    def point_load_vector(self, *, loads: Sequence[tuple[int, float, _F64]], phi_rad: _F64) -> _F64:
        """Free-DOF load vector of world-frame point forces on the links.

        Parameters
        ----------
        loads : sequence of (link, offset_m, force_n)
            Revolute link index (0-based), distance from that link's start (m), and
            the world force (2,) in N.
        """
        b = np.zeros(2 * self.n_nodes)
        for link, offset, force in loads:
            t = np.array([math.cos(phi_rad[link]), math.sin(phi_rad[link])])
            self._add_transverse(b, self.link_start_s_m[link] + offset, float(force @ np.array([-t[1], t[0]])))
            for j in range(link, 0, -1):
                n_prev = np.array([-math.sin(phi_rad[j - 1]), math.cos(phi_rad[j - 1])])
                n_here = np.array([-math.sin(phi_rad[j]), math.cos(phi_rad[j])])
                self._add_transverse(b, self.link_start_s_m[j], float(force @ (n_prev - n_here)))
        return b[2:]

    def _add_transverse(self, b: _F64, s_m: float, p_n: float) -> None:
        e = int(np.clip(np.searchsorted(self.node_s_m, s_m, side="right") - 1, 0, self.element_lengths_m.shape[0] - 1))
        h = self.element_lengths_m[e]
        xi = (s_m - self.node_s_m[e]) / h
        shape = np.array(
            [1 - 3 * xi**2 + 2 * xi**3, h * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, h * (-(xi**2) + xi**3)]
        )
        b[2 * e : 2 * e + 4] += p_n * shape

    def bending_energy_j(self, x_free: _F64) -> float:
        """Elastic energy 0.5 x^T K x of a free-DOF displacement (J), i.e. the integral of M^2 / 2EI."""
        return 0.5 * float(x_free @ (self.k_free @ x_free))


class _Pattern(NamedTuple):
    """Constants of one pattern of nodes in tissue (per active node unless noted)."""

    matrix: _F64  # Cholesky factor of K + diag(k_eff), or the matrix itself (no cache)
    k_eff: _F64
    d_gain: _F64
    alpha: _F64
    inv1a: _F64
    ds_e1: _F64
    ds_e2: _F64
    ds_eta: _F64
    free_rate: _F64


class LateralResult(NamedTuple):
    """Beam deflection and tissue reaction at one step.

    ``w_m`` and ``node_force_n`` have shape (N,) over the beam nodes (node 0 at the
    first revolute joint). Energies in J; ``work_j`` and ``dissipated_j`` accumulate.
    """

    w_m: _F64
    tip_deflection_m: float
    tip_rotation_rad: float
    node_force_n: _F64
    lateral_force_n: float
    bending_energy_j: float
    stored_energy_j: float
    dissipated_j: float
    work_j: float
    active_nodes: int


class LateralModel:
    """SLS tissue cells along the track plus the beam, stepped at a fixed period.

    Parameters
    ----------
    beam : BeamModel
    tissue : TissueProfile
    cell_m : float
        Spacing of the tissue cells along x that remember the track and the dashpot state.
    cache_factors : bool
        Keep one Cholesky factor per pattern of nodes in tissue (the default). False
        re-assembles and solves densely every step: the benchmark's baseline.
    """

    def __init__(
        self, *, beam: BeamModel, tissue: TissueProfile, cell_m: float = 2.5e-4, cache_factors: bool = True
    ) -> None:
        self.beam = beam
        self.cache_factors = cache_factors
        self._inv_cell = 1.0 / cell_m
        self._ds = beam.lumped_m[1:].copy()
        self.tissue = tissue
        self.cell_m = cell_m
        depth_max = tissue.layers[-1].end_depth_m
        n_cells = int(math.ceil(depth_max / cell_m)) + 1
        self.track_y = np.full(n_cells, np.nan)
        self.dash = np.zeros(n_cells)
        self.u_last = np.zeros(n_cells)
        self.t_touch = np.full(n_cells, -np.inf)
        self.cell_layer = np.array(
            [tissue.layer_index_at((c + 0.5) * cell_m) for c in range(n_cells)], dtype=np.intp
        )
        lat = [l.lateral for l in tissue.layers]
        self._e1 = np.array([p.e1_n_per_m2 for p in lat])
        self._e2 = np.array([p.e2_n_per_m2 for p in lat])
        self._eta = np.array([p.eta_ns_per_m2 for p in lat])
        # Unloaded recovery rate of a cell the needle has left: the free SLS decays
        # as d' = -(E1 E2 / (eta (E1 + E2))) d.
        tot = self._e1 + self._e2
        self._free_rate = np.where(tot > 0.0, self._e1 * self._e2 / (self._eta * np.where(tot > 0, tot, 1.0)), 0.0)
        self.cut_cells = 0
        self.dissipated_j = 0.0
        self.work_j = 0.0
        self._patterns: dict[tuple[bytes, int], _Pattern] = {}
        self._key_buf = np.full(beam.n_nodes - 1, -1, dtype=np.int8)
        self.x_free: _F64 = np.zeros(2 * (beam.n_nodes - 1))

    def cut_to(self, *, deepest_m: float, tip_y_m: float) -> None:
        """Record the track: tissue cut for the first time rests where the tip is now."""
        last = min(int(deepest_m / self.cell_m), self.track_y.shape[0] - 1)
        if last >= self.cut_cells and deepest_m > 0.0:
            self.track_y[self.cut_cells : last + 1] = tip_y_m
            self.cut_cells = last + 1

    def _pattern(self, key: tuple[bytes, int], ai: NDArray[np.intp], lay: NDArray[np.intp], dt_s: float) -> _Pattern:
        """Per-pattern constants: the factor of K + diag(k_eff) and the nodes' SLS coefficients."""
        hit = self._patterns.get(key)
        if hit is not None:
            return hit
        n_free = self.beam.n_nodes - 1
        e1, e2, eta = self._e1[lay], self._e2[lay], self._eta[lay]
        ds = self._ds[ai]
        alpha = e2 * dt_s / eta
        inv1a = 1.0 / (1.0 + alpha)
        k_eff = ds * (e1 + e2 * inv1a)
        a = self.beam.k_free.copy()
        idx = 2 * ai
        a[idx, idx] += k_eff
        if self.cache_factors:
            fac, info = _dpotrf(a, lower=1, clean=1, overwrite_a=0)
            if info != 0:
                raise np.linalg.LinAlgError(f"beam-tissue matrix not positive definite (dpotrf info {info})")
        else:
            fac = a
        pat = _Pattern(
            matrix=fac,
            k_eff=k_eff,
            d_gain=ds * e2 * inv1a,
            alpha=alpha,
            inv1a=inv1a,
            ds_e1=ds * e1,
            ds_e2=ds * e2,
            ds_eta=ds * eta,
            free_rate=self._free_rate[lay],
        )
        if self.cache_factors:
            if len(self._patterns) > 512:
                self._patterns.clear()
            self._patterns[key] = pat
        return pat

    def _solve(self, matrix: _F64, b: _F64) -> _F64:
        if not self.cache_factors:
            # Baseline for the benchmark: assemble and solve densely every step.
            return np.asarray(np.linalg.solve(matrix, b), dtype=np.float64)
        x, _info = _dpotrs(matrix, b, lower=1)
        return np.asarray(x, dtype=np.float64)

    def step(
        self,
        *,
        t_s: float,
        dt_s: float,
        node_xy_m: _F64,
        surface_x_m: float,
        extra_load: _F64 | None = None,
    ) -> LateralResult:
        """Solve the beam on its foundation for the rigid node positions ``node_xy_m`` (N, 2).

        ``extra_load`` is a free-DOF load vector (BeamModel.point_load_vector).
        """
        n_free = self.beam.n_nodes - 1
        depth = node_xy_m[1:, 0] - surface_x_m
        cells = np.floor(depth * self._inv_cell).astype(np.intp)
        inside = (depth >= 0.0) & (cells < self.cut_cells)
        ai = inside.nonzero()[0]
        dt_key = int(round(dt_s * 1e9))
        b = np.zeros(2 * n_free) if extra_load is None else extra_load.copy()
        if ai.shape[0] == 0:
            if extra_load is None:
                self.x_free = np.zeros(2 * n_free)
            else:
                pat = self._pattern((b"", dt_key), ai, ai, dt_s)
                self.x_free = self._solve(pat.matrix, b)
            return self._result(np.zeros(n_free + 1), 0.0, 0)
        c = cells[ai]
        lay = self.cell_layer[c]
        if lay.min() < 0:
            ok = lay >= 0
            ai, c, lay = ai[ok], c[ok], lay[ok]
        self._key_buf.fill(-1)
        self._key_buf[ai] = lay
        pat = self._pattern((self._key_buf.tobytes(), dt_key), ai, lay, dt_s)
        t_touch = self.t_touch[c]
        stale = t_touch < t_s - 1.5 * dt_s
        d_prev = self.dash[c]
        u_prev = self.u_last[c]
        if stale.any():
            decay = np.exp(-pat.free_rate * np.minimum(t_s - t_touch, 1e9))
            d_prev = np.where(stale, d_prev * decay, d_prev)
            u_prev = np.where(stale, 0.0, u_prev)
        offset = node_xy_m[1:, 1][ai] - self.track_y[c]
        b[2 * ai] += pat.d_gain * d_prev - pat.k_eff * offset
        x = self._solve(pat.matrix, b)
        self.x_free = x
        u = offset + x[2 * ai]
        d_new = (d_prev + pat.alpha * u) * pat.inv1a
        spring2 = u - d_new
        f_tissue = pat.ds_e1 * u + pat.ds_e2 * spring2  # force of the needle on the tissue
        dd = d_new - d_prev
        self.dissipated_j += float(pat.ds_eta @ (dd * dd)) / dt_s
        self.work_j += float(f_tissue @ (u - u_prev))
        self.dash[c] = d_new
        self.u_last[c] = u
        self.t_touch[c] = t_s
        forces = np.zeros(n_free + 1)
        forces[ai + 1] = -f_tissue
        stored = 0.5 * float(pat.ds_e1 @ (u * u) + pat.ds_e2 @ (spring2 * spring2))
        return self._result(forces, stored, int(ai.shape[0]))

    def _result(self, forces: _F64, stored: float, n_active: int) -> LateralResult:
        """``forces`` has one entry per node, the clamp's (0) first."""
        x = self.x_free
        w = np.empty(self.beam.n_nodes)
        w[0] = 0.0
        w[1:] = x[0::2]
        return LateralResult(
            w_m=w,
            tip_deflection_m=float(x[-2]),
            tip_rotation_rad=float(x[-1]),
            node_force_n=forces,
            lateral_force_n=float(forces.sum()),
            bending_energy_j=0.5 * float(x @ (self.beam.k_free @ x)),
            stored_energy_j=stored,
            dissipated_j=self.dissipated_j,
            work_j=self.work_j,
            active_nodes=n_active,
        )
