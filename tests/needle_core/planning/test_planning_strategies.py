"""Strategies: path shapes, via-points, Hermite knots, bending energy against closed forms."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from needle_core.energy import bending_energy_true_curvature
from needle_core.kinematics import tip_position
from needle_core.planning import Planner, PlannerConfig, PlanRequest, path_bending_energy
from needle_core.planning.strategies import joint_hermite, min_energy_path, straight_path, wave_path
from needle_core.trajectory import HermiteTrajectory, rest_to_rest

PROTO = Planner(config=PlannerConfig(profile="prototype"))
START = np.array([0.2, 0.0])
TARGET = np.array([0.22, 0.002])


def test_core_does_not_import_rclpy() -> None:
    code = "import sys, needle_core.planning.closed_loop, needle_core.planning.plan; print('rclpy' in sys.modules)"
    src = str(Path(__file__).resolve().parents[3] / "src")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": src})
    assert out.stdout.strip() == "False"


def test_arc_energy_is_ei_length_over_twice_radius_squared() -> None:
    radius, ei = 0.5, 138.0
    ang = np.linspace(0.0, 0.2, 5001)
    arc = radius * np.column_stack((np.sin(ang), 1.0 - np.cos(ang)))
    # U = EI/2 * kappa^2 * length = EI/2 * (1/R)^2 * R * 0.2
    assert path_bending_energy(arc, ei_nm2=ei) == pytest.approx(0.5 * ei * 0.2 / radius, rel=1e-3)
    assert path_bending_energy(np.column_stack((np.linspace(0, 1, 50), np.linspace(0, 2, 50))), ei_nm2=ei) == pytest.approx(0.0, abs=1e-9)


def test_wave_path_is_eq_3_5_shape_through_the_target() -> None:
    pts, path = wave_path(START, TARGET)
    k = 2.0 * math.pi / 0.15
    assert path.k == pytest.approx(k)
    assert path.c1 == pytest.approx(path.c2)  # Eq 3.5: c1 = c2 (both 1 before scaling)
    x = np.linspace(0.001, 0.02, 7)
    p = pts(x / 0.02)
    np.testing.assert_allclose(p[:, 0], START[0] + x, atol=1e-15)
    np.testing.assert_allclose(p[:, 1], path.c1 * (x + x * x) * np.sin(k * x), atol=1e-15)
    np.testing.assert_allclose(pts(np.array([1.0]))[0], TARGET, atol=1e-15)


def test_wave_rejects_a_target_not_ahead() -> None:
    r = PROTO.plan(PlanRequest(target_x_m=0.2, target_y_m=0.001, strategy="wave", duration_s=2.0))
    assert not r.success and r.message.startswith("target.x: got 0.2, strategy wave follows y(x) forward")


@pytest.mark.parametrize("strategy", ["spline", "wave", "min_energy"])
def test_tip_passes_every_via_point(strategy: str) -> None:
    r = PROTO.plan(PlanRequest(target_x_m=TARGET[0], target_y_m=TARGET[1], duration_s=2.0, strategy=strategy))
    assert r.success, r.message
    p = r.planned
    n_via = PROTO.config.n_via
    u = np.linspace(0.0, 1.0, n_via + 1)
    if strategy == "spline":
        path = straight_path(START, TARGET)
    elif strategy == "wave":
        path, _ = wave_path(START, TARGET)
    else:
        path, _ = min_energy_path(START, TARGET, ei_nm2=PROTO.profile.flexural_rigidity_nm2,
                                  link_lengths_m=PROTO.profile.geometry.link_lengths_m)
    want = path(u * u * (3.0 - 2.0 * u))
    a = p.actuator.sample(u * 2.0)
    q, _ = PROTO.actuation.to_joints(a.q, a.qd)
    got = tip_position(PROTO.profile.geometry.lengths_m, q)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_wave_energy_matches_eq_4_6_true_curvature() -> None:
    r = PROTO.plan(PlanRequest(target_x_m=TARGET[0], target_y_m=TARGET[1], duration_s=2.0, strategy="wave"))
    _, path = wave_path(START, TARGET)
    exact = bending_energy_true_curvature(c1=path.c1, c2=path.c2, k=path.k, depth_m=0.02,
                                          ei_nm2=PROTO.profile.flexural_rigidity_nm2)
    assert r.planned.bending_energy_j == pytest.approx(exact, rel=0.03)


def test_min_energy_costs_less_than_the_wave() -> None:
    e = {}
    for s in ("wave", "min_energy"):
        r = PROTO.plan(PlanRequest(target_x_m=TARGET[0], target_y_m=TARGET[1], duration_s=2.0, strategy=s))
        e[s] = r.planned.bending_energy_j
    assert e["min_energy"] < e["wave"]


def test_joint_hermite_finite_differences_match_velocities() -> None:
    act = rest_to_rest(q0=[0.0, 0.0], qf=[0.02, 0.9], tf_s=1.5)
    j = joint_hermite(PROTO.actuation, act, t0_s=0.0, tf_s=1.5)
    h = 1e-6
    t = j.knot_t_s[1:-1]
    fd = (j.sample(t + h).q - j.sample(t - h).q) / (2 * h)
    np.testing.assert_allclose(j.knot_qd[1:-1], fd, atol=1e-7)


def test_subdivision_is_linspace_per_segment() -> None:
    from needle_core.planning.strategies import _subdivide

    rng = np.random.default_rng(7)
    for _ in range(20):
        edges = np.concatenate(([rng.uniform(0.0, 9.0)], rng.uniform(0.001, 0.9, rng.integers(1, 6)))).cumsum()
        widths = np.diff(edges)
        m = rng.integers(1, 40, widths.size)
        # The knots joint_hermite used before it was vectorised: numpy's linspace on each segment.
        want = np.concatenate([np.linspace(a, a + w, k + 1)[:-1] for a, w, k in zip(edges[:-1], widths, m)] + [edges[-1:]])
        np.testing.assert_array_equal(_subdivide(edges, widths, m), want)


def test_coupled_joint_hermite_knots_hold_the_mechanism_and_the_tolerance() -> None:
    from needle_core.planning.strategies import HERMITE_TOL
    from needle_core.planning.splicing import blend

    act = rest_to_rest(q0=np.array([0.2, 0.0]), qf=np.array([0.22, 0.6]), tf_s=3.0)
    b = blend(HermiteTrajectory.from_samples(act, np.linspace(0.0, 3.0, 7)), t_splice_s=0.7, t_end_s=2.4,
              delta=np.array([0.001, -0.05]))
    joints = joint_hermite(PROTO.actuation, b, t0_s=0.7, tf_s=b.tf_s)
    t = joints.knot_t_s + 0.7
    s = b.sample(t)
    mech = PROTO.actuation.mechanism  # type: ignore[attr-defined]
    # Knots: the closed-form mechanism map theta_j = ratio_j G atan((r/a) sin(phi)) of the actuator samples.
    k = mech.crank_radius_m / mech.moment_arm_m
    base = mech.calibration_gain * np.arctan(k * np.sin(s.q[:, 1]))
    dbase = mech.calibration_gain * k * np.cos(s.q[:, 1]) / (1.0 + (k * np.sin(s.q[:, 1])) ** 2) * s.qd[:, 1]
    ratios = np.asarray(mech.joint_ratios)
    np.testing.assert_allclose(joints.knot_q[:, 1:], base[:, None] * ratios, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(joints.knot_qd[:, 1:], dbase[:, None] * ratios, rtol=1e-12, atol=1e-15)
    # Between the knots the rebuild stays within HERMITE_TOL of the mechanism (dense check).
    dense = np.linspace(0.0, joints.tf_s, 4001)
    sd = b.sample(dense + 0.7)
    exact = mech.calibration_gain * np.arctan(k * np.sin(sd.q[:, 1]))[:, None] * ratios
    assert np.max(np.abs(joints.sample(dense).q[:, 1:] - exact)) <= 1.5 * HERMITE_TOL
