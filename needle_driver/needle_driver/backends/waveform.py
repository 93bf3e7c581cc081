"""Render exact step times into a sampled digital waveform for a step and a dir line.

Hardware-timed outputs (an NI-DAQmx buffered digital task, or a GPIO player
thread replaying edges) emit one line level per sample clock tick. A step
schedule is therefore quantised to the sample grid:

- step ``k`` rises at sample ``n_k = floor(t_k * fs + 0.5)`` (round half up, so
  the result does not depend on numpy's round-half-even) and stays high for
  ``w = ceil(pulse_width * fs)`` samples (at least one);
- the dir line takes the step's level (1 for +1, 0 for -1) ``s = ceil(dir_setup * fs)``
  samples before the rising edge, and only once the previous pulse has been low for
  ``h = ceil(dir_hold * fs)`` samples (the hold after the falling edge);
- the line stays low at least ``ceil(min_step_spacing * fs)`` samples (and at
  least one) between a falling edge and the next rising edge, the semantics of
  :mod:`needle_core.timing` (LinuxCNC's ``stepspace``), across blocks too.

Whatever the grid cannot honour raises :class:`~needle_core.errors.TimingError`
naming the step, the sample numbers and the rule: the renderer never emits a
waveform that breaks a rule the schedule itself respects only off-grid.

Sample numbers are absolute on the stream's own grid (sample 0 is the moment the
hardware starts); a rendered block covers ``[start_sample, start_sample + len)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from needle_core.errors import TimingError
from needle_core.profiles import TimingRules

__all__ = ["Waveform", "samples_for", "render_block", "idle_block", "edges", "SampledStream"]

# A duration of exactly k sample periods must give k samples, not k + 1 from float noise.
_EPS = 1e-9


class Waveform(NamedTuple):
    """One block of the step and dir lines.

    Attributes
    ----------
    sample_rate_hz : float
    start_sample : int
        Absolute sample number of element 0.
    step : ndarray of uint8, shape (n,)
        Step line level per sample (1 high).
    direction : ndarray of uint8, shape (n,)
        Dir line level per sample (1 for forward, +1 steps).
    """

    sample_rate_hz: float
    start_sample: int
    step: NDArray[np.uint8]
    direction: NDArray[np.uint8]

    @property
    def end_sample(self) -> int:
        """Absolute sample number one past the block's last sample."""
        return self.start_sample + int(self.step.shape[0])


def samples_for(duration_s: float, sample_rate_hz: float) -> int:
    """Whole samples needed to last at least ``duration_s`` (ceil, tolerant of float noise)."""
    return max(0, int(math.ceil(duration_s * sample_rate_hz - _EPS)))


def _level(direction: int) -> int:
    return 1 if direction > 0 else 0


def render_block(
    *,
    times_s: ArrayLike,
    directions: ArrayLike,
    sample_rate_hz: float,
    pulse_width_s: float,
    rules: TimingRules,
    start_sample: int,
    direction_level: int,
    last_fall_sample: int | None,
) -> Waveform:
    """Render steps into a block that starts at ``start_sample`` and ends one sample
    after the last pulse falls.

    Parameters
    ----------
    times_s : array_like, shape (k,)
        Absolute step times on the stream's clock (s from sample 0), increasing.
    directions : array_like of int, shape (k,)
        +1 or -1 per step.
    sample_rate_hz : float
    pulse_width_s : float
        Width of every pulse (s); must be >= ``rules.min_pulse_width_s`` once rounded up.
    rules : TimingRules
    start_sample : int
        First sample of the block: where the stream has written up to.
    direction_level : int
        Level of the dir line at ``start_sample`` (carried over from the stream).
    last_fall_sample : int or None
        Sample at which the previous pulse of the stream fell, for the dir-hold rule.

    Returns
    -------
    Waveform

    Raises
    ------
    TimingError
        A step falls before ``start_sample``, two rising edges are too close on the grid,
        or a direction change cannot get its setup and hold.
    """
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    d = np.asarray(directions, dtype=np.int64).reshape(-1)
    if t.shape != d.shape:
        raise TimingError(f"directions: {d.shape[0]} values for {t.shape[0]} step times")
    fs = float(sample_rate_hz)
    width = max(1, samples_for(pulse_width_s, fs))
    if width / fs < rules.min_pulse_width_s - _EPS / fs:
        raise TimingError(
            f"pulse_width: {width} samples = {width / fs:.3g} s at {fs:g} Hz is below min_pulse_width "
            f"{rules.min_pulse_width_s:.3g} s"
        )
    low = max(1, samples_for(rules.min_step_spacing_s, fs))
    spacing = width + low
    setup = samples_for(rules.dir_setup_s, fs)
    hold = samples_for(rules.dir_hold_s, fs)
    rise = np.floor(t * fs + 0.5).astype(np.int64)
    if rise.size == 0:
        return idle_block(start_sample=start_sample, end_sample=start_sample, direction_level=direction_level,
                          sample_rate_hz=fs)
    if rise[0] < start_sample:
        raise TimingError(
            f"step 0 at sample {int(rise[0])} ({t[0]:.6f} s) is before the stream's write position "
            f"{start_sample}: its deadline has passed"
        )
    if last_fall_sample is not None and rise[0] - last_fall_sample < low:
        raise TimingError(
            f"step 0 at sample {int(rise[0])} is {int(rise[0] - last_fall_sample)} samples after the previous "
            f"pulse fell; needs >= {low} low samples at {fs:g} Hz"
        )
    gaps = np.diff(rise)
    bad = np.flatnonzero(gaps < spacing)
    if bad.size:
        k = int(bad[0]) + 1
        raise TimingError(
            f"step {k} at sample {int(rise[k])} is {int(gaps[k - 1])} samples after step {k - 1}; "
            f"needs >= {spacing} samples ({spacing / fs:.3g} s) at {fs:g} Hz"
        )
    end = int(rise[-1]) + width + 1
    n = end - start_sample
    step = np.zeros(n, dtype=np.uint8)
    dirl = np.empty(n, dtype=np.uint8)
    level = int(direction_level)
    dirl[:] = level
    prev_fall = last_fall_sample
    for k in range(rise.shape[0]):
        r = int(rise[k])
        want = _level(int(d[k]))
        if want != level:
            change = r - setup
            earliest = start_sample if prev_fall is None else max(start_sample, prev_fall + hold)
            if change < earliest:
                raise TimingError(
                    f"step {k} at sample {r} reverses direction: the dir line must change by sample {change} "
                    f"(dir_setup {setup} samples) but cannot before sample {earliest} "
                    f"(dir_hold {hold} samples after the previous pulse)"
                )
            dirl[change - start_sample:] = want
            level = want
        step[r - start_sample: r - start_sample + width] = 1
        prev_fall = r + width
    return Waveform(fs, int(start_sample), step, dirl)


