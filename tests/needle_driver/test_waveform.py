"""Rendering of step schedules into sampled step/dir lines, bit for bit against hand-built arrays.

The grid is 1 kHz so that every sample is 1 ms and the arrays can be written out
by hand: pulse width 2 ms (2 samples), the line low >= 1 ms (1 sample) between
pulses (rises >= 3 samples apart), dir setup 1 ms (1 sample), dir hold 2 ms (2 samples).
"""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.errors import TimingError
from needle_core.profiles import TimingRules
from needle_driver.backends.waveform import SampledStream, edges, idle_block, render_block, samples_for

FS = 1000.0
RULES = TimingRules(min_pulse_width_s=2e-3, min_step_spacing_s=1e-3, dir_setup_s=1e-3, dir_hold_s=2e-3, source="test")


def _render(times, dirs, *, start=0, level=1, last_fall=None, width=2e-3, rules=RULES):
    return render_block(times_s=times, directions=dirs, sample_rate_hz=FS, pulse_width_s=width, rules=rules,
                        start_sample=start, direction_level=level, last_fall_sample=last_fall)


def test_two_forward_steps():
    w = _render([0.005, 0.010], [1, 1])
    #                   0  1  2  3  4  5  6  7  8  9 10 11 12
    step = np.array([0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 1, 1, 0], dtype=np.uint8)
    np.testing.assert_array_equal(w.step, step)
    np.testing.assert_array_equal(w.direction, np.ones(13, dtype=np.uint8))
    assert w.start_sample == 0 and w.end_sample == 13


def test_reversal_sets_dir_setup_before_and_after_hold():
    w = _render([0.005, 0.012], [1, -1])
    # First pulse 5-6, falls at 7; hold 2 -> dir may change from 9; setup 1 -> change at 11.
    step = np.array([0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 1, 1, 0], dtype=np.uint8)
    dirl = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0], dtype=np.uint8)
    np.testing.assert_array_equal(w.step, step)
    np.testing.assert_array_equal(w.direction, dirl)
    assert edges(w, direction_level=1) == [(5, 1, 1), (7, 0, 1), (11, 0, 0), (12, 1, 0), (14, 0, 0)]


def test_reversal_without_room_for_hold_and_setup_is_refused():
    # Second rise at 9: the change would be at 8, but hold forbids before 9.
    with pytest.raises(TimingError, match=r"step 1 at sample 9 reverses direction.*sample 8.*before sample 9"):
        _render([0.005, 0.009], [1, -1])


def test_rounding_is_half_up_onto_the_grid():
    assert np.flatnonzero(_render([0.0045], [1]).step).tolist() == [5, 6]
    assert np.flatnonzero(_render([0.00449], [1]).step).tolist() == [4, 5]
    # numpy's rint would send 6.5 ms to 6; half up gives 7.
    assert np.flatnonzero(_render([0.0065], [1]).step).tolist() == [7, 8]


def test_grid_quantisation_that_breaks_spacing_is_refused():
    rules = TimingRules(2e-3, 0.5e-3, 1e-3, 2e-3, "test")
    # True gap 2.99 ms >= pulse 2 ms + low 0.5 ms, but the rises land on samples 6 and 8 (2 < 3 samples).
    with pytest.raises(TimingError, match=r"step 1 at sample 8 is 2 samples after step 0; needs >= 3 samples"):
        _render([0.0055, 0.00849], [1, 1], rules=rules)


def test_pulse_width_rounds_up_and_is_checked_against_the_minimum():
    w = _render([0.005], [1], width=1.5e-3)
    np.testing.assert_array_equal(w.step, np.array([0, 0, 0, 0, 0, 1, 1, 0], dtype=np.uint8))
    rules = TimingRules(2.5e-3, 1e-3, 1e-3, 2e-3, "test")
    with pytest.raises(TimingError, match=r"pulse_width: 2 samples.*below min_pulse_width"):
        _render([0.005], [1], width=1.5e-3, rules=rules)


def test_first_step_direction_change_needs_setup_from_block_start():
    w = _render([0.001], [-1])
    np.testing.assert_array_equal(w.step, np.array([0, 1, 1, 0], dtype=np.uint8))
    np.testing.assert_array_equal(w.direction, np.array([0, 0, 0, 0], dtype=np.uint8))
    with pytest.raises(TimingError, match="reverses direction"):
        _render([0.0], [-1])


def test_step_before_write_position_is_a_deadline_miss():
    with pytest.raises(TimingError, match="before the stream's write position 10: its deadline has passed"):
        _render([0.009], [1], start=10)


def test_stream_carries_dir_and_hold_across_blocks():
    s = SampledStream(sample_rate_hz=FS, pulse_width_s=2e-3, rules=RULES)
    a = s.append([0.005], [1])
    assert (a.start_sample, a.end_sample) == (0, 8)
    with pytest.raises(TimingError, match="reverses direction"):
        s.append([0.009], [-1])  # change at 8, hold allows 9 (previous fall at 7)
    b = s.append([0.010], [-1])
    assert (b.start_sample, b.end_sample) == (8, 13)
    np.testing.assert_array_equal(b.step, np.array([0, 0, 1, 1, 0], dtype=np.uint8))
    np.testing.assert_array_equal(b.direction, np.array([1, 0, 0, 0, 0], dtype=np.uint8))
    pad = s.pad_to(16)
    assert (pad.start_sample, pad.end_sample) == (13, 16)
    np.testing.assert_array_equal(pad.direction, np.zeros(3, dtype=np.uint8))
    np.testing.assert_array_equal(pad.step, np.zeros(3, dtype=np.uint8))
    assert s.pad_to(10).step.size == 0  # never moves backwards


def test_low_time_is_checked_across_blocks():
    s = SampledStream(sample_rate_hz=FS, pulse_width_s=2e-3, rules=TimingRules(2e-3, 2e-3, 1e-3, 2e-3, "test"))
    s.append([0.005], [1])  # high 5-6, falls at 7, written up to 8
    with pytest.raises(TimingError, match="step 0 at sample 8 is 1 samples after the previous pulse fell; needs >= 2"):
        s.append([0.008], [1])
    assert np.flatnonzero(s.append([0.009], [1]).step).tolist() == [1, 2]  # samples 9, 10 of a block from 8



def test_idle_block_and_sample_counts():
    blk = idle_block(start_sample=3, end_sample=6, direction_level=1, sample_rate_hz=FS)
    np.testing.assert_array_equal(blk.direction, np.array([1, 1, 1], dtype=np.uint8))
    assert samples_for(20e-6, 100_000.0) == 2  # exactly two periods, not three from float noise
    assert samples_for(21e-6, 100_000.0) == 3
