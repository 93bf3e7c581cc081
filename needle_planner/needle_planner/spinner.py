"""SubscriptionSpinner: a node's subscription callbacks on one thread, from one rcl wait set.

rclpy's executors rebuild their wait set and hand every message through tasks, callback
groups and futures: at the planner's input rates (a tip pose every 4 ms, a driver event per
correction) that is most of what a message costs. This loop keeps one wait set of the node's
subscriptions and a guard condition, waits on it, and takes every ready message straight
into its callback: ``bench/bench_executor.py`` measures its CPU per message against
``SingleThreadedExecutor``'s (``spinner_cpu_over_baseline``).

It serves subscriptions and their QoS event handlers (rclpy's incompatible-QoS warnings) only:
a node given to it must have no timers, services, clients or other waitables (create it with
``start_parameter_services=False`` and ``start_type_description_service`` off). Messages are
taken in each subscription's order; a callback's exception leaves :meth:`spin`, as it leaves
an executor's.
"""

from __future__ import annotations

import threading
from contextlib import ExitStack
from typing import Any

from rclpy.event_handler import EventHandler
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

__all__ = ["SubscriptionSpinner", "SPIN_WAIT_S"]

SPIN_WAIT_S = 0.5  # longest wait before the loop looks at the context again (s)


class SubscriptionSpinner:
    """Spin ``node``'s subscriptions (those it has when this is made) until :meth:`shutdown`."""

    def __init__(self, node: Node) -> None:
        others = [w for w in node.waitables if not isinstance(w, EventHandler)]
        busy = [kind for kind, items in (("timers", list(node.timers)), ("services", list(node.services)),
                                         ("clients", list(node.clients)), ("waitables", others)) if items]
        if busy:
            raise ValueError(f"node {node.get_name()!r}: has {', '.join(busy)}; a SubscriptionSpinner serves "
                             f"subscriptions only")
        self._context = node.context
        self._subs = list(node.subscriptions)
        self._events: list[EventHandler] = [w for w in node.waitables if isinstance(w, EventHandler)]
        self._guard = GuardCondition(None, None, self._context)
        self._stop = threading.Event()
        self._wait_set: Any = None

    @property
    def context(self) -> Any:
        """The node's context (a stop signal shuts it down)."""
        return self._context

    def spin(self) -> None:
        """Run callbacks until :meth:`shutdown` or the context's shutdown."""
        while not self._stop.is_set() and self._context.ok():
            self.spin_once(SPIN_WAIT_S)

    def spin_once(self, timeout_sec: float) -> int:
        """Wait up to ``timeout_sec`` (s) for messages; run a callback for each one taken; how many."""
        with ExitStack() as held:
            for sub in self._subs:
                held.enter_context(sub.handle)
            for ev in self._events:
                held.enter_context(ev)
            held.enter_context(self._guard.handle)
            held.enter_context(self._context.handle)
            if self._wait_set is None:
                self._wait_set = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, len(self._events),
                                                self._context.handle)
            ws = self._wait_set
            ws.clear_entities()
            for sub in self._subs:
                ws.add_subscription(sub.handle)
            for ev in self._events:
                ev.add_to_wait_set(ws)
            ws.add_guard_condition(self._guard.handle)
            ws.wait(int(max(0.0, timeout_sec) * 1e9))
            ready = [sub for k, sub in enumerate(self._subs) if ws.is_ready("subscription", k)]
            events = [(ev, ev.take_data()) for ev in self._events if ev.is_ready(ws)]
        for ev, data in events:
            if data:
                ev.callback(data)  # what EventHandler.execute does, without its coroutine
        taken = 0
        for sub in ready:
            while not self._stop.is_set():
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    break
                taken += 1
                sub.callback(got[0])
        return taken

    def shutdown(self) -> None:
        """Stop :meth:`spin` (from any thread): it returns after the callback under way."""
        self._stop.set()
        if self._context.ok():
            self._guard.trigger()

    def destroy(self) -> None:
        """Release the guard condition (after :meth:`spin` has returned)."""
        self._guard.destroy()