def idle_block(*, start_sample: int, end_sample: int, direction_level: int, sample_rate_hz: float) -> Waveform:
    """A block with the step line low and the dir line held, ``[start_sample, end_sample)``."""
    n = max(0, int(end_sample) - int(start_sample))
    return Waveform(
        float(sample_rate_hz),
        int(start_sample),
        np.zeros(n, dtype=np.uint8),
        np.full(n, int(direction_level), dtype=np.uint8),
    )


def edges(block: Waveform, *, step_level: int = 0, direction_level: int) -> list[tuple[int, int, int]]:
    """The samples at which either line changes, with the new levels.

    Parameters
    ----------
    block : Waveform
    step_level, direction_level : int
        Levels of the lines just before the block.

    Returns
    -------
    list of (sample, step_level, direction_level)
        Absolute sample numbers, increasing; a GPIO player sets both lines at each.
    """
    prev_s = np.concatenate(([step_level], block.step[:-1])).astype(np.int16)
    prev_d = np.concatenate(([direction_level], block.direction[:-1])).astype(np.int16)
    idx = np.flatnonzero((block.step != prev_s) | (block.direction != prev_d))
    return [(block.start_sample + int(i), int(block.step[i]), int(block.direction[i])) for i in idx]


class SampledStream:
    """The write position and line state of one motor's sampled output.

    A backend appends chunks and idle padding in time order; the stream carries
    the dir level and the last falling edge across blocks so that the rules hold
    across chunk boundaries too.
    """

    def __init__(self, *, sample_rate_hz: float, pulse_width_s: float, rules: TimingRules) -> None:
        self.sample_rate_hz = float(sample_rate_hz)
        self.pulse_width_s = float(pulse_width_s)
        self.rules = rules
        self.written = 0
        self.direction_level = 1
        self.last_fall_sample: int | None = None

    def pad_to(self, end_sample: int) -> Waveform:
        """Idle samples from the write position up to ``end_sample`` (may be empty)."""
        block = idle_block(start_sample=self.written, end_sample=max(self.written, end_sample),
                           direction_level=self.direction_level, sample_rate_hz=self.sample_rate_hz)
        self.written = block.end_sample
        return block

    def append(self, times_s: ArrayLike, directions: ArrayLike) -> Waveform:
        """Idle padding then the chunk's pulses, as one block from the write position."""
        block = render_block(
            times_s=times_s, directions=directions, sample_rate_hz=self.sample_rate_hz,
            pulse_width_s=self.pulse_width_s, rules=self.rules, start_sample=self.written,
            direction_level=self.direction_level, last_fall_sample=self.last_fall_sample,
        )
        if block.step.size:
            self.direction_level = int(block.direction[-1])
            self.last_fall_sample = block.end_sample - 1
        self.written = block.end_sample
        return block
