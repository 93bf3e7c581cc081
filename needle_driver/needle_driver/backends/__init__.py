"""Stepper backends: where validated step chunks go.

Every backend answers the same few calls (:class:`StepperBackend`) and is chosen
by name from :data:`BACKENDS` (the driver's ``backend`` parameter):

``sim``
    Hands each chunk to a publisher (the driver node publishes it on
    ``/needle/step_pulses`` for ``hardware_sim``). No device.
``daqmx``
    NI-DAQmx buffered, hardware-timed digital output (``nidaqmx`` package).
``gpiod``
    Linux GPIO character device (``gpiod`` v2 package), a user-space player thread.

Hardware libraries are imported inside :meth:`StepperBackend.open`, never at
import time, so a missing library or device fails the ``configure`` transition
with a :class:`~needle_driver.errors.BackendError` that says what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Mapping, Protocol

import numpy as np
from numpy.typing import NDArray

from needle_core.profiles import TimingRules

if TYPE_CHECKING:
    from ..link import StepLink

__all__ = ["OutgoingChunk", "BackendOptions", "StepperBackend", "BACKENDS", "make_backend", "MOTORS"]

MOTORS: tuple[str, str] = ("stage", "swim")


@dataclass(frozen=True)
class OutgoingChunk:
    """One validated chunk of one motor's steps, on the driver's clock.

    Attributes
    ----------
    motor : str
        ``stage`` or ``swim``.
    trajectory_id, sequence : int
    last : bool
        The final chunk of its trajectory for this motor.
    start_time_s : float
        Absolute time (node clock, s) of offset 0.
    step_offsets_s : ndarray, shape (k,)
        Step times after ``start_time_s`` (s), strictly increasing.
    directions : ndarray of int8, shape (k,)
    position_before, position_after : int
        Motor position (steps) around the chunk.
    pulse_width_s : float
    rules : TimingRules
    """

    motor: str
    trajectory_id: int
    sequence: int
    last: bool
    start_time_s: float
    step_offsets_s: NDArray[np.float64]
    directions: NDArray[np.int8]
    position_before: int
    position_after: int
    pulse_width_s: float
    rules: TimingRules

    @property
    def step_times_s(self) -> NDArray[np.float64]:
        """Absolute step times (s)."""
        return self.start_time_s + self.step_offsets_s


@dataclass(frozen=True)
class BackendOptions:
    """What a backend is built from (frozen; validated by the driver's parameters).

    Attributes
    ----------
    rules : mapping of motor name to TimingRules
    pulse_width_s : float
    device : str
        ``daqmx``: the device name (``Dev1``); ``gpiod``: the chip path
        (``/dev/gpiochip0``); empty for the backend's default.
    sample_rate_hz : float
        Sample clock of the rendered waveform (daqmx, gpiod).
    pad_ahead_s : float
        How far ahead of now a sampled backend keeps its buffer filled with idle samples.
    publish_chunk : callable or None
        ``sim``: called with every chunk.
    publish_abort : callable or None
        ``sim``: called with (at_s, trajectory_id) on abort.
    subscriber_count : callable or None
        ``sim``: how many subscribers the chunks reach; with none, chunks would be lost.
    link : StepLink or None
        ``sim``: the probe-and-answer check that hardware_sim receives the chunks
        (``needle_driver.link``); None skips it.
    """

    rules: Mapping[str, TimingRules]
    pulse_width_s: float
    device: str = ""
    sample_rate_hz: float = 100_000.0
    pad_ahead_s: float = 0.05
    publish_chunk: Callable[[OutgoingChunk], None] | None = None
    publish_abort: Callable[[float, int], None] | None = None
    subscriber_count: Callable[[], int] | None = None
    link: "StepLink | None" = None
    stop_reports: bool = False
    """``sim``: hardware_sim reports each abort (``/needle/step_abort_done``) and the node hands
    the reports to :meth:`DriverCore.confirm_stop`."""
    lines: Mapping[str, tuple[int | str, int | str]] = field(default_factory=dict)


class StepperBackend(Protocol):
    """The calls every backend answers; times are on the driver's node clock (s)."""

    name: str
    min_step_spacing_s: float
    """Smallest step spacing the backend can emit faithfully (s); 0 if only the sample grid bounds it."""
    confirms_stops: bool
    """True if the hardware, not this process, makes the cut of an abort and reports afterwards
    what ran past it; the driver then waits for that report before it moves again."""

    def open(self) -> None:
        """Acquire the device; raise BackendError saying what is missing."""

    def start(self, now_s: float) -> None:
        """Begin streaming; ``now_s`` anchors the output's time base."""

    def ready(self) -> str:
        """'' if chunks sent now would reach the motors, else why not (cheap: called on every trajectory)."""

    def confirm_link(self) -> str:
        """'' once the far end is known to receive what is sent, else why not.

        Called before a trajectory from rest, outside the driver's lock; it may wait
        (``sim``: for hardware_sim's answer to a link probe, see ``needle_driver.link``).
        """

    def check(self, chunk: OutgoingChunk) -> None:
        """Raise BackendError if this backend cannot emit the chunk faithfully."""

    def send(self, chunk: OutgoingChunk) -> None:
        """Queue a checked chunk for output at its absolute times."""

    def service(self, now_s: float) -> None:
        """Periodic upkeep (keep a hardware buffer fed with idle samples)."""

    def abort(self, at_s: float, trajectory_id: int) -> None:
        """Drop every queued step at or after ``at_s`` (e-stop, watchdog)."""

    def stop(self) -> None:
        """Stop streaming, lines idle; the device stays open."""

    def close(self) -> None:
        """Release the device."""


def _sim(options: BackendOptions) -> StepperBackend:
    from .sim import SimBackend

    return SimBackend(options)


def _daqmx(options: BackendOptions) -> StepperBackend:
    from .daqmx import DaqmxBackend

    return DaqmxBackend(options)


def _gpiod(options: BackendOptions) -> StepperBackend:
    from .gpiod_backend import GpiodBackend

    return GpiodBackend(options)


BACKENDS: dict[str, Callable[[BackendOptions], StepperBackend]] = {"sim": _sim, "daqmx": _daqmx, "gpiod": _gpiod}


def make_backend(name: str, options: BackendOptions) -> StepperBackend:
    """Build (not open) the backend registered under ``name``."""
    from ..errors import BackendError

    if name not in BACKENDS:
        raise BackendError(f"backend: got {name!r}, expected one of {', '.join(BACKENDS)}")
    return BACKENDS[name](options)
