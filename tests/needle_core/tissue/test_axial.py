"""Axial forces against the piecewise definition of Eq 2.1-2.4 (closed forms)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.profiles import load_profile
from needle_core.tissue.axial import karnopp_friction_n, stiffness_force_n
from needle_core.tissue.profile import KarnoppParams, StiffnessParams, load_tissue_profile
from needle_core.tissue.simulator import SimConfig, TissueSimulator

RIG = load_profile("prototype")
LIVER = load_tissue_profile("liver")
TIP0_X = 0.20  # the prototype's tip at zero insertion (m)
V = 0.003
DT = 4e-3  # coarser than the 1 kHz default: the axial model is exact per step


def _drive(sim: TissueSimulator, t0: float, t1: float, x0: float, v: float) -> list:
    """Straight needle moving at ``v`` from insertion ``x0`` over [t0, t1]."""
    outs = []
    for i in range(int(round((t1 - t0) / DT)) + 1):
        t = t0 + i * DT
        outs.append(sim.step(t, [x0 + v * (t - t0), 0.0, 0.0], [v, 0.0, 0.0]))
    return outs


def _puncture_depth(layer) -> float:
    a1, a2, fp = layer.stiffness.a1_n_per_m, layer.stiffness.a2_n_per_m2, layer.puncture_force_n
    return (-a1 + math.sqrt(a1 * a1 + 4 * a2 * fp)) / (2 * a2)


def test_stiffness_polynomial_closed_form() -> None:
    p = StiffnessParams(a1_n_per_m=100.0, a2_n_per_m2=1.0e4)
    assert stiffness_force_n(-0.001, p) == 0.0
    assert stiffness_force_n(0.004, p) == pytest.approx(0.4 + 0.16)


def test_insertion_phases_follow_the_piecewise_model() -> None:
    sim = TissueSimulator(rig=RIG, tissue=LIVER)
    outs = _drive(sim, 0.0, 8.0, 0.0, V)
    capsule = LIVER.layers[0]
    gap = LIVER.surface_x_m - TIP0_X
    z_p = _puncture_depth(capsule)
    t_p = (gap + z_p) / V
    c = capsule.friction
    for o in outs:
        depth = TIP0_X + V * o.t_s - LIVER.surface_x_m
        assert o.depth_m == pytest.approx(depth, abs=1e-12)
        if depth < 0.0:
            assert o.phase == "outside" and o.axial_force_n == 0.0
        elif o.t_s < t_p - DT:
            # Before puncture: stiffness only, Eq 2.2.
            assert o.phase == "pre_puncture" and o.layer == "capsule"
            assert o.stiffness_force_n == pytest.approx(capsule.stiffness.a1_n_per_m * depth + capsule.stiffness.a2_n_per_m2 * depth**2)
            assert o.cutting_force_n == 0.0 and o.friction_force_n == 0.0
        elif o.t_s > t_p + 2 * DT:
            # After: constant cutting plus friction growing with the inserted length.
            assert o.phase == "punctured"
            assert o.stiffness_force_n == 0.0
            assert o.cutting_force_n == 0.94
            assert o.inserted_length_m == pytest.approx(depth, abs=V * DT + 1e-12)
            assert o.friction_force_n == pytest.approx((c.c_p_n_per_m + c.b_p_ns_per_m2 * V) * o.inserted_length_m)
    assert outs[-1].puncture_time_s == pytest.approx(t_p, abs=DT)
    # The drop at puncture (Fig 2.3): the force just before exceeds the force just after.
    i_p = int(round(t_p / DT))
    before = outs[i_p - 2].axial_force_n
    after = outs[i_p + 2].axial_force_n
    assert before == pytest.approx(capsule.puncture_force_n, rel=0.01)
    assert after < before - 0.3
    assert after == pytest.approx(0.94 + 11.5 * (gap + z_p + 2 * DT * V - gap), abs=0.01)
    f = np.array([o.friction_force_n for o in outs[i_p + 10 :]])
    assert np.all(np.diff(f) > 0.0)


def test_retraction_reverses_friction_without_cutting_and_reinsertion_does_not_puncture_again() -> None:
    sim = TissueSimulator(rig=RIG, tissue=LIVER)
    _drive(sim, 0.0, 8.0, 0.0, V)
    t_p = sim.last.puncture_time_s
    deepest = sim.last.depth_m
    c = LIVER.layers[1].friction
    back = _drive(sim, 8.0 + DT, 9.0, V * 8.0, -V)
    for o in back[1:]:
        assert o.phase == "punctured"
        assert o.cutting_force_n == 0.0 and o.stiffness_force_n == 0.0
        assert o.friction_force_n == pytest.approx((c.c_n_n_per_m + c.b_n_ns_per_m2 * -V) * o.inserted_length_m)
        assert o.friction_force_n < 0.0
    x_back = V * 8.0 - V * (9.0 - 8.0 - DT)
    fwd = _drive(sim, 9.0 + DT, 11.0, x_back, V)
    for o in fwd[1:]:
        assert o.stiffness_force_n == 0.0
        assert o.puncture_time_s == t_p
        if o.depth_m < deepest - 1e-9:
            assert o.cutting_force_n == 0.0
        elif o.depth_m > deepest + 2 * V * DT:
            assert o.cutting_force_n == 0.94


def test_reentry_along_the_track_after_leaving_the_tissue_needs_no_puncture() -> None:
    sim = TissueSimulator(rig=RIG, tissue=LIVER)
    _drive(sim, 0.0, 6.0, 0.0, V)
    t_p = sim.last.puncture_time_s
    out = _drive(sim, 6.0 + DT, 12.0, V * 6.0, -V)
    assert out[-1].phase == "outside"
    back_in = _drive(sim, 12.0 + DT, 22.0, V * 6.0 - V * (6.0 - DT), V)
    assert max(o.stiffness_force_n for o in back_in) == 0.0
    assert back_in[-1].puncture_time_s == t_p
    assert back_in[-1].cutting_force_n == 0.94


def test_layered_profile_punctures_each_membrane() -> None:
    tissue = load_tissue_profile("skin_fat_muscle")
    sim = TissueSimulator(rig=RIG, tissue=tissue)
    outs = _drive(sim, 0.0, 12.0, 0.0, V)
    times = sim.axial.puncture_times_s
    gap = tissue.surface_x_m - TIP0_X
    skin, fat, muscle = tissue.layers
    t_skin = (gap + _puncture_depth(skin)) / V
    assert times[0] == pytest.approx(t_skin, abs=DT)
    # Fat has no membrane: cut on arrival. Muscle's fascia is met at its start depth.
    z_fascia = muscle.start_depth_m + _puncture_depth(muscle)
    assert times[2] == pytest.approx((gap + z_fascia) / V, abs=DT)
    # The skin gives way 8 mm deep, already past the fat's start: fat is cut at once.
    assert times[0] <= times[1] < times[2]
    assert sum(o.phase == "pre_puncture" and o.layer == "muscle" for o in outs) > 0
    # Friction sums each layer's per-length law over the length in that layer.
    o = outs[-1]
    depth = o.depth_m
    lengths = [skin.thickness_m, fat.thickness_m, depth - muscle.start_depth_m]
    expected = sum((l.friction.c_p_n_per_m + l.friction.b_p_ns_per_m2 * V) * L for l, L in zip(tissue.layers, lengths))
    assert o.friction_force_n == pytest.approx(expected, abs=(15.0) * V * DT)
    assert o.layer == "muscle" and o.cutting_force_n == muscle.cutting_force_n


KP = KarnoppParams(
    c_n_n_per_m=-10.0, c_p_n_per_m=10.0, b_n_ns_per_m2=500.0, b_p_ns_per_m2=400.0,
    d_n_n_per_m=-12.0, d_p_n_per_m=12.0, dv_half_mps=0.001,
)


def test_karnopp_branches() -> None:
    L = 0.02
    assert karnopp_friction_n(v_mps=0.005, a_mps2=9.0, f_applied_n=0.0, params=KP, length_m=L) == pytest.approx(L * (10 + 400 * 0.005))
    assert karnopp_friction_n(v_mps=-0.005, a_mps2=9.0, f_applied_n=0.0, params=KP, length_m=L) == pytest.approx(L * (-10 - 500 * 0.005))
    # Inside the stiction band the friction holds F_a up to the static limits D L.
    assert karnopp_friction_n(v_mps=0.0002, a_mps2=0.0, f_applied_n=0.1, params=KP, length_m=L) == pytest.approx(0.1)
    assert karnopp_friction_n(v_mps=0.0002, a_mps2=0.0, f_applied_n=5.0, params=KP, length_m=L) == pytest.approx(12 * L)
    assert karnopp_friction_n(v_mps=-0.0002, a_mps2=0.0, f_applied_n=-5.0, params=KP, length_m=L) == pytest.approx(-12 * L)


def test_literal_eq_2_3_uses_acceleration_and_flips_the_retraction_sign() -> None:
    L = 0.02
    lit = karnopp_friction_n(v_mps=-0.005, a_mps2=0.0, f_applied_n=0.0, params=KP, length_m=L, thesis_literal=True)
    # C_n sgn(zdot) with the negative C_n: +10 L, a force pushing the retracting needle out.
    assert lit == pytest.approx(+10 * L)
    lit_a = karnopp_friction_n(v_mps=0.005, a_mps2=2.0, f_applied_n=0.0, params=KP, length_m=L, thesis_literal=True)
    assert lit_a == pytest.approx(L * (10 + 400 * 2.0))
    sim = TissueSimulator(rig=RIG, tissue=LIVER, config=SimConfig(thesis_literal_friction=True))
    outs = _drive(sim, 0.0, 8.0, 0.0, V)
    # At constant speed the literal damping term (b zddot) vanishes: C_p L only.
    o = outs[-1]
    assert o.friction_force_n == pytest.approx(LIVER.layers[1].friction.c_p_n_per_m * o.inserted_length_m)
