"""The four Ch 5.5 force cases with the Ch 5.4 actuation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.errors import ConfigError
from needle_core.profiles import load_profile
from needle_core.tissue.cases import CaseConfig, ForceCase, actuation, run_case

RIG = load_profile("prototype")
CFG = CaseConfig(duration_s=16.0, dt_s=1e-3, sample_s=0.1)


def test_actuation_integrates_from_rest_to_a_two_degree_swing() -> None:
    t, q, qd = actuation(CFG)
    w1, w2 = 4 * math.pi / 32, 4 * math.pi / 16
    a = math.radians(2.0)
    # Closed-form integrals of the Ch 5.4 accelerations from rest.
    assert np.allclose(q[:, 1], a * (np.cos(w1 * t) - 1.0), atol=1e-8)
    assert np.allclose(q[:, 2], a * (1.0 - np.cos(w2 * t)), atol=1e-8)
    assert np.allclose(qd[:, 1], -a * w1 * np.sin(w1 * t), atol=1e-8)
    assert np.allclose(q[:, 0], 0.003 * t, atol=1e-12)
    assert math.degrees(q[:, 1].min()) == pytest.approx(-4.0, abs=1e-6)
    rad = CaseConfig(angle_unit="rad")
    assert rad.amplitude_rad == 2.0
    with pytest.raises(ConfigError):
        CaseConfig(angle_unit="grad")


def test_friction_profile_is_the_thesis_step_function() -> None:
    assert [CFG.friction_n(k + 0.5) for k in range(7)] == [0.5, 0.0, -1.0, -1.5, -1.0, 0.4, 0.0]


@pytest.mark.parametrize(
    ("case", "stage_at_t0"),
    [
        # At t = 0 the friction step is 0.5 N; the needle is straight.
        (ForceCase.I, 0.94),
        (ForceCase.II, 0.5 + 2 * 0.94),
        (ForceCase.III, 3 * (0.94 + 0.5)),
        (ForceCase.IV, 0.94 + 3 * 0.5),
    ],
)
def test_each_case_runs_and_loads_the_stage_as_stated(case: ForceCase, stage_at_t0: float) -> None:
    r = run_case(case, rig=RIG, config=CFG)
    assert r.stage_load_n[0] == pytest.approx(stage_at_t0)
    assert r.t_s[-1] == pytest.approx(16.0)
    assert np.all(np.isfinite(r.tip_m))


def test_forces_do_not_change_the_forward_motion_and_barely_bend_the_links() -> None:
    results = {c: run_case(c, rig=RIG, config=CFG) for c in ForceCase}
    ref = results[ForceCase.I]
    for r in results.values():
        assert np.allclose(r.tip_rigid_m, ref.tip_rigid_m, atol=0.0)
        assert np.max(np.abs(r.tip_m[:, 0] - r.tip_rigid_m[:, 0])) < 1e-8
        assert np.max(np.abs(r.deflection_m)) < 1e-6
    # Case I: a cutting force along the last link bends the chain only through the kink:
    # P = -F sin(theta3) normal to link 1 at the joint, so the cantilever formula
    # w(L) = P a^2 (3L - a) / (6 EI) with a = L1 gives the tip deflection.
    theta3 = ref.q[:, 2]
    ei = RIG.flexural_rigidity_nm2
    l1, ltot = RIG.geometry.link_lengths_m[0], sum(RIG.geometry.link_lengths_m)
    expected = -0.94 * np.sin(theta3) * l1**2 * (3 * ltot - l1) / (6 * ei)
    assert np.allclose(ref.deflection_m, expected, rtol=1e-6, atol=1e-16)
    assert np.max(np.abs(ref.deflection_m)) > 1e-8


def test_joint_loads_are_j_transpose_f_for_the_tip_cutting_force() -> None:
    from needle_core.kinematics import jacobian

    r = run_case(ForceCase.I, rig=RIG, config=CFG)
    for k in (0, 40, 120):
        q = r.q[k]
        phi = np.cumsum(q[1:])
        f = -0.94 * np.array([math.cos(phi[-1]), math.sin(phi[-1])])
        assert np.allclose(r.joint_load[k], jacobian(RIG.geometry.lengths_m, q).T @ f, atol=1e-12)
