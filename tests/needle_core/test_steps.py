"""Exact step times: closed forms, brentq on random cubics, the scalar reference, goldens."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from needle_core.errors import TrajectoryError
from needle_core.steps import (
    ActuatorTrack,
    evaluate_track,
    hermite_coefficients,
    positions_from_schedule,
    solve_step_times,
    solve_step_times_scalar,
)

ROOT = Path(__file__).resolve().parents[2]
US = 1e-6


def _load_make_golden():
    spec = importlib.util.spec_from_file_location("make_golden", ROOT / "tools" / "make_golden.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["make_golden"] = mod
    spec.loader.exec_module(mod)
    return mod


def _eq38_closed_form(n_steps: int = 5000, t_f: float = 5.0) -> np.ndarray:
    """Crossing of n - 1/2 by 5000 (3 tau^2 - 2 tau^3): tau = 1/2 + cos(acos(1 - 2c)/3 - 2 pi/3)."""
    c = (np.arange(1, n_steps + 1) - 0.5) / n_steps
    return t_f * (0.5 + np.cos(np.arccos(1.0 - 2.0 * c) / 3.0 - 2.0 * np.pi / 3.0))


def test_constant_velocity_steps_at_half_step_boundaries() -> None:
    # p(t) = 0.2 + 1000 t on [0, 1]: crossing n + 0.5 at (n + 0.3) / 1000.
    tr = ActuatorTrack(np.array([0.0, 1.0]), np.array([0.2, 1000.2]), np.array([1000.0, 1000.0]))
    s = solve_step_times(tr)
    expected = (np.arange(0, 1000) + 0.3) / 1000.0
    assert s.start_position_steps == 0 and s.end_position_steps == 1000
    assert np.all(s.directions == 1)
    np.testing.assert_allclose(s.times_s, expected, atol=1e-9, rtol=0)


def test_constant_acceleration_matches_quadratic_roots() -> None:
    # Knots of p = 3 + 200 t^2 (a Hermite of a quadratic is exact): v(0) = 0, v(2) = 800.
    tr = ActuatorTrack(np.array([0.0, 2.0]), np.array([3.0, 803.0]), np.array([0.0, 800.0]))
    s = solve_step_times(tr)
    b = 3.5 + np.arange(800)
    np.testing.assert_allclose(s.times_s, np.sqrt((b - 3.0) / 200.0), atol=1e-9, rtol=0)


def test_backward_motion_and_negative_positions() -> None:
    tr = ActuatorTrack(np.array([0.0, 1.0]), np.array([0.0, -10.0]), np.array([-10.0, -10.0]))
    s = solve_step_times(tr)
    assert s.end_position_steps == -10 and np.all(s.directions == -1)
    np.testing.assert_allclose(s.times_s, (np.arange(10) + 0.5) / 10.0, atol=1e-9, rtol=0)


def test_eq38_gives_5000_steps_at_the_closed_form_times() -> None:
    tr = ActuatorTrack(np.array([0.0, 5.0]), np.array([0.0, 5000.0]), np.zeros(2))
    s = solve_step_times(tr)
    assert s.times_s.shape == (5000,) and s.end_position_steps == 5000 and np.all(s.directions == 1)
    assert np.max(np.abs(s.times_s - _eq38_closed_form())) < 1e-9


def test_turnaround_between_boundaries_emits_nothing() -> None:
    # Up from 0 to 0.4 and back: never crosses 0.5.
    tr = ActuatorTrack(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.4, 0.0]), np.zeros(3))
    s = solve_step_times(tr)
    assert s.times_s.size == 0 and s.end_position_steps == 0


def test_turnaround_past_a_boundary_steps_out_and_back() -> None:
    # One cubic 0 -> peak -> 0 via velocities: p = 12 t^2 (1 - t) ... peak 16/9 at t = 2/3.
    tr = ActuatorTrack(np.array([0.0, 1.0]), np.array([0.0, 0.0]), np.array([0.0, -12.0]))
    co = hermite_coefficients(tr)[0]
    assert co[2] == pytest.approx(12.0) and co[3] == pytest.approx(-12.0)
    s = solve_step_times(tr)
    assert list(s.directions) == [1, 1, -1, -1] and s.end_position_steps == 0
    f = lambda t, b: 12.0 * t * t * (1.0 - t) - b  # noqa: E731
    expected = [brentq(f, 0.0, 2 / 3, args=(0.5,)), brentq(f, 0.0, 2 / 3, args=(1.5,)),
                brentq(f, 2 / 3, 1.0, args=(1.5,)), brentq(f, 2 / 3, 1.0, args=(0.5,))]
    np.testing.assert_allclose(s.times_s, expected, atol=1e-9, rtol=0)


def test_touching_a_boundary_does_not_step() -> None:
    # Rest exactly on 0.5 then back: the position never exceeds the boundary.
    tr = ActuatorTrack(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.5, 0.0]), np.zeros(3))
    s = solve_step_times(tr)
    assert s.times_s.size == 0


def test_random_cubics_against_brentq() -> None:
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.02, 0.2, 60))
    tr = ActuatorTrack(t, rng.normal(0.0, 40.0, 60), rng.normal(0.0, 800.0, 60))
    s = solve_step_times(tr)
    co = hermite_coefficients(tr)
    seg = np.searchsorted(t, s.times_s, side="right") - 1
    errs = []
    for k in range(s.times_s.size):
        i = min(int(seg[k]), t.size - 2)
        a, b, c, d = co[i]
        # The boundary this step crossed, from the position before it.
        before = s.start_position_steps + int(np.sum(s.directions[:k]))
        target = before + 0.5 * s.directions[k]
        f = lambda u: a + u * (b + u * (c + u * d)) - target  # noqa: E731
        u = s.times_s[k] - t[i]
        lo, hi = max(0.0, u - 1e-4), min(t[i + 1] - t[i], u + 1e-4)
        errs.append(abs(t[i] + brentq(f, lo, hi, xtol=1e-14) - s.times_s[k]))
    assert s.times_s.size > 1000
    assert max(errs) < 1e-9


def test_vectorised_matches_scalar_reference() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.01, 0.1, 150))
    tr = ActuatorTrack(t, rng.normal(0.0, 30.0, 150), rng.normal(0.0, 1500.0, 150))
    a, b = solve_step_times(tr), solve_step_times_scalar(tr)
    assert a.times_s.shape == b.times_s.shape
    assert np.array_equal(a.directions, b.directions)
    assert a.end_position_steps == b.end_position_steps
    assert np.max(np.abs(a.times_s - b.times_s)) < 1e-9


def test_many_blocks_and_large_positions() -> None:
    # 200 000 steps far from zero (crosses the solver's block size several times).
    tr = ActuatorTrack(np.array([0.0, 1.0]), np.array([1e6, 1e6 + 2e5]), np.array([2e5, 2e5]))
    s = solve_step_times(tr)
    assert s.times_s.size == 200_000
    np.testing.assert_allclose(s.times_s, (np.arange(200_000) + 0.5) / 2e5, atol=1e-9, rtol=0)


def test_round_trip_pulses_back_to_positions_within_one_step() -> None:
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 3.0, 40)
    tr = ActuatorTrack(t, 200.0 * np.sin(3.0 * t) + rng.normal(0, 5, 40), 600.0 * np.cos(3.0 * t))
    s = solve_step_times(tr)
    samples = np.linspace(0.0, 3.0, 20001)
    motor = positions_from_schedule(s, samples)
    assert np.max(np.abs(motor - evaluate_track(tr, samples))) <= 0.5 + 1e-6
    assert s.end_position_steps == s.start_position_steps + int(np.sum(s.directions))


def test_start_position_must_be_within_half_a_step() -> None:
    tr = ActuatorTrack(np.array([0.0, 1.0]), np.array([0.0, 5.0]), np.zeros(2))
    assert solve_step_times(tr, start_position_steps=0).end_position_steps == 5
    with pytest.raises(TrajectoryError, match="start_position_steps: got 2"):
        solve_step_times(tr, start_position_steps=2)


@pytest.mark.parametrize(
    ("t", "p", "v", "text"),
    [
        ([0.0], [0.0], [0.0], "need at least 2"),
        ([0.0, 0.0], [0.0, 1.0], [0.0, 0.0], "strictly increasing"),
        ([0.0, 1.0], [0.0, math.nan], [0.0, 0.0], r"pos_steps\[1\]"),
        ([0.0, 1.0], [0.0, 1.0], [0.0], "vel_steps_per_s: got 1 values"),
    ],
)
def test_track_validation(t, p, v, text) -> None:
    with pytest.raises(TrajectoryError, match=text):
        ActuatorTrack(np.array(t), np.array(p), np.array(v))


def test_golden_eq38_stage_file_matches_within_1us_and_closed_form() -> None:
    mg = _load_make_golden()
    times, dirs = mg.read_golden(ROOT / "tests" / "fixtures" / "golden" / "eq38_stage.txt")
    assert times.shape == (5000,) and np.all(dirs == 1)
    assert np.max(np.abs(times - _eq38_closed_form())) < US
    now = mg.eq38_stage()
    assert np.max(np.abs(now.times_s - times)) < US


def test_golden_swim_sweep_matches() -> None:
    mg = _load_make_golden()
    times, dirs = mg.read_golden(ROOT / "tests" / "fixtures" / "golden" / "swim_sweep.txt")
    now = mg.swim_sweep()
    assert np.array_equal(now.directions, dirs)
    assert np.max(np.abs(now.times_s - times)) < US
    # Out, back through zero and home: as many steps each way.
    assert int(np.sum(dirs == 1)) == int(np.sum(dirs == -1)) > 10


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    k=st.integers(2, 12),
    scale=st.floats(0.5, 200.0),
)
def test_property_vectorised_equals_scalar_and_round_trips(seed: int, k: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.5, k))
    # Some knots exactly on half-step boundaries and some at rest, to hit the edge cases.
    p = np.round(rng.normal(0.0, scale, k) * 2.0) / 2.0
    v = rng.normal(0.0, 4.0 * scale, k) * (rng.uniform(size=k) > 0.3)
    tr = ActuatorTrack(t, p, v)
    a, b = solve_step_times(tr), solve_step_times_scalar(tr)
    assert a.times_s.shape == b.times_s.shape and np.array_equal(a.directions, b.directions)
    if a.times_s.size:
        assert np.max(np.abs(a.times_s - b.times_s)) < 1e-6
        assert np.all(np.diff(a.times_s) >= 0.0)
    samples = np.linspace(t[0], t[-1], 2001)
    assert np.max(np.abs(positions_from_schedule(a, samples) - evaluate_track(tr, samples))) <= 0.5 + 1e-6


def test_arriving_at_rest_on_a_boundary_does_not_step() -> None:
    # Found by the property test: the derivative's root at the last knot rounds to just
    # inside the segment; the path only reaches -14.5 (at rest), so no step to -15.
    tr = ActuatorTrack(
        np.array([0.30517375, 0.64539977, 1.1309115]),
        np.array([42.0, 25.5, -14.5]),
        np.array([-26.31874938, -152.58169068, -0.0]),
    )
    a, b = solve_step_times(tr), solve_step_times_scalar(tr)
    assert a.end_position_steps == b.end_position_steps == -14
    assert a.times_s.size == 56 and np.all(a.directions == -1)
