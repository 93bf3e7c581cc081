"""The link check (needle_driver.link): a motion from rest waits for the consumer's answer.

A stand-in consumer answers the probes it "receives": it drops those sent before its
own match (the DDS window the check exists for) and answers on another thread, as
hardware_sim's answers reach the driver's safety executor.
"""

from __future__ import annotations

import threading

from needle_core.chunking import is_link_probe
from needle_core.profiles import load_profile
from needle_driver.backends import BackendOptions
from needle_driver.backends.sim import SimBackend
from needle_driver.link import LINK_RETRY_S, LINK_TIMEOUT_S, StepLink


class Consumer:
    """Answers every probe from number ``matched_from`` on, from a thread of its own."""

    def __init__(self, matched_from: int = 1) -> None:
        self.matched_from = matched_from
        self.received: list[int] = []
        self.link: StepLink | None = None
        self.threads: list[threading.Thread] = []

    def send(self, probe: int) -> None:
        self.received.append(probe)
        if probe >= self.matched_from and self.link is not None:
            t = threading.Thread(target=self.link.on_answer, args=(probe,))
            t.start()
            self.threads.append(t)


def make(consumer: Consumer, count: list[int], **kw: float) -> StepLink:
    link = StepLink(consumer.send, lambda: count[0], **kw)
    consumer.link = link
    return link


def test_the_defaults_wait_seconds_and_probe_every_25_ms() -> None:
    # A restarted driver's first chunks were lost for 0.73 s after it began to stream:
    # the wait must outlast that, and a probe lost in the window must be repeated.
    assert LINK_TIMEOUT_S == 3.0 and LINK_RETRY_S == 0.025


def test_one_answer_confirms_until_the_readers_change() -> None:
    consumer, count = Consumer(), [1]
    link = make(consumer, count)
    assert link.confirm() == "" and consumer.received == [1] and link.confirmed
    assert link.confirm() == "" and consumer.received == [1]  # standing: nothing sent
    count[0] = 2  # a second reader (a recorder): asked again
    assert link.confirm() == "" and consumer.received == [1, 2]
    link.invalidate()  # a reader replaced at the same count (a restarted hardware_sim)
    assert not link.confirmed
    assert link.confirm() == "" and consumer.received == [1, 2, 3]


def test_probes_sent_before_the_consumer_matched_are_repeated_until_one_is_answered() -> None:
    consumer, count = Consumer(matched_from=4), [1]
    link = make(consumer, count, retry_s=0.01)
    assert link.confirm() == ""
    assert consumer.received == [1, 2, 3, 4] and link.probes_sent == 4
    assert link.last_wait_s >= 3 * 0.01  # three retry periods without an answer


def test_no_answer_refuses_after_the_timeout_naming_the_topic_and_the_limit() -> None:
    consumer, count = Consumer(matched_from=10**9), [2]
    link = make(consumer, count, timeout_s=0.1, retry_s=0.02)
    problem = link.confirm()
    assert "no answer on /needle/step_link" in problem and "within 0.1 s" in problem
    assert "2 reader(s) matched" in problem and not link.confirmed
    assert 0.1 <= link.last_wait_s < 0.5
    assert 4 <= len(consumer.received) <= 6  # one per 20 ms over 100 ms


def test_an_answer_to_a_probe_from_before_the_change_does_not_confirm() -> None:
    consumer, count = Consumer(matched_from=10**9), [1]
    link = make(consumer, count, timeout_s=0.05, retry_s=0.01)
    assert link.confirm() != ""
    sent = link.probes_sent
    link.on_answer(sent)  # the old consumer answers late
    consumer.matched_from = sent + 2  # the new one receives from the second probe of the next round
    assert link.confirm() == "" and consumer.received[-1] == sent + 2
    link.on_answer(10**6)  # a number never sent: ignored
    assert link.confirmed


def test_nobody_subscribing_is_refused_at_once() -> None:
    consumer, count = Consumer(), [0]
    link = make(consumer, count)
    assert "nothing subscribes to /needle/step_pulses" in link.confirm() and consumer.received == []


def test_the_sim_backend_confirms_through_its_link_only_while_streaming() -> None:
    profile = load_profile("prototype")
    consumer, count = Consumer(), [1]
    link = make(consumer, count)
    backend = SimBackend(BackendOptions(rules={"stage": profile.stage.timing, "swim": profile.swim.timing},
                                        pulse_width_s=2e-5, publish_chunk=lambda c: None,
                                        publish_abort=lambda a, t: None, subscriber_count=lambda: count[0],
                                        link=link))
    assert backend.confirm_link() == "" and consumer.received == []  # not streaming: ready() refuses
    backend.start(0.0)
    assert backend.confirm_link() == "" and consumer.received == [1]
    count[0] = 0
    assert backend.confirm_link().startswith("backend 'sim': nothing subscribes")


def test_a_probe_is_recognised_by_its_fields() -> None:
    assert is_link_probe("", 0, 0)
    assert not is_link_probe("stage", 0, 0) and not is_link_probe("", 1, 0) and not is_link_probe("", 0, 1)


def test_an_answer_is_read_only_from_a_probe_number() -> None:
    from std_msgs.msg import Header

    from needle_driver.conversions import link_answer_from_msg

    assert link_answer_from_msg(Header(frame_id="7")) == 7
    assert link_answer_from_msg(Header(frame_id="4294967295")) == 4294967295  # the largest uint32 sequence
    for bad in ("", "-1", "7.0", " 7", "abc", "1" * 11):
        assert link_answer_from_msg(Header(frame_id=bad)) is None, bad


def test_the_wait_runs_while_waiting_at_every_probe_period() -> None:
    """The driver's motor states keep coming while it waits (the planner takes a second of
    silence for a dead driver): ``while_waiting`` runs once before each probe."""
    consumer, count = Consumer(matched_from=5), [1]
    calls: list[int] = []
    link = StepLink(consumer.send, lambda: count[0], retry_s=0.01, while_waiting=lambda: calls.append(len(consumer.received)))
    consumer.link = link
    assert link.confirm() == ""
    assert calls == [0, 1, 2, 3, 4]  # before probes 1..5; the answer to 5 ends the wait
    assert link.confirm() == "" and len(calls) == 5  # a standing confirmation does not wait


def test_an_interruption_ends_the_wait_at_once_with_its_reason() -> None:
    """An e-stop latched during the wait ends it: the motion is refused now, not after 3 s."""
    consumer, count = Consumer(matched_from=10**9), [1]
    checks: list[int] = []

    def interrupted() -> str:
        checks.append(1)
        return "e-stop requested" if len(checks) >= 3 else ""

    link = StepLink(consumer.send, lambda: count[0], retry_s=0.01, interrupted=interrupted)
    consumer.link = link
    assert link.confirm() == "e-stop requested"
    assert consumer.received == [1, 2] and link.probes_sent == 2 and not link.confirmed
    assert link.last_wait_s < 1.0
