"""The DDS side of replay: an rclpy node that publishes recorded bytes and
collects the node under test's outputs, spun in a background thread."""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Mapping, Sequence

from ..link_peer import LinkPeer
from ..rosclient import RigClient
from .recorder_node import _import_type
from .replay_plan import ReplayPlan
from .rosqos import adapted_qos, replay_publisher_qos
from .types import typestore

__all__ = ["ReplayFeeder"]


MATCH_SETTLE_S = 0.5  # as the planner's first trajectory waits after the newest subscriber match (s)


def _wait(predicate: Callable[[], Any], *, timeout_s: float, what: str, check: Callable[[], None]) -> bool:
    """Poll until ``predicate``; False after ``timeout_s``; ``check`` raises if the node died."""
    gate = threading.Event()
    deadline = time.monotonic() + timeout_s
    while not predicate():
        check()
        if time.monotonic() > deadline:
            return False
        gate.wait(0.002)
    return True


class ReplayFeeder:
    """Publishers for the inputs, raw subscriptions for the outputs.

    Topics
    ------
    Publishes every input topic of the plan (and ``/clock``) with reliable,
    transient-local QoS, which every subscription matches; subscribes raw to
    each output topic with a QoS matched to the node's publishers. With
    ``answers_link``, answers the node's link probes on ``/needle/step_link``.
    """

    def __init__(self, *, domain_id: int, input_types: Mapping[str, str], output_topics: Sequence[str],
                 not_outputs: Mapping[str, Callable[[Any], bool]] | None = None, answers_link: bool = False) -> None:
        # The caller handles SIGINT itself (the replay stops the node under test first).
        self._client = RigClient("needle_replay", domain_id=domain_id, signal_handlers=False)
        self.node = self._client.node
        self._pubs = {t: self.node.create_publisher(_import_type(m), t, replay_publisher_qos()) for t, m in input_types.items()}
        self._output_topics = tuple(output_topics)
        self._subs: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._got: dict[str, list[bytes]] = {t: [] for t in output_topics}
        self._types: dict[str, str] = {}
        self._not_outputs = dict(not_outputs or {})
        # The node's link probes are answered as hardware_sim answers them (needle_driver.link).
        self.link_peer = LinkPeer(self.node) if answers_link else None

    def __enter__(self) -> "ReplayFeeder":
        return self

    def __exit__(self, *exc: object) -> None:
        self._client.close()

    # ------------------------------------------------------------------ set-up
    def wait_inputs_matched(self, *, timeout_s: float, check: Callable[[], None]) -> None:
        from .replay import ReplayError

        for topic, pub in self._pubs.items():
            if not _wait(lambda: pub.get_subscription_count() >= 1, timeout_s=timeout_s, what=topic, check=check):
                raise ReplayError(f"the node under test did not subscribe to {topic} within {timeout_s:g} s")

    def activate(self, name: str, *, timeout_s: float, check: Callable[[], None]) -> None:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        from .replay import ReplayError

        client: Any = self.node.create_client(ChangeState, f"/{name}/change_state")
        if not _wait(client.service_is_ready, timeout_s=timeout_s, what="change_state", check=check):
            raise ReplayError(f"/{name}/change_state not offered within {timeout_s:g} s (not a lifecycle node?)")
        for tid, label in ((Transition.TRANSITION_CONFIGURE, "configure"), (Transition.TRANSITION_ACTIVATE, "activate")):
            req = ChangeState.Request()
            req.transition.id = tid
            future = client.call_async(req)
            if not _wait(future.done, timeout_s=timeout_s, what=label, check=check) or not future.result().success:
                raise ReplayError(f"{name}: lifecycle transition {label} failed")

    def subscribe_outputs(self, *, timeout_s: float, check: Callable[[], None]) -> None:
        from .replay import ReplayError

        for topic in self._output_topics:
            if not _wait(lambda: self.node.count_publishers(topic) >= 1, timeout_s=timeout_s, what=topic, check=check):
                raise ReplayError(f"the node under test offers no publisher on {topic} within {timeout_s:g} s")
            infos = self.node.get_publishers_info_by_topic(topic)
            self._types[topic] = infos[0].topic_type
            sub = self.node.create_subscription(
                _import_type(infos[0].topic_type), topic, self._sink(topic), adapted_qos([i.qos_profile for i in infos]), raw=True
            )
            self._subs[topic] = sub
            if not _wait(lambda: sub.get_publisher_count() >= 1, timeout_s=timeout_s, what=topic, check=check):
                raise ReplayError(f"no match with the node's publisher on {topic} within {timeout_s:g} s")
        # DDS matches the two ends one at a time: this side seeing the node's publisher does not
        # mean the node's writer has matched this reader yet, and what it sends before that is
        # lost (the first output of a replay went missing, and every later acknowledgement then
        # waited out its timeout). The rig's rule: MATCH_SETTLE_S after the newest match.
        settled_at = time.monotonic() + MATCH_SETTLE_S
        _wait(lambda: time.monotonic() >= settled_at, timeout_s=MATCH_SETTLE_S + 1.0, what="the match to settle",
              check=check)

    def _sink(self, topic: str) -> Callable[[bytes], None]:
        test = self._not_outputs.get(topic)

        def on_output(data: bytes) -> None:
            if test is not None and test(typestore().deserialize_cdr(bytes(data), self._types[topic])):
                return  # not an answer to the inputs (see NodeSpec.not_outputs)
            with self._lock:
                self._got[topic].append(bytes(data))

        return on_output

    # -------------------------------------------------------------------- feed
    def clear(self) -> None:
        with self._lock:
            for v in self._got.values():
                v.clear()

    def total(self) -> int:
        with self._lock:
            return sum(len(v) for v in self._got.values())

    def outputs(self) -> dict[str, tuple[str, list[bytes]]]:
        with self._lock:
            return {t: (self._types.get(t, ""), list(v)) for t, v in self._got.items()}

    def feed(
        self,
        plan: ReplayPlan,
        *,
        rate: float,
        timeout_s: float,
        check: Callable[[], None],
        grace_s: float = 0.05,
        settle: Callable[[], object] = lambda: None,
    ) -> list[str]:
        """Publish every input; returns a line for each output wait that timed out.

        After publishing input ``i`` it first waits up to ``grace_s`` for the
        outputs recorded before input ``i + 1`` (so that a slow node is not
        handed the next clock tick early: its ``/clock`` subscription keeps one
        tick, and a second tick would merge with the first), then, with the
        full ``timeout_s``, for those recorded before input ``i``: an rclpy
        node on sim time may run a timer made due by tick ``k`` only when its
        executor next wakes, i.e. when tick ``k + 1`` arrives. ``settle`` is
        called after each publication (the replayer waits there until the
        node's process is idle, :mod:`.idle`).
        """
        gate = threading.Event()
        timeouts: list[str] = []
        last_wall = time.monotonic()
        t0 = last_t = plan.events[0].timestamp_ns if plan.events else 0
        for i, event in enumerate(plan.events):
            # Keep the recorded interval since the previous input (scaled), counted
            # from when that input was published, so acknowledgement waits do not
            # turn into bursts.
            due = last_wall + (event.timestamp_ns - last_t) * 1e-9 / rate
            pause = due - time.monotonic()
            if pause > 0:
                gate.wait(pause)
            self._pubs[event.topic].publish(event.data)
            settle()
            ahead = plan.expected_after[i]
            if self.total() < ahead:
                _wait(lambda: self.total() >= ahead, timeout_s=grace_s, what="outputs", check=check)
            last_wall, last_t = time.monotonic(), event.timestamp_ns
            if i < 1:
                continue
            expected = plan.expected_after[i - 1]
            if self.total() < expected and not _wait(lambda: self.total() >= expected, timeout_s=timeout_s,
                                                      what="outputs", check=check):
                timeouts.append(
                    f"input {i} ({event.topic} at +{(event.timestamp_ns - t0) * 1e-9:.3f} s): "
                    f"{self.total()} outputs after {timeout_s:g} s, {expected} recorded before input {i}"
                )
                timeout_s = min(timeout_s, 1.0)  # the node fell behind or diverged: do not stall on every input
        return timeouts

    def settle(self, n_expected: int, *, settle_s: float, timeout_s: float) -> None:
        """Wait for the expected total, then until no output arrived for ``settle_s``."""
        _wait(lambda: self.total() >= n_expected, timeout_s=timeout_s, what="outputs", check=lambda: None)
        gate = threading.Event()
        deadline = time.monotonic() + timeout_s
        seen, quiet_since = self.total(), time.monotonic()
        while time.monotonic() < deadline:
            gate.wait(0.01)
            now_total = self.total()
            if now_total != seen:
                seen, quiet_since = now_total, time.monotonic()
            elif time.monotonic() - quiet_since >= settle_s:
                return
