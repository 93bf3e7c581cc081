"""Beam and standard-linear-solid foundation against closed forms and statics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.profiles import load_profile
from needle_core.tissue.lateral import (
    BeamModel,
    LateralModel,
    sls_relaxation_n_per_m2,
    thesis_eq_4_3_literal,
)
from needle_core.tissue.profile import load_tissue_profile

RIG = load_profile("prototype")
EI = RIG.flexural_rigidity_nm2
LINKS = RIG.geometry.link_lengths_m
L = sum(LINKS)


def _beam() -> BeamModel:
    return BeamModel(link_lengths_m=LINKS, ei_nm2=EI, element_m=0.004)


def test_flexural_rigidity_is_e_times_i() -> None:
    # 7 mm x 15 mm aluminium, bending in the 15 mm direction: I = t w^3 / 12.
    assert EI == pytest.approx(7.0e10 * 0.007 * 0.015**3 / 12.0)


def test_cantilever_tip_load_closed_form() -> None:
    beam = _beam()
    p = 0.5
    phi = np.zeros(2)
    b = beam.point_load_vector(loads=[(1, LINKS[1], np.array([0.0, p]))], phi_rad=phi)
    x = np.linalg.solve(beam.k_free, b)
    assert x[-2] == pytest.approx(p * L**3 / (3 * EI), rel=1e-9)
    assert x[-1] == pytest.approx(p * L**2 / (2 * EI), rel=1e-9)
    # Mid-span load: w(L) = P a^2 (3L - a) / (6 EI) with a the load's position.
    a = LINKS[0] + 0.3 * LINKS[1]
    b = beam.point_load_vector(loads=[(1, 0.3 * LINKS[1], np.array([0.0, p]))], phi_rad=phi)
    x = np.linalg.solve(beam.k_free, b)
    assert x[-2] == pytest.approx(p * a**2 * (3 * L - a) / (6 * EI), rel=1e-9)
    assert beam.bending_energy_j(x) == pytest.approx(0.5 * float(b @ x))


def test_kinked_chain_reproduces_the_statics_at_the_clamp() -> None:
    beam = _beam()
    phi = np.array([0.05, 0.12])
    t2 = np.array([math.cos(phi[1]), math.sin(phi[1])])
    force = -0.94 * t2  # a cutting force along the last link's axis, at the tip
    b = beam.point_load_vector(loads=[(1, LINKS[1], force)], phi_rad=phi)
    x = np.linalg.solve(beam.k_free, b)
    reaction = beam.k_full[:2, 2:] @ x  # the clamp's reaction (K x = loads + reactions)
    r = np.array([LINKS[0] * math.cos(phi[0]) + LINKS[1] * math.cos(phi[1]),
                  LINKS[0] * math.sin(phi[0]) + LINKS[1] * math.sin(phi[1])])
    moment = r[0] * force[1] - r[1] * force[0]
    n1 = np.array([-math.sin(phi[0]), math.cos(phi[0])])
    # The clamp balances the exact moment (r - r_clamp) x F and the force normal to link 1.
    assert reaction[1] == pytest.approx(-moment, rel=1e-9)
    assert reaction[0] == pytest.approx(-float(force @ n1), rel=1e-9)
    # On a straight chain the same axial force bends nothing.
    b = beam.point_load_vector(loads=[(1, LINKS[1], np.array([-0.94, 0.0]))], phi_rad=np.zeros(2))
    assert np.allclose(b, 0.0)


def _lateral_in_tissue(dt: float):
    tissue = load_tissue_profile("liver")
    beam = _beam()
    lat = LateralModel(beam=beam, tissue=tissue)
    surface = tissue.surface_x_m
    # The whole beam lies inside the parenchyma (straight, along x), track at y = 0.
    nodes = np.column_stack((surface + 0.001 + beam.node_s_m, np.zeros(beam.n_nodes)))
    lat.cut_to(deepest_m=0.149, tip_y_m=0.0)
    return tissue, beam, lat, nodes


def test_step_displacement_relaxes_like_the_standard_linear_solid() -> None:
    dt = 1e-3
    tissue, beam, lat, nodes = _lateral_in_tissue(dt)
    sls = tissue.layers[1].lateral
    u0 = 1e-3
    shifted = nodes + np.array([0.0, u0])
    ds_total = float(np.sum(beam.lumped_m[1:]))
    forces = [lat.step(t_s=k * dt, dt_s=dt, node_xy_m=shifted, surface_x_m=tissue.surface_x_m).lateral_force_n
              for k in range(1, 3001)]
    for k in (1, 500, 1000, 3000):
        expected = -sls_relaxation_n_per_m2(k * dt, sls) * u0 * ds_total
        assert forces[k - 1] == pytest.approx(expected, rel=2e-3)
    # Eq 4.3 as printed never relaxes to E1: at long times it gives (E1 + E2) y.
    printed = thesis_eq_4_3_literal(y_m=u0, tau_s=1e6, params=sls)
    assert printed == pytest.approx((sls.e1_n_per_m2 + sls.e2_n_per_m2) * u0)
    assert abs(forces[-1]) < 0.6 * printed * ds_total


def test_tissue_reaction_deflects_the_beam_in_equilibrium() -> None:
    dt = 1e-3
    tissue, beam, lat, nodes = _lateral_in_tissue(dt)
    # Rotate the rigid needle about the clamp: displaced up, the tissue pushes it down.
    angle = 0.02
    rigid = nodes.copy()
    rigid[:, 1] = angle * beam.node_s_m
    res = lat.step(t_s=dt, dt_s=dt, node_xy_m=rigid, surface_x_m=tissue.surface_x_m)
    assert res.lateral_force_n < 0.0
    assert res.tip_deflection_m < 0.0
    # Equilibrium: the beam's elastic force balances the tissue's force at every node.
    elastic = beam.k_free @ lat.x_free
    assert np.allclose(elastic[0::2], res.node_force_n[1:], atol=1e-12 + 1e-9 * np.abs(res.node_force_n).max())
    assert np.allclose(elastic[1::2], 0.0, atol=1e-9 * np.abs(res.node_force_n).max())
    assert res.bending_energy_j == pytest.approx(0.5 * float(lat.x_free @ elastic))


def test_cached_factor_matches_a_dense_solve() -> None:
    dt = 1e-3
    tissue, beam, lat, nodes = _lateral_in_tissue(dt)
    _, _, naive, _ = _lateral_in_tissue(dt)
    naive.cache_factors = False
    rigid = nodes.copy()
    for k in range(1, 50):
        rigid[:, 1] = 1e-3 * math.sin(0.1 * k) * beam.node_s_m / L
        a = lat.step(t_s=k * dt, dt_s=dt, node_xy_m=rigid, surface_x_m=tissue.surface_x_m)
        b = naive.step(t_s=k * dt, dt_s=dt, node_xy_m=rigid, surface_x_m=tissue.surface_x_m)
        assert a.tip_deflection_m == pytest.approx(b.tip_deflection_m, rel=1e-8, abs=1e-18)
        assert a.lateral_force_n == pytest.approx(b.lateral_force_n, rel=1e-10, abs=1e-15)
