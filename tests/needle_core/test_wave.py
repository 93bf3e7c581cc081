"""The travelling wave and the path of Eq 4.2 against hand numbers and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.errors import InputError
from needle_core.wave import APPENDIX_A_PRINTED, SwimPath, TravellingWave, appendix_a_joint_values


def test_appendix_a_constants_round_to_eq_7_2() -> None:
    w = TravellingWave()
    assert w.k_per_m == pytest.approx(41.89, abs=5e-3)  # Eq 7.2: sin(41.89x + 0.19t)
    assert w.w_rad_per_s == pytest.approx(0.19, abs=7e-3)


def test_appendix_a_printed_values_do_not_follow_from_eq_7_3() -> None:
    vals = appendix_a_joint_values()
    # By hand, Eq 7.3 with Eq 7.2's rounded constants: 0.19 (x + x^2) cos(41.89 x + 0.95).
    by_hand = [0.19 * (x + x * x) * math.cos(41.89 * x + 0.19 * 5.0) for x in (0.05, 0.10, 0.15)]
    np.testing.assert_allclose(vals.computed, by_hand, atol=1e-3)
    np.testing.assert_allclose(vals.computed, (-0.010286, 0.009553, 0.018817), atol=1e-6)
    assert vals.printed == APPENDIX_A_PRINTED == (0.01, 0.02, 0.03)
    assert vals.computed[0] < 0.0  # the printed 0.01 has the wrong sign
    assert abs(vals.computed[1] - 0.02) > 0.01 and abs(vals.computed[2] - 0.03) > 0.01


def test_wave_derivatives_match_finite_differences() -> None:
    w = TravellingWave(c1=0.7, c2=-1.3, wavelength_m=0.12, resolution=20.0)
    x = np.linspace(0.0, 0.2, 9)
    h = 1e-7
    np.testing.assert_allclose(w.dydt(x, 3.0), (w.y(x, 3.0 + h) - w.y(x, 3.0 - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(w.dydx(x, 3.0), (w.y(x + h, 3.0) - w.y(x - h, 3.0)) / (2 * h), atol=1e-6)


def test_path_derivatives_match_finite_differences() -> None:
    p = SwimPath(0.3, -0.8, 55.0)
    x = np.linspace(0.01, 0.25, 13)
    h = 1e-4

    def fd(f: object) -> np.ndarray:  # fourth-order central difference
        g = f  # type: ignore[assignment]
        return (-g(x + 2 * h) + 8 * g(x + h) - 8 * g(x - h) + g(x - 2 * h)) / (12 * h)  # type: ignore[operator]

    np.testing.assert_allclose(p.dy(x), fd(p.y), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(p.d2y(x), fd(p.dy), rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(p.d3y(x), fd(p.d2y), rtol=1e-6, atol=1e-4)


def test_second_derivative_is_eq_4_6_integrand() -> None:
    c1, c2, k = 0.01, -0.04, 71.0
    x = np.linspace(0.0, 0.3, 31)
    printed = (2 * c2 - k**2 * (c1 * x + c2 * x**2)) * np.sin(k * x) + 2 * k * (c1 + 2 * c2 * x) * np.cos(k * x)
    np.testing.assert_allclose(SwimPath(c1, c2, k).d2y(x), printed, atol=1e-13)


def test_curvature_of_a_near_circle_and_of_small_slopes() -> None:
    p = SwimPath(2.0, 1.0, 30.0)
    x = np.linspace(0.01, 0.2, 7)
    yp, ypp = p.dy(x), p.d2y(x)
    np.testing.assert_allclose(p.curvature(x), ypp / (1 + yp**2) ** 1.5, rtol=1e-14)
    small = SwimPath(1e-6, 0.0, 30.0)
    np.testing.assert_allclose(small.curvature(x), small.d2y(x), rtol=1e-9)
    assert p.heading_rad(0.1) == pytest.approx(math.atan(float(p.dy(0.1))), rel=1e-15)


def test_bad_wave_parameters_raise() -> None:
    with pytest.raises(InputError, match="wavelength_m"):
        TravellingWave(wavelength_m=0.0)
    with pytest.raises(InputError, match="x_m"):
        SwimPath(1.0, 1.0, 40.0).y([float("nan")])
