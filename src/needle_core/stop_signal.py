"""A stop signal (Ctrl-C) that ends a node without an exception thrown into the middle of it.

Python turns SIGINT into ``KeyboardInterrupt``, raised in the main thread at whatever
bytecode runs next: inside a ``__del__`` ("Exception ignored in: Future.__del__"), or
inside a C++ extension's argument conversion ("Unable to convert call argument" from
rclpy's take of a message), before the node's context is known to be shut down. At 500
Hz a node is almost always somewhere like that: ``test_a_stop_signal_while_publishing_exits_cleanly``
failed in 2 of 7 runs of tissue_sim so.

rclpy's own signal handler, installed by ``rclpy.init``, already stops the node: it shuts
the contexts down, and the executor's spin ends. It then calls the handler that was there
before it. :func:`quiet_sigint` makes that earlier Python-level handler do nothing, so the
stop comes only through rclpy. Call it *before* ``rclpy.init`` (a handler set afterwards
would replace rclpy's).
"""

from __future__ import annotations

import signal
from types import FrameType

__all__ = ["quiet_sigint"]


def _ignore(_signum: int, _frame: FrameType | None) -> None:
    """SIGINT reached Python: rclpy's handler, which ran first, is stopping the node."""


def quiet_sigint() -> None:
    """SIGINT no longer raises ``KeyboardInterrupt`` in this process (see the module's text)."""
    signal.signal(signal.SIGINT, _ignore)
