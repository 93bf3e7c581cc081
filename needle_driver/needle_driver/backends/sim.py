"""The ``sim`` backend: chunks go to a publisher (``/needle/step_pulses``) for hardware_sim."""

from __future__ import annotations

from . import BackendOptions, OutgoingChunk
from ..errors import BackendError

__all__ = ["SimBackend"]


class SimBackend:
    """Hands every chunk and abort to the callables the driver node wires in.

    The simulated hardware checks the timing rules itself; this backend adds no
    limit of its own beyond what the driver validated.
    """

    name = "sim"
    min_step_spacing_s = 0.0

    def __init__(self, options: BackendOptions) -> None:
        self._options = options
        self.sent = 0
        self.streaming = False
        # hardware_sim makes the cut itself, on the abort's arrival: it reports what ran past it.
        self.confirms_stops = bool(options.stop_reports)

    def open(self) -> None:
        if self._options.publish_chunk is None or self._options.publish_abort is None:
            raise BackendError("backend 'sim': no step-pulse publisher wired in (publish_chunk/publish_abort)")

    def start(self, now_s: float) -> None:
        self.streaming = True

    def ready(self) -> str:
        count = self._options.subscriber_count
        if not self.streaming:
            return "backend 'sim': not streaming"
        if count is not None and count() == 0:
            # A volatile topic drops what nobody receives: never stream into the void.
            return "backend 'sim': nothing subscribes to /needle/step_pulses (is hardware_sim running?)"
        return ""

    def confirm_link(self) -> str:
        link = self._options.link
        if not self.streaming or link is None:
            return ""  # not streaming: ready() says so; no link wired in: the subscriber count alone
        problem = link.confirm()
        return f"backend 'sim': {problem}" if problem else ""

    def check(self, chunk: OutgoingChunk) -> None:
        return None

    def send(self, chunk: OutgoingChunk) -> None:
        if not self.streaming:
            raise BackendError("backend 'sim': send() while not streaming")
        assert self._options.publish_chunk is not None
        self._options.publish_chunk(chunk)
        self.sent += 1

    def service(self, now_s: float) -> None:
        return None

    def abort(self, at_s: float, trajectory_id: int) -> None:
        assert self._options.publish_abort is not None
        self._options.publish_abort(at_s, trajectory_id)

    def stop(self) -> None:
        self.streaming = False

    def close(self) -> None:
        self.streaming = False
