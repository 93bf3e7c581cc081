"""NodeSpinner: one node's callbacks on one thread, from one rcl wait set, without an executor.

rclpy's executors rebuild their wait set on every wake and hand each callback through tasks,
callback groups and futures; the timers' path also reads the callback's signature each time
(``inspect.signature``, to offer a ``TimerInfo``). At the rig's rates (a tip pose every 4 ms,
joint states every 2-4 ms, pulse chunks and trajectories at 100-200 Hz) that is most of what a
message costs. This loop keeps one wait set of the node's subscriptions, timers and services
(and their QoS event handlers), waits on it, and runs every ready entity's callback straight
away. ``bench/bench_executor.py`` measures its CPU per message against
``SingleThreadedExecutor``'s (``spinner_cpu_over_baseline``).

What it serves: subscriptions (callbacks taking the message, or the message and its
``MessageInfo``), timers (callbacks without arguments, on any of the node's clocks, sim time
included: rcl's timer and its guard condition do the timing), services (the parameter
services and the node's own), and subscription/publisher event handlers (QoS warnings,
liveliness). A node given to it must have no clients, guard conditions, action servers or
other waitables. The entities are the node's at each wait, so a timer or subscription made in
a callback (a lifecycle transition) is served from the next one; one made from another thread
waits for :meth:`wake` or the next wake-up. Messages are taken in each subscription's order;
a callback's exception leaves :meth:`spin`, as it leaves an executor's.
"""

from __future__ import annotations

import threading
from typing import Any

from rclpy.event_handler import EventHandler
from rclpy.exceptions import InvalidHandle, TimerCancelledError
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

__all__ = ["NodeSpinner", "SPIN_WAIT_S"]

SPIN_WAIT_S = 0.5  # longest wait before the loop looks at the context again (s)


def _with_info(sub: Subscription[Any]) -> bool:
    """Whether ``sub``'s callback takes the MessageInfo too (rclpy decides it at creation)."""
    return bool(sub._callback_type is Subscription.CallbackType.WithMessageInfo)


class NodeSpinner:
    """Spin ``node``'s subscriptions, timers and services until :meth:`shutdown`."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._check()
        self._context = node.context
        self._guard = GuardCondition(None, None, self._context)
        self._stop = threading.Event()
        self._wait_set: Any = None
        self._sizes: tuple[int, ...] = ()

    def _check(self) -> None:
        others = [w for w in self._node.waitables if not isinstance(w, EventHandler)]
        busy = [kind for kind, items in (("clients", list(self._node.clients)),
                                         ("guard conditions", list(self._node.guards)), ("waitables", others)) if items]
        if busy:
            raise ValueError(f"node {self._node.get_name()!r}: has {', '.join(busy)}; a NodeSpinner serves "
                             f"subscriptions, timers and services only")

    @property
    def context(self) -> Any:
        """The node's context (a stop signal shuts it down)."""
        return self._context

    def spin(self) -> None:
        """Run callbacks until :meth:`shutdown` or the context's shutdown."""
        while not self._stop.is_set() and self._context.ok():
            self.spin_once(SPIN_WAIT_S)

    def _entities(self) -> tuple[list[Any], list[Any], list[Any], list[EventHandler]]:
        node = self._node
        waitables = list(node.waitables)
        events = [w for w in waitables if isinstance(w, EventHandler)]
        if len(events) != len(waitables):
            self._check()  # a client or action server added since: say so, as at the start
        return list(node.subscriptions), list(node.timers), list(node.services), events

    def spin_once(self, timeout_sec: float) -> int:
        """Wait up to ``timeout_sec`` (s); run the callback of every entity found ready; how many ran."""
        subs, timers, services, events = self._entities()
        held: list[Any] = []  # handles held through the wait (none destroyed under it), let go in reverse
        try:
            subs, timers, services, events = ([e for e in group if _enter(held, e)]
                                              for group in (subs, timers, services, events))
            for handle in (self._guard.handle, self._context.handle):
                handle.__enter__()
                held.append(handle)
            sizes = (len(subs), len(timers), len(services), len(events))
            if self._wait_set is None or sizes != self._sizes:
                self._wait_set = _rclpy.WaitSet(len(subs), 1, len(timers), 0, len(services), len(events),
                                                self._context.handle)
                self._sizes = sizes
            ws = self._wait_set
            ws.clear_entities()
            for sub in subs:
                ws.add_subscription(sub.handle)
            for tmr in timers:
                ws.add_timer(tmr.handle)
            for srv in services:
                ws.add_service(srv.handle)
            for ev in events:
                ev.add_to_wait_set(ws)
            ws.add_guard_condition(self._guard.handle)
            ws.wait(int(max(0.0, timeout_sec) * 1e9))
            ready_subs = [sub for k, sub in enumerate(subs) if ws.is_ready("subscription", k)]
            ready_timers = [tmr for k, tmr in enumerate(timers) if ws.is_ready("timer", k)]
            ready_services = [srv for k, srv in enumerate(services) if ws.is_ready("service", k)]
            ready_events = [(ev, ev.take_data()) for ev in events if ev.is_ready(ws)]
        finally:
            for handle in reversed(held):
                handle.__exit__(None, None, None)
        ran = 0
        for ev, data in ready_events:
            if data:
                ev.callback(data)  # what EventHandler.execute does, without its coroutine
                ran += 1
        for tmr in ready_timers:
            ran += _run_timer(tmr)
        for srv in ready_services:
            ran += _run_service(srv)
        for sub in ready_subs:
            ran += self._run_subscription(sub)
        return ran

    def _run_subscription(self, sub: Subscription[Any]) -> int:
        taken = 0
        info = _with_info(sub)
        while not self._stop.is_set():
            try:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
            except InvalidHandle:  # destroyed by an earlier callback of this wake
                break
            if got is None:
                break
            taken += 1
            if info:
                sub.callback(got[0], got[1])
            else:
                sub.callback(got[0])
        return taken

    def wake(self) -> None:
        """End the wait under way (from any thread): the node's entities are read again."""
        if self._context.ok():
            self._guard.trigger()

    def shutdown(self) -> None:
        """Stop :meth:`spin` (from any thread): it returns after the callback under way."""
        self._stop.set()
        self.wake()

    def destroy(self) -> None:
        """Release the guard condition (after :meth:`spin` has returned)."""
        self._guard.destroy()


def _enter(held: list[Any], entity: Any) -> bool:
    """Hold ``entity``'s handle (an event handler is its own), as a ``with`` would; False if destroyed."""
    handle = entity if isinstance(entity, EventHandler) else entity.handle
    try:
        handle.__enter__()
    except InvalidHandle:
        return False
    held.append(handle)
    return True


def _run_timer(tmr: Any) -> int:
    """Call a ready timer (what the executor's timer task does); 0 if it was cancelled or destroyed."""
    try:
        with tmr.handle:
            tmr.handle.call_timer()
    except (InvalidHandle, TimerCancelledError):  # destroyed, or cancelled since the wait
        return 0
    if tmr.callback is None:
        return 0
    tmr.callback()
    return 1


def _run_service(srv: Any) -> int:
    """Answer every request waiting at ``srv`` (what the executor's service task does)."""
    answered = 0
    while True:
        try:
            with srv.handle:
                got = srv.handle.service_take_request(srv.srv_type.Request)
        except InvalidHandle:
            return answered
        request, header = got
        if header is None:  # nothing (left) to take
            return answered
        response = srv.callback(request, srv.srv_type.Response())
        srv.send_response(response, header)
        answered += 1
