"""The ``daqmx`` backend: NI-DAQmx buffered, hardware-timed digital output.

One digital-output task per motor, two lines each (step, dir), clocked by the
device's sample clock at ``sample_rate_hz``; chunks are rendered into samples by
:mod:`.waveform` and streamed into a non-regenerating buffer, with idle samples
written ahead of now so the buffer never underflows.

The thesis's LabVIEW order is create channel, timing, start, write, clear
(Ch 6.1.3). A buffered output task cannot start on an empty buffer (NI-DAQmx
error -200462), so this backend primes the buffer with idle samples before
``start`` and then writes every chunk after it; otherwise the order is the
thesis's (docs/errata/driver.md).

The output's time base is the node clock at :meth:`DaqmxBackend.start`: use the
wall clock (``use_sim_time`` false) with real hardware.
"""

from __future__ import annotations

import importlib
from typing import Any

from needle_core.errors import TimingError

from . import MOTORS, BackendOptions, OutgoingChunk
from .waveform import SampledStream, Waveform, render_block
from ..errors import BackendError

__all__ = ["DaqmxBackend", "DEFAULT_LINES", "NIDAQMX_REQUIREMENT"]

NIDAQMX_REQUIREMENT = "nidaqmx==1.7.0"
# Step line then dir line, per motor, relative to the device name. One port per
# motor: two hardware-timed tasks cannot share one port on most NI devices.
DEFAULT_LINES: dict[str, tuple[str, str]] = {"stage": ("port0/line0", "port0/line1"), "swim": ("port1/line0", "port1/line1")}


class DaqmxBackend:
    """Hardware-timed step/dir output on an NI-DAQmx device (default ``Dev1``)."""

    name = "daqmx"
    min_step_spacing_s = 0.0  # hardware-timed: the sample grid is the only bound
    confirms_stops = False  # the cut is made here, in the buffer this process writes

    def __init__(self, options: BackendOptions) -> None:
        self._options = options
        self._device = options.device or "Dev1"
        self._lines = {m: tuple(options.lines.get(m, DEFAULT_LINES[m])) for m in MOTORS}
        self._tasks: dict[str, Any] = {}
        self._streams: dict[str, SampledStream] = {}
        self._t0_s = 0.0
        self._streaming = False
        self._consts: Any = None

    # --------------------------------------------------------------- lifecycle
    def open(self) -> None:
        try:
            nidaqmx = importlib.import_module("nidaqmx")
            self._consts = importlib.import_module("nidaqmx.constants")
        except ImportError as exc:
            raise BackendError(
                f"backend 'daqmx' needs the nidaqmx package ({NIDAQMX_REQUIREMENT}) and the NI-DAQmx driver: {exc}"
            ) from None
        errors = getattr(importlib.import_module("nidaqmx.errors"), "Error", Exception)
        c = self._consts
        try:
            for motor in MOTORS:
                task = nidaqmx.Task(f"needle_{motor}")
                self._tasks[motor] = task
                step_line, dir_line = self._lines[motor]
                task.do_channels.add_do_chan(
                    f"{self._device}/{step_line},{self._device}/{dir_line}", line_grouping=c.LineGrouping.CHAN_PER_LINE
                )
                task.timing.cfg_samp_clk_timing(
                    self._options.sample_rate_hz,
                    sample_mode=c.AcquisitionType.CONTINUOUS,
                    samps_per_chan=self._buffer_samples(),
                )
                task.out_stream.regen_mode = c.RegenerationMode.DONT_ALLOW_REGENERATION
        except (errors, OSError) as exc:
            failures = self._release()
            raise BackendError(
                f"backend 'daqmx': cannot open {self._device} lines {self._lines} "
                f"({type(exc).__name__}: {exc}); it needs the NI-DAQmx driver and the device"
                + (f"; releasing: {'; '.join(failures)}" if failures else "")
            ) from None

    def _buffer_samples(self) -> int:
        # Room for one second of output: far more than the driver's lead.
        return int(self._options.sample_rate_hz)

    def _new_streams(self) -> None:
        self._streams = {
            m: SampledStream(sample_rate_hz=self._options.sample_rate_hz, pulse_width_s=self._options.pulse_width_s,
                             rules=self._options.rules[m])
            for m in MOTORS
        }

    def start(self, now_s: float) -> None:
        if not self._tasks:
            raise BackendError("backend 'daqmx': start() before open()")
        self._new_streams()
        self._t0_s = now_s
        prime = int(round(self._options.pad_ahead_s * self._options.sample_rate_hz))
        for motor, task in self._tasks.items():
            self._write(task, self._streams[motor].pad_to(prime))
            task.start()
        self._streaming = True

    # --------------------------------------------------------------- streaming
    def _write(self, task: Any, block: Waveform) -> None:
        if block.step.size:
            task.write([block.step.astype(bool).tolist(), block.direction.astype(bool).tolist()], auto_start=False)

    def ready(self) -> str:
        return "" if self._streaming else "backend 'daqmx': not streaming"

    def confirm_link(self) -> str:
        return ""  # the device is this process's own: nothing to confirm across a network

    def check(self, chunk: OutgoingChunk) -> None:
        s = self._streams.get(chunk.motor)
        if s is None:
            raise BackendError(f"backend 'daqmx': motor {chunk.motor!r} is not streaming")
        try:
            render_block(times_s=chunk.step_times_s - self._t0_s, directions=chunk.directions,
                         sample_rate_hz=s.sample_rate_hz, pulse_width_s=s.pulse_width_s, rules=s.rules,
                         start_sample=s.written, direction_level=s.direction_level, last_fall_sample=s.last_fall_sample)
        except TimingError as exc:
            raise BackendError(f"backend 'daqmx': {chunk.motor} chunk {chunk.sequence}: {exc}") from None

    def send(self, chunk: OutgoingChunk) -> None:
        if not self._streaming:
            raise BackendError("backend 'daqmx': send() while not streaming")
        try:
            block = self._streams[chunk.motor].append(chunk.step_times_s - self._t0_s, chunk.directions)
        except TimingError as exc:
            raise BackendError(f"backend 'daqmx': {chunk.motor} chunk {chunk.sequence}: {exc}") from None
        self._write(self._tasks[chunk.motor], block)

    def service(self, now_s: float) -> None:
        if not self._streaming:
            return
        target = int(round((now_s - self._t0_s + self._options.pad_ahead_s) * self._options.sample_rate_hz))
        for motor, task in self._tasks.items():
            self._write(task, self._streams[motor].pad_to(target))

    def abort(self, at_s: float, trajectory_id: int) -> None:
        # Samples already in a non-regenerating buffer cannot be taken back:
        # stopping the task is the only way to drop them. Restart idle at once.
        for task in self._tasks.values():
            task.stop()
        self._streaming = False
        self.start(at_s)

    def stop(self) -> None:
        for task in self._tasks.values():
            task.stop()
        self._streaming = False

    def close(self) -> None:
        failures = self._release()
        if failures:
            raise BackendError(f"backend 'daqmx': closing failed: {'; '.join(failures)}")

    def _release(self) -> list[str]:
        failures = []
        for motor, task in self._tasks.items():
            try:
                task.close()
            except Exception as exc:  # noqa: BLE001 - release every task, then report each failure
                failures.append(f"{motor}: {type(exc).__name__}: {exc}")
        self._tasks.clear()
        self._streaming = False
        return failures
