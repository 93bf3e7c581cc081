"""The rule for trajectories a newer one replaces unread (needle_driver.supersede)."""

from __future__ import annotations

from needle_driver.supersede import Queued, superseded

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
