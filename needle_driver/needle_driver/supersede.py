"""Which of the trajectories read together a newer one replaces unread.

A closed loop sends a correction every few milliseconds. Each replaces the
running trajectory from its splice time on, so when the driver falls behind
(a busy machine) and finds several queued, splicing every one in turn costs a
full check each and runs only the last: the older ones are replaced before
they could start. ros2_control's joint trajectory controller keeps only the
newest command it received between two updates for the same reason.

The rule is narrow, so that nothing is dropped that a user would want answered:

- only while the motors run (a trajectory from rest starts the motion the
  later ones splice onto);
- only a stamped trajectory (a splice) that parsed, replaced by a later one
  from the same publisher that also parsed and is stamped;
- anything malformed, unstamped or from another publisher is handled as
  before, in order.

The same holds between two reads. While the motors run, the steps up to
``lead_s`` ahead are committed in chunks, and a splice joins after the last
committed step, or at its stamp if that is later: the join moves only when a
stream tick sends a chunk, or when the stamp comes too close to wait. A
correction spliced and then replaced by a newer one before that changed
nothing that ran. So the driver holds a correction it may replace
(:func:`may_hold`, :class:`Hold`) and splices the newest it holds at the
stream tick where it is due (``DriverCore.splice_due``): one that sends a
chunk, or the last before the stamp would be missed, or at once when nothing
runs. With the default 50 ms chunks, a 200 Hz closed loop is spliced about
20 times a second, for the same motion.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Generic, NamedTuple, TypeVar

__all__ = ["Hold", "Queued", "may_hold", "superseded"]

T = TypeVar("T")


class Queued(NamedTuple):
    """One trajectory read from the queue: did it parse, does it carry a splice stamp, who sent it."""

    parsed: bool
    stamped: bool
    sender: bytes


def may_hold(item: Queued, *, running: bool) -> bool:
    """A newer trajectory from the same sender may replace this one unread: while the motors
    run, a parsed, stamped trajectory from a known publisher."""
    return running and item.parsed and item.stamped and bool(item.sender)


def superseded(items: Sequence[Queued], *, running: bool) -> list[bool]:
    """For each item, in the order read: True if a later item replaces it unread."""
    out = [False] * len(items)
    if not running:
        return out
    newest: set[bytes] = set()  # senders with a later parsed, stamped trajectory
    for k in range(len(items) - 1, -1, -1):
        it = items[k]
        usable = may_hold(it, running=True)
        if usable and it.sender in newest:
            out[k] = True
        if usable:
            newest.add(it.sender)
    return out


class Hold(Generic[T]):
    """The newest correction held for the next stream tick, and how many it replaced unread."""

    def __init__(self) -> None:
        self._item: T | None = None
        self._sender = b""
        self._replaced = 0

    def offer(self, item: T, queued: Queued, *, running: bool, replaced: int = 0) -> list[tuple[T, int]]:
        """What to submit now, in order, each with how many older ones it replaced unread.

        ``item`` is held if :func:`may_hold` says so; it then replaces the one held from the
        same sender (counted), and one held from another sender is submitted first. Anything
        else is submitted after the one held, so the order of arrival is kept.
        """
        out: list[tuple[T, int]] = []
        if may_hold(queued, running=running):
            if self._item is not None and self._sender == queued.sender:
                replaced += self._replaced + 1
            elif self._item is not None:
                out.append(self._take())
            self._item, self._sender, self._replaced = item, queued.sender, replaced
            return out
        if self._item is not None:
            out.append(self._take())
        out.append((item, replaced))
        return out

    def peek(self) -> T | None:
        """The held correction, left held."""
        return self._item

    def take(self) -> tuple[T, int] | None:
        """The held correction (at the stream tick), or None; nothing is held after."""
        return self._take() if self._item is not None else None

    def _take(self) -> tuple[T, int]:
        item, n = self._item, self._replaced
        assert item is not None
        self._item, self._sender, self._replaced = None, b"", 0
        return item, n
