"""The swim motor's play as the closed loop follows it (needle_core.planning.play)."""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.mechanism import BacklashState, apply_backlash
from needle_core.planning.play import ObservedPlay, carry, engaging_motor_angle


def test_carry_is_the_mechanisms_play_operator() -> None:
    # Against mechanism.apply_backlash (the play hardware_sim drives the links through), on
    # monotonic paths (the shortcut) and on paths that turn back.
    rng = np.random.default_rng(7)
    for _ in range(3000):
        half = float(rng.uniform(0.0, 0.5))
        y0 = float(rng.uniform(-1.0, 1.0))
        n = int(rng.integers(1, 9))
        if rng.random() < 0.5:
            path = float(rng.uniform(-1, 1)) + np.cumsum(rng.uniform(0.0, 0.3, n)) * (1 if rng.random() < 0.5 else -1)
        else:
            path = rng.uniform(-1.0, 1.0, n)
        out, _ = apply_backlash(path, state=BacklashState(2.0 * half, y0, float(path[0])))
        assert carry(y0, path, half) == pytest.approx(float(out[-1]), abs=1e-12)
    assert carry(0.3, np.array([]), 0.2) == 0.3


@pytest.mark.parametrize(("goal", "motor", "links", "expected"), [
    (0.50, 0.45, 0.10, 0.85),   # pushing up, goal ahead: half the play beyond it
    (0.08, 0.45, 0.10, 0.45),   # up, goal behind by less than the dead band: the links stay
    (-0.20, 0.45, 0.10, -0.55),  # up, goal well behind: turn back, half the play below it
    (-0.50, -0.45, -0.10, -0.85),  # the same, pushing down
    (-0.08, -0.45, -0.10, -0.45),
    (0.20, -0.45, -0.10, 0.55),
    (0.10, 0.10, 0.10, 0.45),   # centred (start): counted as pushing up
])
def test_engaging_motor_angle(goal: float, motor: float, links: float, expected: float) -> None:
    got = engaging_motor_angle(goal, motor_rad=motor, output_rad=links, half_rad=0.35, reverse_deadband_rad=0.05)
    assert got == pytest.approx(expected, abs=1e-12)
    # Through the play, the links end at the goal (or stay, inside the dead band).
    end = carry(links, np.array([motor, got]), 0.35)
    assert end == pytest.approx(goal if abs(expected - motor) > 1e-12 else links, abs=1e-12)


def test_observed_play_counts_only_gaps_beyond_the_step_and_caps_them() -> None:
    play = ObservedPlay(max_half_rad=0.7, min_half_rad=0.06)
    play.observe(motor_rad=0.03, links_rad=0.0)  # the counts' own rounding
    assert play.half_rad == 0.0
    play.observe(motor_rad=0.4, links_rad=0.1)
    assert play.half_rad == pytest.approx(0.3)
    play.observe(motor_rad=0.2, links_rad=0.1)  # a smaller gap does not shrink what was seen
    assert play.half_rad == pytest.approx(0.3)
    play.observe(motor_rad=5.0, links_rad=0.0)  # a glitch: capped
    assert play.half_rad == pytest.approx(0.7)
    with pytest.raises(ValueError, match="max_half_rad"):
        ObservedPlay(max_half_rad=float("nan"), min_half_rad=0.0)
