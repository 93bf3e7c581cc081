"""The ``gpiod`` backend: step/dir lines on a Linux GPIO character device.

Chunks are rendered by :mod:`.waveform` onto a 100 kHz grid and their edges
replayed by a user-space thread through ``gpiod`` v2 (``request_lines``,
``set_values``). User-space toggling is not hardware-timed: on a stock kernel
each edge lands tens of microseconds late (scheduling, the ioctl), and a
preempted thread can be later still. So this backend states its limits and
refuses what it cannot emit faithfully:

- step spacing below :data:`GPIOD_MIN_STEP_SPACING_S` (250 us, 4 kHz): a 50 us
  jitter would then be 20 % of the spacing;
- pulse widths below :data:`GPIOD_MIN_PULSE_WIDTH_S` (20 us): the high time is a
  busy-wait between two ioctls and cannot be shorter than their cost reliably.

The time base is the node clock mapped onto ``time.perf_counter`` at
:meth:`GpiodBackend.start`: use the wall clock (``use_sim_time`` false).
"""

from __future__ import annotations

import importlib
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from needle_core.errors import TimingError

from . import MOTORS, BackendOptions, OutgoingChunk
from .waveform import SampledStream, edges, render_block
from ..errors import BackendError

__all__ = ["GpiodBackend", "GPIOD_MIN_STEP_SPACING_S", "GPIOD_MIN_PULSE_WIDTH_S", "DEFAULT_LINES", "GPIOD_REQUIREMENT"]

GPIOD_REQUIREMENT = "gpiod==2.5.0"
GPIOD_MIN_STEP_SPACING_S = 250e-6
GPIOD_MIN_PULSE_WIDTH_S = 20e-6
# Line offsets on the chip (step, dir) per motor; BCM 17/27 and 22/23 on a Raspberry Pi header.
DEFAULT_LINES: dict[str, tuple[int, int]] = {"stage": (17, 27), "swim": (22, 23)}
# Sleep until this long before an edge, then spin: sleep() overshoots by ~0.1 ms.
_SPIN_S = 300e-6


