"""needle_core.heap: what is alive at start-up is frozen; garbage made later is still collected."""

from __future__ import annotations

import gc
import weakref
from collections.abc import Iterator

import pytest

from needle_core.heap import freeze_startup_heap


class Node:
    """A cyclic structure: only the cyclic collector frees it."""

    def __init__(self) -> None:
        self.me = self


@pytest.fixture
def unfrozen() -> Iterator[None]:
    gc.unfreeze()
    yield
    gc.unfreeze()  # the rest of the suite runs with the collector as Python sets it


def test_objects_alive_at_start_up_are_frozen_and_later_garbage_is_collected(unfrozen: None) -> None:
    before = Node()
    n = freeze_startup_heap()
    assert n == gc.get_freeze_count() > 0
    assert not gc.is_tracked(before) or before not in gc.get_objects()  # frozen: not in any generation
    later = Node()
    alive = weakref.ref(later)
    del later
    gc.collect()
    assert alive() is None  # a cycle made after the freeze is freed by the next full pass


def test_a_full_pass_walks_only_what_came_after_the_freeze(unfrozen: None) -> None:
    keep = [Node() for _ in range(2000)]
    tracked = len(gc.get_objects())
    freeze_startup_heap()
    assert len(gc.get_objects()) < tracked - 2000  # the 2000 (and start-up's objects) left the generations
    assert keep
