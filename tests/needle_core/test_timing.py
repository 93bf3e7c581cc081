"""Timing rules on arrays of step times: each rule at, below and above its limit."""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.errors import TimingError
from needle_core.profiles import TimingRules, load_profile
from needle_core.steps import StepSchedule
from needle_core.timing import ViolationKind, check_schedule, check_steps, raise_on_violation

# L297 row of LinuxCNC's table: 0.5 us pulse and space, 1 us setup, 4 us hold.
L297 = TimingRules(5e-7, 5e-7, 1e-6, 4e-6, "L297 test")
PW = 5e-7


def kinds(v) -> list[str]:
    return [x.kind.value for x in v]


def test_profiles_carry_the_l297_and_unknown_drive_rules() -> None:
    p = load_profile("prototype")
    assert (p.swim.timing.min_pulse_width_s, p.swim.timing.dir_setup_s, p.swim.timing.dir_hold_s) == (5e-7, 1e-6, 4e-6)
    assert p.stage.timing.min_pulse_width_s == 2e-5


def test_clean_train_passes() -> None:
    t = np.arange(10) * 1e-3
    assert check_steps(t, np.ones(10, dtype=np.int8), L297, pulse_width_s=PW) == []


def test_pulse_too_short_reported_once() -> None:
    v = check_steps([0.0, 1e-3], [1, 1], L297, pulse_width_s=4e-7)
    assert kinds(v) == ["pulse_too_short"] and v[0].limit_s == 5e-7 and v[0].value_s == 4e-7


def test_step_spacing_is_pulse_width_plus_space() -> None:
    # Gap of exactly 1.0 us = 0.5 + 0.5 passes; 0.99 us fails at index 1.
    assert check_steps([0.0, 1.0e-6], [1, 1], L297, pulse_width_s=PW) == []
    v = check_steps([0.0, 0.99e-6, 1.0], [1, 1, 1], L297, pulse_width_s=PW)
    assert kinds(v) == ["steps_too_close"]
    assert v[0].index == 1 and v[0].value_s == pytest.approx(0.99e-6) and v[0].limit_s == pytest.approx(1e-6)


def test_direction_change_midpoint_rule() -> None:
    # Low gap g = dt - pw, DIR switched at g/2: hold needs g/2 >= 4 us, setup g/2 >= 1 us.
    ok = 0.5e-6 + 8.0e-6
    assert check_steps([0.0, ok], [1, -1], L297, pulse_width_s=PW) == []
    v = check_steps([0.0, 0.5e-6 + 7.0e-6], [1, -1], L297, pulse_width_s=PW)
    assert kinds(v) == ["dir_hold"] and v[0].value_s == pytest.approx(3.5e-6)
    v = check_steps([0.0, 0.5e-6 + 1.0e-6], [1, -1], L297, pulse_width_s=PW)
    assert kinds(v) == ["dir_hold", "dir_setup"] and v[1].value_s == pytest.approx(0.5e-6)


def test_same_spacing_without_reversal_is_fine() -> None:
    assert check_steps([0.0, 0.5e-6 + 1.0e-6], [1, 1], L297, pulse_width_s=PW) == []


def test_initial_direction_setup() -> None:
    v = check_steps([1e-3], [-1], L297, pulse_width_s=PW, initial_direction=1, dir_set_time_s=1e-3 - 0.5e-6)
    assert kinds(v) == ["dir_setup"] and v[0].index == 0


def test_bad_directions_and_shapes_raise() -> None:
    with pytest.raises(TimingError, match=r"directions\[1\]: got 0"):
        check_steps([0.0, 1.0], [1, 0], L297, pulse_width_s=PW)
    with pytest.raises(TimingError, match="2 values for 3 step times"):
        check_steps([0.0, 1.0, 2.0], [1, 1], L297, pulse_width_s=PW)


def test_check_schedule_and_raise_name_rule_time_and_source() -> None:
    s = StepSchedule(np.array([0.0, 3e-6]), np.array([1, -1], dtype=np.int8), 0, 0)
    v = check_schedule(s, L297, pulse_width_s=PW)
    assert kinds(v) == ["dir_hold"]
    with pytest.raises(TimingError, match=r"swim: dir_hold at step 1 \(t = 0.000003000 s\).*L297 test"):
        raise_on_violation(v, motor="swim", rules=L297)
    raise_on_violation([], motor="swim", rules=L297)


def test_many_violations_vectorised() -> None:
    t = np.arange(100_000) * 0.9e-6
    v = check_steps(t, np.ones(t.size, dtype=np.int8), L297, pulse_width_s=PW)
    assert len(v) == 99_999 and all(x.kind is ViolationKind.STEPS_TOO_CLOSE for x in v[:3])
    assert len(check_steps(t, np.ones(t.size), L297, pulse_width_s=PW, max_violations=5)) == 5
