"""ClockWatch against hand-made clock readings (steady time in the second column)."""

from __future__ import annotations

import pytest

from needle_core.clock_watch import ClockWatch


def test_running_clock_is_quiet() -> None:
    w = ClockWatch()
    assert all(w.sample(1000.0 + 0.1 * k, 0.1 * k) is None for k in range(100))


def test_backwards_jump_is_reported_with_its_size() -> None:
    w = ClockWatch(backward_tolerance_s=0.01)
    w.sample(1000.0, 0.0)
    w.sample(1000.1, 0.1)
    ev = w.sample(999.6, 0.2)
    assert ev is not None and ev.kind == "backwards" and ev.amount_s == pytest.approx(0.5)
    assert "backwards" in ev.message
    assert w.sample(999.7, 0.3) is None  # runs on from the new time


def test_jitter_below_the_tolerance_is_not_a_jump() -> None:
    w = ClockWatch(backward_tolerance_s=0.01)
    w.sample(1000.0, 0.0)
    assert w.sample(999.995, 0.1) is None


def test_stall_once_then_resume() -> None:
    w = ClockWatch(stall_after_s=0.5)
    w.sample(1000.0, 0.0)
    w.sample(1000.1, 0.1)
    assert w.sample(1000.1, 0.5) is None  # 0.4 s still: not yet
    ev = w.sample(1000.1, 0.7)
    assert ev is not None and ev.kind == "stalled" and ev.amount_s == pytest.approx(0.6)
    assert w.sample(1000.1, 1.5) is None  # reported once
    ev = w.sample(1000.2, 1.6)
    assert ev is not None and ev.kind == "resumed" and ev.amount_s == pytest.approx(1.5)


def test_no_stall_before_the_first_advance() -> None:
    w = ClockWatch(stall_after_s=0.5)
    assert all(w.sample(0.0, 0.1 * k) is None for k in range(50))


def test_bad_settings_name_the_field() -> None:
    with pytest.raises(ValueError, match="stall_after_s"):
        ClockWatch(stall_after_s=0.0)
