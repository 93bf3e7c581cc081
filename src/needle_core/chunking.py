"""Cutting a step schedule into chunks, all at once or one chunk at a time.

A chunk starts at its first step (offset 0) and holds the following steps, up
to ``max_steps_per_chunk`` of them, whose times fall before ``start +
max_chunk_duration_s``. An empty schedule gives one empty, last chunk, so that
the consumer still learns the trajectory is complete.

:class:`ChunkCursor` cuts the chunks on demand: a driver streaming a long
trajectory cuts only those it sends, and a trajectory replaced a few
milliseconds after it was accepted (a closed-loop correction) costs nothing
for the chunks it never sent. :func:`chunk_schedule` is the same cut, eagerly.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, Sized

import numpy as np
from numpy.typing import NDArray

from .errors import TrajectoryError
from .steps import StepSchedule

__all__ = ["PulseChunk", "ChunkCursor", "chunk_schedule", "LINK_PROBE_TRAJECTORY_ID", "is_link_probe", "is_link_probe_msg"]

LINK_PROBE_TRAJECTORY_ID = 0
"""Trajectory ids start at 1: a chunk with id 0, no motor and no steps is a link probe."""


def is_link_probe(motor: str, trajectory_id: int, n_steps: int) -> bool:
    """Whether a chunk with these fields is the driver's link probe, not a command.

    The driver sends one before a motion from rest and the consumer answers it
    (``needle_driver.link``); it moves nothing and is not compared in a replay.
    """
    return motor == "" and trajectory_id == LINK_PROBE_TRAJECTORY_ID and n_steps == 0


class _ChunkFields(Protocol):
    motor: str
    trajectory_id: int
    step_offsets: Sized


def is_link_probe_msg(msg: _ChunkFields) -> bool:
    """:func:`is_link_probe` of a StepPulseTrain (rclpy's or a rosbags-decoded one)."""
    return is_link_probe(str(msg.motor), int(msg.trajectory_id), len(msg.step_offsets))



class PulseChunk(NamedTuple):
    """One chunk of a schedule, the core of ``needle_interfaces/msg/StepPulseTrain``.

    Attributes
    ----------
    sequence : int
        Chunk number within the trajectory, from 0.
    last : bool
        The final chunk.
    start_time_s : float
        Time of offset 0 on the trajectory's clock (s); the first step's time.
    step_offsets_s : ndarray, shape (m,)
        Step times after ``start_time_s`` (s), non-decreasing.
    directions : ndarray of int8, shape (m,)
    position_before, position_after : int
        Motor position (steps) before the first and after the last step.
    """

    sequence: int
    last: bool
    start_time_s: float
    step_offsets_s: NDArray[np.float64]
    directions: NDArray[np.int8]
    position_before: int
    position_after: int


class ChunkCursor:
    """The chunks of one schedule, cut in order as they are taken.

    Parameters
    ----------
    schedule : StepSchedule
    max_steps_per_chunk : int
        At least 1.
    max_chunk_duration_s : float
        Greater than 0 (s).

    Raises
    ------
    TrajectoryError
        A chunk limit out of range, naming it.
    """

    def __init__(self, schedule: StepSchedule, *, max_steps_per_chunk: int, max_chunk_duration_s: float) -> None:
        if max_steps_per_chunk < 1:
            raise TrajectoryError(f"max_steps_per_chunk: got {max_steps_per_chunk}, expected >= 1")
        if not (max_chunk_duration_s > 0.0):
            raise TrajectoryError(f"max_chunk_duration_s: got {max_chunk_duration_s!r}, expected > 0 s")
        self._t = np.asarray(schedule.times_s, dtype=np.float64)
        self._d = np.asarray(schedule.directions, dtype=np.int8)
        self._start = int(schedule.start_position_steps)
        self._max_steps = int(max_steps_per_chunk)
        self._max_span_s = float(max_chunk_duration_s)
        self._next = 0  # index of the first step not yet taken
        self._position = self._start  # motor position before that step
        self._sequence = 0
        self._done = False

    def __bool__(self) -> bool:
        """Whether a chunk is left to take."""
        return not self._done

    @property
    def next_start_s(self) -> float:
        """Start time of the next chunk (s, schedule clock); only while one is left."""
        if self._done:
            raise TrajectoryError("chunk cursor: every chunk has been taken")
        return float(self._t[self._next]) if self._t.shape[0] else 0.0

    def take(self) -> PulseChunk:
        """The next chunk (the cursor moves past it)."""
        if self._done:
            raise TrajectoryError("chunk cursor: every chunk has been taken")
        t, n, i = self._t, self._t.shape[0], self._next
        if n == 0:
            self._done = True
            return PulseChunk(0, True, 0.0, np.zeros(0), np.zeros(0, dtype=np.int8), self._start, self._start)
        j_time = int(np.searchsorted(t, t[i] + self._max_span_s, side="left"))
        j = max(i + 1, min(j_time, i + self._max_steps))
        d = self._d[i:j].copy()
        before = self._position
        after = before + int(d.sum(dtype=np.int64))
        chunk = PulseChunk(self._sequence, j >= n, float(t[i]), t[i:j] - t[i], d, before, after)
        self._next, self._position, self._sequence = j, after, self._sequence + 1
        self._done = j >= n
        return chunk

    def untaken_before(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
        """Times (schedule clock) and directions of the steps not yet taken that fall before ``t_s``."""
        if self._done:
            return self._t[:0], self._d[:0]
        stop = int(np.searchsorted(self._t, t_s, side="left"))
        stop = max(stop, self._next)
        return self._t[self._next:stop], self._d[self._next:stop]

    def clear(self) -> None:
        """Drop every chunk not yet taken."""
        self._done = True


def chunk_schedule(schedule: StepSchedule, *, max_steps_per_chunk: int, max_chunk_duration_s: float) -> list[PulseChunk]:
    """Cut a schedule into chunks (see the module docstring); all of them, in order."""
    cursor = ChunkCursor(schedule, max_steps_per_chunk=max_steps_per_chunk, max_chunk_duration_s=max_chunk_duration_s)
    chunks: list[PulseChunk] = []
    while cursor:
        chunks.append(cursor.take())
    return chunks
