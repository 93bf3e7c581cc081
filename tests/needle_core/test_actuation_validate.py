"""needle_core.actuation_validate: the segment peaks against dense sampling, and the one-pass
limit check against the joint-by-joint one that words the message."""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.actuation_validate import _limit_problem, _limits, segment_extremes, segment_peaks
from needle_core.errors import LimitError
from needle_core.profiles import load_profile

PROTO = load_profile("prototype")


def _random_track(rng: np.random.Generator, k: int, n: int) -> tuple[np.ndarray, ...]:
    t = np.concatenate(([0.0], np.cumsum(rng.uniform(0.01, 0.5, k - 1))))
    return t, rng.normal(size=(k, n)), rng.normal(scale=3.0, size=(k, n))


def _dense(t: np.ndarray, p: np.ndarray, v: np.ndarray, m: int = 4001) -> tuple[np.ndarray, ...]:
    """Position, speed and |acceleration| of the cubic Hermite sampled m times per segment."""
    pos, spd, acc = [], [], []
    for i in range(t.shape[0] - 1):
        h = t[i + 1] - t[i]
        s = np.linspace(0.0, 1.0, m)[:, None]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        p0, p1, v0, v1 = p[i], p[i + 1], v[i] * h, v[i + 1] * h
        pos.append(h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1)
        spd.append(np.abs(d00 * p0 + d10 * v0 + d01 * p1 + d11 * v1) / h)
        acc.append(np.abs(e00 * p0 + e10 * v0 + e01 * p1 + e11 * v1) / h**2)
    return np.vstack(pos), np.vstack(spd), np.vstack(acc)


@pytest.mark.parametrize("seed", range(6))
def test_segment_peaks_match_dense_sampling_of_the_cubics(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t, p, v = _random_track(rng, 9, 3)
    pmin, pmax, speed, accel = segment_peaks(t, p, v)
    pos, spd, acc = _dense(t, p, v)
    # Sampling finds each extreme to within the sampling step's second-order error.
    np.testing.assert_allclose(pmin, pos.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(pmax, pos.max(axis=0), atol=1e-6)
    np.testing.assert_allclose(speed, spd.max(axis=0), rtol=1e-5)
    np.testing.assert_allclose(accel, acc.max(axis=0), rtol=1e-9)  # linear within a segment: at an end
    assert np.all(pmin <= pos.min(axis=0) + 1e-12) and np.all(pmax >= pos.max(axis=0) - 1e-12)
    ext = segment_extremes(t, p, v)  # the per-segment form reduces to the same
    np.testing.assert_array_equal(pmin, ext["pos_min"].min(axis=0))
    np.testing.assert_array_equal(speed, ext["speed"].max(axis=0))


def test_the_one_pass_check_refuses_exactly_what_the_joint_by_joint_one_refuses() -> None:
    lo, hi, vmax, amax = PROTO.limits.as_arrays()
    rng = np.random.default_rng(7)
    n = len(PROTO.joint_names)
    refused = 0
    for case in range(400):
        k = int(rng.integers(2, 12))
        t = np.concatenate(([0.0], np.cumsum(rng.uniform(0.05, 1.0, k - 1))))
        # Positions and velocities around the limits: some cases inside every one, some just out.
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        pos = mid + half * rng.uniform(-1.02, 1.02, size=(k, n))
        vel = vmax * rng.uniform(-0.6, 0.6, size=(k, n)) * rng.choice([0.01, 0.3, 1.0])
        acc = None if case % 2 else amax * rng.uniform(-1.01, 1.01, size=(k, n))
        for rates in (True, False):
            def words(check) -> str:
                try:
                    check(t, pos, vel, acc, PROTO, check_rates=rates)
                except LimitError as exc:
                    return str(exc)
                return ""
            fast, slow = words(_limits), words(_limit_problem)
            assert fast == slow, (case, rates)
            refused += bool(slow)
    assert 100 < refused < 700  # both kinds of case were met