class GpiodBackend:
    """Step/dir output through ``/dev/gpiochipN`` (default ``/dev/gpiochip0``)."""

    name = "gpiod"
    min_step_spacing_s = GPIOD_MIN_STEP_SPACING_S
    confirms_stops = False  # the cut is made here, in the buffer this process writes

    def __init__(self, options: BackendOptions) -> None:
        self._options = options
        self._chip = options.device or "/dev/gpiochip0"
        self._lines = {m: tuple(options.lines.get(m, DEFAULT_LINES[m])) for m in MOTORS}
        self._request: Any = None
        self._value: Any = None
        self._streams: dict[str, SampledStream] = {}
        self._events: deque[tuple[float, dict[Any, Any]]] = deque()
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._running = False
        self._offset_s = 0.0
        self._t0_s = 0.0
        self.max_lateness_s = 0.0

    def open(self) -> None:
        try:
            gpiod = importlib.import_module("gpiod")
            line = importlib.import_module("gpiod.line")
        except ImportError as exc:
            raise BackendError(f"backend 'gpiod' needs the gpiod package ({GPIOD_REQUIREMENT}, libgpiod v2 API): {exc}") from None
        if self._options.pulse_width_s < GPIOD_MIN_PULSE_WIDTH_S:
            raise BackendError(
                f"backend 'gpiod': pulse_width_s {self._options.pulse_width_s:.3g} s is below the user-space "
                f"bound {GPIOD_MIN_PULSE_WIDTH_S:.3g} s"
            )
        self._value = line.Value
        offsets = [o for m in MOTORS for o in self._lines[m]]
        try:
            settings = gpiod.LineSettings(direction=line.Direction.OUTPUT, output_value=line.Value.INACTIVE)
            self._request = gpiod.request_lines(self._chip, consumer="needle_driver", config={tuple(offsets): settings})
        except (OSError, ValueError) as exc:
            raise BackendError(
                f"backend 'gpiod': cannot request lines {offsets} on {self._chip} ({type(exc).__name__}: {exc})"
            ) from None

    def start(self, now_s: float) -> None:
        if self._request is None:
            raise BackendError("backend 'gpiod': start() before open()")
        self._streams = {
            m: SampledStream(sample_rate_hz=self._options.sample_rate_hz, pulse_width_s=self._options.pulse_width_s,
                             rules=self._options.rules[m])
            for m in MOTORS
        }
        self._t0_s = now_s
        self._offset_s = time.perf_counter() - now_s
        self._running = True
        self._thread = threading.Thread(target=self._play, name="gpiod-player", daemon=True)
        self._thread.start()

    def ready(self) -> str:
        return "" if self._running else "backend 'gpiod': not streaming"

    def confirm_link(self) -> str:
        return ""  # the device is this process's own: nothing to confirm across a network

    def check(self, chunk: OutgoingChunk) -> None:
        gaps = np.diff(chunk.step_offsets_s)
        if gaps.size and float(gaps.min()) < GPIOD_MIN_STEP_SPACING_S:
            k = int(np.argmin(gaps)) + 1
            raise BackendError(
                f"backend 'gpiod': {chunk.motor} chunk {chunk.sequence} step {k} is {gaps[k - 1] * 1e6:.1f} us after "
                f"the previous one; user-space GPIO needs >= {GPIOD_MIN_STEP_SPACING_S * 1e6:.0f} us"
            )
        s = self._streams.get(chunk.motor)
        if s is None:
            raise BackendError(f"backend 'gpiod': motor {chunk.motor!r} is not streaming")
        try:
            render_block(times_s=chunk.step_times_s - self._t0_s, directions=chunk.directions,
                         sample_rate_hz=s.sample_rate_hz, pulse_width_s=s.pulse_width_s, rules=s.rules,
                         start_sample=s.written, direction_level=s.direction_level, last_fall_sample=s.last_fall_sample)
        except TimingError as exc:
            raise BackendError(f"backend 'gpiod': {chunk.motor} chunk {chunk.sequence}: {exc}") from None

    def send(self, chunk: OutgoingChunk) -> None:
        self.check(chunk)
        s = self._streams[chunk.motor]
        level = s.direction_level
        block = s.append(chunk.step_times_s - self._t0_s, chunk.directions)
        step_off, dir_off = self._lines[chunk.motor]
        v = self._value
        new = []
        for sample, step_level, dir_level in edges(block, direction_level=level):
            t = self._t0_s + sample / s.sample_rate_hz + self._offset_s
            new.append((t, {step_off: v.ACTIVE if step_level else v.INACTIVE, dir_off: v.ACTIVE if dir_level else v.INACTIVE}))
        with self._cv:
            merged = sorted(list(self._events) + new, key=lambda e: e[0])
            self._events = deque(merged)
            self._cv.notify()

    def service(self, now_s: float) -> None:
        for s in self._streams.values():
            s.pad_to(int((now_s - self._t0_s) * s.sample_rate_hz))

    def abort(self, at_s: float, trajectory_id: int) -> None:
        cut = at_s + self._offset_s
        with self._cv:
            self._events = deque(e for e in self._events if e[0] < cut)
            self._cv.notify()
        if self._request is not None:
            v = self._value
            self._request.set_values({self._lines[m][0]: v.INACTIVE for m in MOTORS})

    def _play(self) -> None:
        while True:
            with self._cv:
                while self._running and not self._events:
                    self._cv.wait(0.05)
                if not self._running:
                    return
                t_edge, values = self._events[0]
                wait = t_edge - time.perf_counter() - _SPIN_S
                if wait > 0:
                    self._cv.wait(wait)
                    continue
                self._events.popleft()
            while time.perf_counter() < t_edge:
                pass
            self._request.set_values(values)
            late = time.perf_counter() - t_edge
            self.max_lateness_s = max(self.max_lateness_s, late)

    def stop(self) -> None:
        self._running = False
        with self._cv:
            self._events.clear()
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None

    def close(self) -> None:
        self.stop()
        if self._request is not None:
            self._request.release()
            self._request = None
