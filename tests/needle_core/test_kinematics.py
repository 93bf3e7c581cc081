"""Forward kinematics and the analytic Jacobian against Eq 3.10 by hand and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.errors import InputError
from needle_core.kinematics import check_q, forward_kinematics, jacobian, tip_position
from needle_core.profiles import load_profile

L = 0.05  # thesis4: every link 0.05 m (Eq 3.10)
Q_EQ38 = (0.05, 0.01, 0.02, 0.03)  # Eq 3.8 endpoint q(t_f)


def _eq310(x: float, t2: float, t3: float, t4: float) -> tuple[float, float]:
    """Eq 3.10 as printed: x_p = x + L(C234 + C23 + C2 + 1), y_p = L(S234 + S23 + S2)."""
    xp = x + L * (math.cos(t2 + t3 + t4) + math.cos(t2 + t3) + math.cos(t2) + 1.0)
    yp = L * (math.sin(t2 + t3 + t4) + math.sin(t2 + t3) + math.sin(t2))
    return xp, yp


def test_fk_matches_eq_3_10_at_the_eq_3_8_endpoint() -> None:
    p = load_profile("thesis4")
    fk = forward_kinematics(p.geometry.lengths_m, Q_EQ38)
    xp, yp = _eq310(*Q_EQ38)
    assert fk.tip.x_m == pytest.approx(xp, abs=1e-15)
    assert fk.tip.y_m == pytest.approx(yp, abs=1e-15)
    # The same point worked out by hand from the Taylor series (angles 0.01, 0.03, 0.06):
    # sum cos = 3 - (0.0001 + 0.0009 + 0.0036)/2 + (1e-8 + 8.1e-7 + 1.296e-5)/24 = 2.9977005741
    assert fk.tip.x_m == pytest.approx(0.05 + 0.05 * (1 + 2.9977005741), abs=1e-12)
    # sum sin = 0.1 - (1e-6 + 2.7e-5 + 2.16e-4)/6 + (1e-10 + 2.43e-8 + 7.776e-7)/120 = 0.09995934002
    assert fk.tip.y_m == pytest.approx(0.05 * 0.09995934002, abs=1e-12)
    assert fk.tip.heading_rad == pytest.approx(0.06, abs=1e-15)


def test_fk_at_zero_is_a_straight_needle_of_total_length() -> None:
    for name in ("thesis4", "prototype"):
        p = load_profile(name)
        lengths = p.geometry.lengths_m
        fk = forward_kinematics(lengths, np.zeros(p.n_joints))
        assert fk.tip == pytest.approx((float(np.sum(lengths)), 0.0, 0.0), abs=1e-15)
    assert float(np.sum(load_profile("prototype").geometry.lengths_m)) == pytest.approx(0.20, abs=1e-12)


def test_fk_joints_and_centres_by_hand() -> None:
    q = Q_EQ38
    p = load_profile("thesis4")
    fk = forward_kinematics(p.geometry.lengths_m, q)
    x = q[0]
    a1, a2, a3 = q[1], q[1] + q[2], q[1] + q[2] + q[3]
    j1 = (x + L, 0.0)
    j2 = (j1[0] + L * math.cos(a1), L * math.sin(a1))
    j3 = (j2[0] + L * math.cos(a2), j2[1] + L * math.sin(a2))
    tip = (j3[0] + L * math.cos(a3), j3[1] + L * math.sin(a3))
    expect_joints = np.array([(x, 0.0), j1, j2, j3, tip])
    np.testing.assert_allclose(fk.joints_m, expect_joints, atol=1e-15)
    # Eq 3.23: centres of mass at the middle of each link, the carrier's at x + L/2.
    expect_centres = np.array(
        [
            (x + L / 2, 0.0),
            (x + L + L / 2 * math.cos(a1), L / 2 * math.sin(a1)),
            (j2[0] + L / 2 * math.cos(a2), j2[1] + L / 2 * math.sin(a2)),
            (j3[0] + L / 2 * math.cos(a3), j3[1] + L / 2 * math.sin(a3)),
        ]
    )
    np.testing.assert_allclose(fk.centres_m, expect_centres, atol=1e-15)
    assert fk.joints_m.shape == (p.n_joints + 1, 2)
    assert fk.centres_m.shape == (p.n_joints, 2)


def test_tip_position_batch_agrees_with_fk() -> None:
    p = load_profile("thesis4")
    rng = np.random.default_rng(3)
    qs = rng.uniform(-1.0, 1.0, size=(20, p.n_joints))
    tips = tip_position(p.geometry.lengths_m, qs)
    for q, t in zip(qs, tips):
        fk = forward_kinematics(p.geometry.lengths_m, q)
        assert t == pytest.approx((fk.tip.x_m, fk.tip.y_m), abs=1e-15)


@pytest.mark.parametrize("name", ["thesis4", "prototype"])
def test_jacobian_matches_central_differences(name: str) -> None:
    p = load_profile(name)
    lengths = p.geometry.lengths_m
    rng = np.random.default_rng(11)
    h = 1e-6
    for _ in range(25):
        q = rng.uniform(-np.pi, np.pi, size=p.n_joints)
        jac = jacobian(lengths, q)
        fd = np.empty_like(jac)
        for k in range(p.n_joints):
            e = np.zeros(p.n_joints)
            e[k] = h
            fd[:, k] = (tip_position(lengths, q + e) - tip_position(lengths, q - e)) / (2 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-10)


def test_eq_3_13_erratum_second_row_starts_with_zero() -> None:
    """Eq 3.13 prints five entries in the second row for four joints; the first must be 0."""
    p = load_profile("thesis4")
    q = np.array(Q_EQ38)
    jac = jacobian(p.geometry.lengths_m, q)
    assert jac.shape == (2, 4)
    assert jac[1, 0] == 0.0  # y_p does not depend on x
    assert jac[0, 0] == 1.0
    # The printed entries with the spurious fifth dropped, in thesis naming.
    s2, s23, s234 = math.sin(q[1]), math.sin(q[1] + q[2]), math.sin(q[1] + q[2] + q[3])
    c2, c23, c234 = math.cos(q[1]), math.cos(q[1] + q[2]), math.cos(q[1] + q[2] + q[3])
    row0 = [1.0, -L * (s234 + s23 + s2), -L * (s234 + s23), -L * s234]
    row1 = [0.0, L * (c234 + c23 + c2), L * (c234 + c23), L * c234]
    np.testing.assert_allclose(jac, [row0, row1], atol=1e-16)
    # The printed row 1 as it stands, [0, L(C234+C23+C2), L(C234+C23+C2), L(C234+C23), L C234],
    # repeats its second entry; its third entry is not dy/dtheta3.
    assert abs(L * (c234 + c23 + c2) - jac[1, 2]) > 1e-3


def test_check_q_rejects_wrong_length_and_nan_with_plain_numbers() -> None:
    with pytest.raises(InputError, match=r"q: got \[0.0, 0.1\], expected 4 values"):
        check_q([0.0, 0.1], 4)
    with pytest.raises(InputError, match="finite"):
        check_q([0.0, float("nan"), 0.0, 0.0], 4)
    with pytest.raises(InputError, match="numbers"):
        check_q(["a", "b"], 2)


def test_tip_position_of_one_configuration_is_the_batchs_row() -> None:
    lengths = load_profile("prototype").geometry.lengths_m
    rng = np.random.default_rng(7)
    batch = np.column_stack((rng.uniform(0.0, 0.05, 50), rng.uniform(-0.6, 0.6, (50, lengths.size - 1))))
    rows = tip_position(lengths, batch)
    for q, want in zip(batch, rows):
        np.testing.assert_allclose(tip_position(lengths, q), want, rtol=0.0, atol=1e-15)
