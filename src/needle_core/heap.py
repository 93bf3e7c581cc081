"""Short garbage-collector pauses in a long-running node.

A node's start-up leaves hundreds of thousands of long-lived objects (rclpy,
numpy, scipy, the message types, the rig profile). Python's cyclic collector
walks every one of them at each full (generation 2) pass, and a node that
builds messages at hundreds a second triggers such a pass every few seconds:
10-16 ms with the planner's imports loaded (``bench/bench_heap.py``), a stall in
the middle of a correction or a chunk stream. :func:`freeze_startup_heap`
moves what is alive at the end of start-up into the permanent generation, which
the collector no longer walks. Garbage made later is collected as before.
"""

from __future__ import annotations

import gc

__all__ = ["freeze_startup_heap"]


def freeze_startup_heap() -> int:
    """Collect once, then freeze every object alive now; returns how many are frozen.

    Call it once, when the node is built and before it spins. The objects frozen
    are never freed (they would live to the end anyway); ``gc.unfreeze()`` undoes it.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()
