"""Errata of the thesis's text that the profiles decide (docs/thesis-errata.md, 'Foundation')."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from needle_core.kinematics import forward_kinematics
from needle_core.profiles import load_profile


def test_stage_thrust_from_torque_lead_and_efficiency() -> None:
    # Table 6.1's "Possible Thrust 0.53N" is the order of a PK26x holding torque
    # (N m). Through a 2 mm lead (10 um per 1.8 deg full step) at efficiency eta
    # the stage pushes F = 2 pi eta T / lead.
    p = load_profile("prototype")
    assert math.isclose(p.stage.lead_m, 200 * p.stage.units_per_full_step)
    expected = 2 * math.pi * 0.3 * 0.53 / 0.002
    assert math.isclose(p.stage.thrust_n, expected, rel_tol=1e-12)
    assert p.stage.thrust_n > 100 * 0.94  # the default rig does not stall on the 0.94 N cutting force


def test_thesis_literal_thrust_stalls_on_the_cutting_force() -> None:
    p = load_profile("prototype")
    literal = dataclasses.replace(p.stage, thrust_model="thesis_literal")
    assert literal.thrust_n == 0.53
    assert literal.thrust_n < 0.94  # Ch 5.3's post-puncture cutting force


def test_link_lengths_per_link_not_l_over_n() -> None:
    # Eq 3.3-3.4 write l/n for every link; Eq 3.10 writes L per link. They agree
    # only for equal links: with unequal links the per-link form is the physics.
    lengths = np.array([0.05, 0.02, 0.08])
    q = np.array([0.0, 0.3, -0.2])
    tip = forward_kinematics(lengths, q).tip
    per_link = (lengths[0] + 0.02 * math.cos(0.3) + 0.08 * math.cos(0.1), 0.02 * math.sin(0.3) + 0.08 * math.sin(0.1))
    assert math.isclose(tip.x_m, per_link[0], abs_tol=1e-15) and math.isclose(tip.y_m, per_link[1], abs_tol=1e-15)
    l_over_n = lengths.sum() / 3
    eq34 = (l_over_n * (1 + math.cos(0.3) + math.cos(0.1)), l_over_n * (math.sin(0.3) + math.sin(0.1)))
    assert abs(eq34[1] - tip.y_m) > 1e-3
    equal = np.full(3, l_over_n)
    tip_eq = forward_kinematics(equal, q).tip
    assert math.isclose(tip_eq.x_m, eq34[0], abs_tol=1e-15) and math.isclose(tip_eq.y_m, eq34[1], abs_tol=1e-15)


def test_prototype_section_and_density_are_si() -> None:
    # "7cm x 15cm" and "2.7 kg/mm^3" would make a 20 cm needle weigh 5670 tonnes.
    p = load_profile("prototype")
    assert p.geometry.section_width_m == 0.015 and p.geometry.section_thickness_m == 0.007
    assert p.material.density_kg_per_m3 == 2700.0
    total = float(p.link_masses_kg.sum())
    assert math.isclose(total, 0.20 * 0.015 * 0.007 * 2700.0, rel_tol=1e-9)  # 56.7 g
    absurd = 0.20 * 0.07 * 0.15 * 2.7 / 1e-9
    assert math.isclose(absurd, 5.67e6, rel_tol=1e-9)
