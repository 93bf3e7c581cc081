"""Ch 6's experiments in simulation, against the thesis's reported numbers."""

from __future__ import annotations

import math

from needle_core.experiments import THESIS_SWIM, swim_wave, targets


def test_swim_wave_recovers_the_reported_magnitudes() -> None:
    # The mechanism is calibrated to Ch 6.2.3.1's two magnitudes; re-running the
    # experiment through the simulation (with sensor noise) must recover them.
    res = {r.rotation: r for r in swim_wave(noise_sigma_m=5e-5, seed=3)}
    for rotation, (mag, _deg) in THESIS_SWIM.items():
        assert math.isclose(res[rotation].magnitude_m, mag, abs_tol=0.05e-3), rotation
    # clockwise and counter-clockwise bend to opposite sides
    assert res["clockwise"].mean_vector_m[1] * res["counter-clockwise"].mean_vector_m[1] < 0


def test_swim_wave_without_noise_is_exact_and_deterministic() -> None:
    a = swim_wave(noise_sigma_m=0.0, repetitions=2)
    b = swim_wave(noise_sigma_m=0.0, repetitions=2)
    assert a == b
    assert a[0].std_magnitude_m < 1e-12


def test_targets_run_and_are_seeded() -> None:
    a = targets(insertions=2, seed=5, rate_hz=100.0, duration_s=4.0)
    b = targets(insertions=2, seed=5, rate_hz=100.0, duration_s=4.0)
    assert [r.errors_m for r in a] == [r.errors_m for r in b]
    for r in a:
        assert len(r.errors_m) == 2
        assert all(math.isfinite(e) and e < 0.02 for e in r.errors_m)
