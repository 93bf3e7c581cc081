"""The two-way check that hardware_sim receives the step pulses, before a motion starts.

DDS matches the two ends of a topic one at a time. The driver's writer can see
hardware_sim's reader (a subscriber count of 1) while that reader has not yet
matched the writer, and a volatile reader drops what arrives before its own
match. On a loaded machine that window lasted over a second after a driver
restart: the new driver's first trajectories streamed into it and were lost.

So before a trajectory from rest the ``sim`` backend asks for an answer. It
publishes a link probe on ``/needle/step_pulses`` (a chunk with no motor, no
steps and trajectory id 0, see :func:`needle_core.chunking.is_link_probe`),
and hardware_sim answers each probe on ``/needle/step_link``. An answer proves
that the reader has matched this writer; the probe is repeated every
``retry_s`` until one comes. The confirmation stands until the set of readers
changes (a new match, or a different subscriber count).

:class:`StepLink` is ROS-free and thread-safe: the answers arrive on another
thread (the driver's safety executor) while :meth:`StepLink.confirm` waits.
The wait blocks its caller (the driver's main thread, whose timers then wait
too), so it runs ``while_waiting`` at every probe period (the driver keeps its
/needle/motor_states coming: the planner takes a silence of a second for a dead
driver, and a restarted hardware_sim's match has taken longer than that) and
gives up as soon as ``interrupted`` names a reason (an e-stop latched meanwhile).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

__all__ = ["StepLink", "LINK_TIMEOUT_S", "LINK_RETRY_S"]

LINK_TIMEOUT_S = 3.0
"""How long a trajectory from rest waits for hardware_sim's answer before it is refused (s)."""

LINK_RETRY_S = 0.025
"""A probe is sent again after this long without an answer (s): one sent before the match is lost."""


class StepLink:
    """Confirms, by probe and answer, that the step pulses reach the consumer.

    Parameters
    ----------
    send_probe : callable
        Publishes link probe number ``n`` (from 1, increasing).
    subscriber_count : callable
        Readers the step-pulse writer has matched now.
    timeout_s, retry_s : float
        See :data:`LINK_TIMEOUT_S` and :data:`LINK_RETRY_S`.
    while_waiting : callable, optional
        Called (on the waiting thread, outside the link's own lock) once per probe period
        while :meth:`confirm` waits.
    interrupted : callable, optional
        Checked once per probe period while :meth:`confirm` waits: a non-empty string ends
        the wait at once, and :meth:`confirm` returns it.
    """

    def __init__(self, send_probe: Callable[[int], None], subscriber_count: Callable[[], int], *,
                 timeout_s: float = LINK_TIMEOUT_S, retry_s: float = LINK_RETRY_S,
                 while_waiting: Callable[[], None] | None = None,
                 interrupted: Callable[[], str] | None = None) -> None:
        if not (timeout_s > 0.0 and retry_s > 0.0):
            raise ValueError(f"timeout_s, retry_s: got {timeout_s!r}, {retry_s!r}, expected both > 0 s")
        self._send = send_probe
        self._count = subscriber_count
        self.timeout_s = float(timeout_s)
        self.retry_s = float(retry_s)
        self._while_waiting = while_waiting
        self._interrupted = interrupted
        self._cv = threading.Condition()
        self._sent = 0
        self._answered = 0
        self._confirmed_count: int | None = None  # subscriber count when last confirmed; None: not confirmed
        self.probes_sent = 0
        self.confirmations = 0
        self.last_wait_s = 0.0

    @property
    def confirmed(self) -> bool:
        with self._cv:
            return self._confirmed_count is not None

    def invalidate(self) -> None:
        """The readers changed (a new match): the next :meth:`confirm` probes again."""
        with self._cv:
            self._confirmed_count = None

    def on_answer(self, probe: int) -> None:
        """An answer to probe number ``probe`` arrived (any thread); unknown numbers are ignored."""
        with self._cv:
            if self._answered < probe <= self._sent:
                self._answered = probe
                self._cv.notify_all()

    def confirm(self) -> str:
        """'' once an answer to a probe sent from now on has come, else why not.

        Returns at once while the confirmation stands. Otherwise probes, every
        ``retry_s``, for at most ``timeout_s``.
        """
        count = self._count()
        with self._cv:
            if count == 0:
                self._confirmed_count = None
                return "nothing subscribes to /needle/step_pulses (is hardware_sim running?)"
            if self._confirmed_count == count:
                return ""
            first = self._sent + 1
            start = time.monotonic()
            deadline = start + self.timeout_s
            while self._answered < first:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    self.last_wait_s = time.monotonic() - start
                    return (f"no answer on /needle/step_link to {self._sent - first + 1} link probe(s) on "
                            f"/needle/step_pulses within {self.timeout_s:g} s: {count} reader(s) matched, but "
                            f"none is a hardware_sim that has matched this driver (steps sent now could be lost)")
                self._cv.release()
                try:
                    why = self._interrupted() if self._interrupted is not None else ""
                    if not why and self._while_waiting is not None:
                        self._while_waiting()
                finally:
                    self._cv.acquire()
                if why:
                    self.last_wait_s = time.monotonic() - start
                    return why
                self._sent += 1
                self.probes_sent += 1
                probe = self._sent
                self._cv.release()
                try:
                    self._send(probe)
                finally:
                    self._cv.acquire()
                self._cv.wait(min(self.retry_s, left))
            self._confirmed_count = count
            self.confirmations += 1
            self.last_wait_s = time.monotonic() - start
            return ""
