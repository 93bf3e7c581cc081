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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

__all__ = ["Queued", "superseded"]


class Queued(NamedTuple):
    """One trajectory read from the queue: did it parse, does it carry a splice stamp, who sent it."""

    parsed: bool
    stamped: bool
    sender: bytes


def superseded(items: Sequence[Queued], *, running: bool) -> list[bool]:
    """For each item, in the order read: True if a later item replaces it unread."""
    out = [False] * len(items)
    if not running:
        return out
    newest: set[bytes] = set()  # senders with a later parsed, stamped trajectory
    for k in range(len(items) - 1, -1, -1):
        it = items[k]
        usable = it.parsed and it.stamped and bool(it.sender)
        if usable and it.sender in newest:
            out[k] = True
        if usable:
            newest.add(it.sender)
    return out
