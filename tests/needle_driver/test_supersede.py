"""The rule for trajectories a newer one replaces unread (needle_driver.supersede)."""

from __future__ import annotations

from needle_driver.supersede import Hold, Queued, superseded

A, B = b"a" * 16, b"b" * 16


def test_only_the_newest_splice_from_one_publisher_runs_while_moving() -> None:
    items = [Queued(True, True, A), Queued(True, True, A), Queued(True, True, A)]
    assert superseded(items, running=True) == [True, True, False]


def test_nothing_is_replaced_at_rest() -> None:
    # From rest the first trajectory starts the motion the later ones splice onto.
    items = [Queued(True, True, A), Queued(True, True, A)]
    assert superseded(items, running=False) == [False, False]


def test_a_malformed_or_unstamped_newer_one_replaces_nothing() -> None:
    assert superseded([Queued(True, True, A), Queued(False, True, A)], running=True) == [False, False]
    assert superseded([Queued(True, True, A), Queued(True, False, A)], running=True) == [False, False]


def test_malformed_and_unstamped_ones_are_always_answered() -> None:
    items = [Queued(False, True, A), Queued(True, False, A), Queued(True, True, A)]
    assert superseded(items, running=True) == [False, False, False]


def test_publishers_are_apart() -> None:
    items = [Queued(True, True, A), Queued(True, True, B), Queued(True, True, A)]
    assert superseded(items, running=True) == [True, False, False]


def test_a_sender_without_a_gid_is_never_replaced() -> None:
    assert superseded([Queued(True, True, b""), Queued(True, True, b"")], running=True) == [False, False]


# ------------------------------------------------------------------ Hold: until the next stream tick
def test_a_held_correction_is_replaced_by_the_next_from_its_sender_and_counted() -> None:
    hold: Hold[str] = Hold()
    assert hold.offer("a1", Queued(True, True, A), running=True) == []
    assert hold.offer("a2", Queued(True, True, A), running=True, replaced=2) == []  # 2 replaced in its batch
    assert hold.offer("a3", Queued(True, True, A), running=True) == []
    # At the tick: the newest, with every older one counted (a1, the 2 before a2, a2).
    assert hold.take() == ("a3", 4)
    assert hold.take() is None and hold.peek() is None


def test_what_may_not_be_held_goes_at_once_after_the_one_held() -> None:
    hold: Hold[str] = Hold()
    hold.offer("a1", Queued(True, True, A), running=True)
    # malformed, unstamped: answered now, in the order they came, after the one held
    assert hold.offer("bad", Queued(False, True, A), running=True) == [("a1", 0), ("bad", 0)]
    assert hold.offer("plain", Queued(True, False, A), running=True) == [("plain", 0)]
    assert hold.peek() is None


def test_another_senders_correction_sends_the_held_one_first() -> None:
    hold: Hold[str] = Hold()
    hold.offer("a1", Queued(True, True, A), running=True)
    assert hold.offer("b1", Queued(True, True, B), running=True) == [("a1", 0)]
    assert hold.take() == ("b1", 0)


def test_at_rest_nothing_is_held() -> None:
    # From rest a trajectory starts the motion: it is submitted when it comes.
    hold: Hold[str] = Hold()
    assert hold.offer("a1", Queued(True, True, A), running=False) == [("a1", 0)]
    assert hold.offer("n1", Queued(True, True, b""), running=True) == [("n1", 0)]  # no GID: never held
    assert hold.take() is None
