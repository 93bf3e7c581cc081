"""Ch 4's optimisation as written (and why it is ill-posed), Eq 4.7's residual, and the min-energy path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.energy import bending_energy, bending_energy_true_curvature, eq_4_5_residual
from needle_core.errors import InputError
from needle_core.path_optimization import (
    COLLAPSE_C,
    THESIS_EQ_4_7,
    PathProblem,
    curvature_limit_from_joints,
    eq_4_7_assessment,
    k_bounds_from_links,
    solve_min_energy_path,
    solve_path,
    solve_thesis_increments,
)
from needle_core.profiles import load_profile
from needle_core.wave import SwimPath

EI = load_profile("prototype").flexural_rigidity_nm2
UNITY = dict(e1=1.0, e2=1.0, eta=1.0, tau_s=1.0)


def test_prototype_ei_is_70_gpa_times_t_w3_over_12() -> None:
    assert EI == pytest.approx(70e9 * 0.007 * 0.015**3 / 12.0, rel=1e-12)


def test_eq_4_7_misses_eq_4_5_and_the_ei_that_would_satisfy_it() -> None:
    a = eq_4_7_assessment(ei_nm2=EI)
    assert abs(a.residual_n_per_m) > 1e8  # N/m, against a stiffness of 2 + e^-1
    # Eq 4.5 is linear in EI: plugging the solved EI back in zeroes it.
    back = float(eq_4_5_residual(c1=0.01, c2=-0.04, k=71.0, x_m=0.24, ei_nm2=a.ei_to_satisfy_nm2,
                                 literal=True, **UNITY))
    assert abs(back) < 1e-9
    assert 1e-6 < a.ei_to_satisfy_nm2 < 3e-6  # orders of magnitude below any needle here
    assert a.ei_to_satisfy_nm2 < 1e-6 * EI


def test_metres_make_eq_4_7_deflect_about_a_tenth_of_a_millimetre() -> None:
    # Ch 4.2: "small deflection of the needle (in order of 0.1mm)" at 24 cm.
    tip = float(SwimPath(*THESIS_EQ_4_7).y(0.24))
    assert 5e-5 < abs(tip) < 2e-4
    assert eq_4_7_assessment(ei_nm2=EI).tip_deflection_m == pytest.approx(tip)
    # Read in cm instead, x = 24 gives a deflection of the order of the depth itself.
    assert abs(float(SwimPath(*THESIS_EQ_4_7).y(24.0))) > 1.0


def test_thesis_method_collapses_to_the_straight_needle() -> None:
    results = solve_thesis_increments(depth_max_m=0.24, step_m=0.01, ei_nm2=EI)
    assert [round(r.depth_m, 6) for r in results] == [round(0.01 * i, 6) for i in range(1, 25)]
    u47 = bending_energy(c1=0.01, c2=-0.04, k=71.0, depth_m=0.24, ei_nm2=EI)
    for r in results:
        assert 20.0 <= r.k <= 120.0
        assert max(abs(r.c1), abs(r.c2)) < 10 * COLLAPSE_C
        assert r.cost_j < 1e-10 * u47
        assert not r.success and "scale-invariant" in r.message


def test_thesis_method_derived_form_reaches_c_zero_exactly_feasible() -> None:
    r = solve_path(PathProblem(0.24, EI, literal=False), x0=(0.1, 0.1, 70.0))
    assert abs(r.constraint_residual) < 1e-6
    assert max(abs(r.c1), abs(r.c2)) < 1e-6


def test_min_energy_path_hits_the_target_and_beats_a_brute_force_grid() -> None:
    depth, off = 0.24, 0.002
    kb = (20.0, 120.0)
    r = solve_min_energy_path(depth_m=depth, lateral_offset_m=off, ei_nm2=EI, k_bounds=kb)
    assert r.success, r.message
    assert float(SwimPath(r.c1, r.c2, r.k).y(depth)) == pytest.approx(off, abs=1e-10)
    assert kb[0] <= r.k <= kb[1]
    # Independent grid: every (k, c2) with c1 solved from y(D) = offset.
    best = math.inf
    for k in np.linspace(kb[0], kb[1], 101):
        s = math.sin(k * depth)
        if abs(s) < 1e-3:
            continue
        for c2 in np.linspace(-0.2, 0.2, 201):
            c1 = (off / s - c2 * depth**2) / depth
            if abs(c1) <= 1.0:
                best = min(best, bending_energy_true_curvature(c1=c1, c2=float(c2), k=float(k), depth_m=depth, ei_nm2=EI))
    assert r.cost_j <= best * (1 + 1e-9)


def test_min_energy_path_respects_curvature_and_force_limits() -> None:
    depth, off = 0.24, 0.002
    free = solve_min_energy_path(depth_m=depth, lateral_offset_m=off, ei_nm2=EI, k_bounds=(20.0, 120.0))
    xs = np.linspace(0.0, depth, 2001)
    kmax_free = float(np.max(np.abs(SwimPath(free.c1, free.c2, free.k).curvature(xs))))
    cap = 0.8 * kmax_free
    r = solve_min_energy_path(depth_m=depth, lateral_offset_m=off, ei_nm2=EI, k_bounds=(20.0, 120.0),
                              max_curvature_per_m=cap)
    path = SwimPath(r.c1, r.c2, r.k)
    if r.success:
        assert float(np.max(np.abs(path.curvature(xs)))) <= cap * 1.02  # enforced on a 48-point grid
        assert r.cost_j >= free.cost_j * (1 - 1e-9)
    else:
        assert "violation" in r.message
    stiff = 2.0 + math.exp(-1.0)
    bad = solve_min_energy_path(depth_m=depth, lateral_offset_m=off, ei_nm2=EI, k_bounds=(20.0, 120.0),
                                max_tissue_force_n=0.5 * off * stiff, tissue_stiffness_n_per_m=stiff)
    assert not bad.success and "lateral_offset_m" in bad.message


def test_zero_offset_is_the_straight_needle() -> None:
    r = solve_min_energy_path(depth_m=0.2, lateral_offset_m=0.0, ei_nm2=EI, k_bounds=(20.0, 120.0))
    assert r.success and r.c1 == r.c2 == 0.0 and r.cost_j == 0.0


def test_k_bounds_and_curvature_limit_from_the_links() -> None:
    lo, hi = k_bounds_from_links([0.2 / 3, 0.2 / 3])
    total = 0.4 / 3
    assert lo == pytest.approx(2 * math.pi / (3 * total))
    assert hi == pytest.approx(2 * math.pi / total)
    assert curvature_limit_from_joints(link_lengths_m=[0.05, 0.1], joint_max_rad=[0.3, 0.6]) == pytest.approx(6.0)
    with pytest.raises(InputError, match="link_lengths_m"):
        k_bounds_from_links([0.0])
    with pytest.raises(InputError, match="step_m"):
        solve_thesis_increments(depth_max_m=0.24, step_m=0.07, ei_nm2=EI)


def test_short_depths_use_the_box_edge_and_report_unreachable_offsets() -> None:
    kb = k_bounds_from_links([0.2 / 3, 0.2 / 3])
    r = solve_min_energy_path(depth_m=0.01, lateral_offset_m=0.002, ei_nm2=EI, k_bounds=kb)
    assert r.success, r.message
    assert float(SwimPath(r.c1, r.c2, r.k).y(0.01)) == pytest.approx(0.002, abs=1e-10)
    assert max(abs(r.c1), abs(r.c2)) <= 1.0 + 1e-12
    # y(D) <= (D + D^2) max sin(kD) over the k range: 0.005 m at 5 mm cannot reach 2 mm.
    bound = (0.005 + 0.005**2) * math.sin(kb[1] * 0.005)
    assert bound < 0.002
    bad = solve_min_energy_path(depth_m=0.005, lateral_offset_m=0.002, ei_nm2=EI, k_bounds=kb)
    assert not bad.success and "lateral_offset_m" in bad.message and "not reachable" in bad.message
