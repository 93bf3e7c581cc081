"""The recorder over DDS: a Node that discovers the rig's topics and hands their
raw CDR bytes to :class:`needle_cli.bag.recorder.Recorder`, and ``record()``,
the loop behind ``needle record``.

Shutdown is ours, not rclpy's: SIGINT and SIGTERM only set an event; the loop
then takes whatever the middleware has already delivered to the
subscriptions (spinning until a pass handles no message), and only then
closes the bag, so a signal during recording leaves a complete bag with its
``metadata.yaml`` and the counts of received vs written messages.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.signals import SignalHandlerOptions

from .recorder import Recorder, RecordStats
from .rosqos import adapted_qos, to_bag_qos

__all__ = ["DEFAULT_PREFIXES", "RecorderNode", "record"]

# What `needle record` takes when no topics are named: every /needle topic,
# the sim clock and the diagnostics aggregate.
DEFAULT_PREFIXES: tuple[str, ...] = ("/needle/", "/clock", "/diagnostics")


def _import_type(name: str) -> Any:
    import importlib

    pkg, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


def _wanted(topic: str, *, topics: Sequence[str], prefixes: Sequence[str]) -> bool:
    if topics:
        return topic in topics
    return any(topic == p or (p.endswith("/") and topic.startswith(p)) for p in prefixes)


class _Sink:
    """The callback of one raw subscription: bytes and the middleware's receive time.

    After the message the executor handed it, it takes whatever else is queued
    on the subscription (up to ``_BATCH``) itself: the executor builds a wait set
    for every message it hands out, which caps a Python recorder at a few
    hundred messages per second on a loaded machine; taking a backlog directly
    costs one ``take`` each.
    """

    _BATCH = 1000

    def __init__(self, node: "RecorderNode", topic: str) -> None:
        self._node, self._topic = node, topic
        self.subscription: Any = None

    def __call__(self, data: bytes, info: Any) -> None:
        self._node.on_message(self._topic, data, int(info["received_timestamp"] or time.time_ns()))
        sub = self.subscription
        if sub is None:
            return
        for _ in range(self._BATCH):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            data, info = taken
            self._node.on_message(self._topic, data, int(info["received_timestamp"] or time.time_ns()))


class RecorderNode(Node):
    """Subscribes, raw, to every matching topic as it appears.

    Topics
    ------
    Subscribes to every topic named in ``topics``, or, with none named, to
    every topic starting with one of ``prefixes`` (``/needle/``, ``/clock``,
    ``/diagnostics``), each with a QoS compatible with all of its publishers.

    Services (client)
    -----------------
    ``/<node>/list_parameters`` and ``/<node>/get_parameters`` of each node
    seen, once, to store its parameters in the bag (``needle.params.<node>``),
    which replay uses to start the node under test as it ran.

    Parameters
    ----------
    None of its own: it is configured by ``record()``'s arguments.
    """

    def __init__(
        self,
        recorder: Recorder,
        *,
        topics: Sequence[str] = (),
        prefixes: Sequence[str] = DEFAULT_PREFIXES,
        discovery_period_s: float = 0.05,
        capture_params: bool = True,
        node_name: str | None = None,
        context: Any = None,
    ) -> None:
        super().__init__(node_name or f"needle_recorder_{os.getpid()}", context=context)
        self._recorder = recorder
        self._topics = tuple(topics)
        self._prefixes = tuple(prefixes)
        self._subs: dict[str, Any] = {}
        self._capture_params = capture_params
        self._param_nodes: dict[str, Any] = {}
        self.handled = 0
        self.on_new_topic: Callable[[str, str], object] = lambda topic, msgtype: None
        self.create_timer(discovery_period_s, self.discover)

    def on_message(self, topic: str, data: bytes, stamp_ns: int) -> None:
        self.handled += 1
        self._recorder.write(topic, data, stamp_ns)

    def discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or not _wanted(name, topics=self._topics, prefixes=self._prefixes):
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
            if not offered:
                continue  # wait for a publisher, so that the QoS can match it
            msgtype = types[0]
            try:
                cls = _import_type(msgtype)
            except (ImportError, AttributeError, ValueError):
                self._recorder.add_topic(name, msgtype)  # noted as not writable
                self._subs[name] = None
                continue
            self._recorder.add_topic(name, msgtype, qos=[to_bag_qos(q) for q in offered])
            sink = _Sink(self, name)
            sink.subscription = self._subs[name] = self.create_subscription(cls, name, sink, adapted_qos(offered), raw=True)
            self.on_new_topic(name, msgtype)
        if self._capture_params:
            self._discover_nodes()

    # ---------------------------------------------------------------- parameters
    def _discover_nodes(self) -> None:
        from rcl_interfaces.srv import GetParameters, ListParameters

        for name, ns in self.get_node_names_and_namespaces():
            full = (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name
            if full == self.get_fully_qualified_name() or full in self._param_nodes:
                continue
            self._param_nodes[full] = _ParamCapture(self, full, ListParameters, GetParameters)
        for cap in self._param_nodes.values():
            cap.step()

    def store_params(self, node_name: str, params: dict[str, Any]) -> None:
        # default=str: a byte-array parameter has no JSON form; its text is kept rather than the recorder failing
        self._recorder.set_custom_data(f"needle.params.{node_name}", json.dumps(params, sort_keys=True, default=str))


class _ParamCapture:
    """List then get one node's parameters, asynchronously; gives up after a while
    (a node without parameter services is simply not captured)."""

    _GIVE_UP_S = 10.0

    def __init__(self, node: RecorderNode, full_name: str, list_t: Any, get_t: Any) -> None:
        self._node, self._name = node, full_name
        self._list: Any = node.create_client(list_t, f"{full_name}/list_parameters")
        self._get: Any = node.create_client(get_t, f"{full_name}/get_parameters")
        self._future: Any = None
        self._names: list[str] | None = None
        self._t0 = time.monotonic()
        self.done = False

    def step(self) -> None:
        if self.done:
            return
        if time.monotonic() - self._t0 > self._GIVE_UP_S:
            self.done = True
        elif self._future is None:
            client = self._list if self._names is None else self._get
            if client.service_is_ready():
                req = client.srv_type.Request()
                if self._names is not None:
                    req.names = self._names
                self._future = client.call_async(req)
        elif self._future.done():
            result, self._future = self._future.result(), None
            if self._names is None:
                self._names = list(result.result.names)
            else:
                values = {n: _plain(parameter_value_to_python(v)) for n, v in zip(self._names, result.values)}
                self._node.store_params(self._name, values)
                self.done = True


def _plain(v: Any) -> Any:
    if hasattr(v, "tolist"):
        return v.tolist()
    return list(v) if isinstance(v, (list, tuple)) else v


def record(
    path: Path | str,
    *,
    topics: Sequence[str] = (),
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    domain_id: int | None = None,
    custom_data: dict[str, str] | None = None,
    node_name: str | None = None,
    log: Callable[[str], object] = lambda line: sys.stderr.write(line + "\n"),
) -> RecordStats:
    """Record until ``duration_s`` passes, ``stop`` is set, or SIGINT/SIGTERM arrives.

    Returns the counts; the bag is closed (complete, with metadata.yaml) in
    every one of those cases.
    """
    stop = stop or threading.Event()
    recorder = Recorder(path, custom_data=custom_data).open()
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node: RecorderNode | None = None
    try:
        node = RecorderNode(recorder, topics=topics, node_name=node_name, context=context)
        node.on_new_topic = lambda t, m: log(f"recording {t} ({m})")
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.02)
        # Drain what the middleware already holds: spin until a pass takes nothing.
        # (bounded, so that a publisher that never stops cannot keep the recorder alive)
        drain_deadline = time.monotonic() + 10.0
        while time.monotonic() < drain_deadline:
            before = node.handled
            for _ in range(50):
                executor.spin_once(timeout_sec=0.0)
            if node.handled == before:
                executor.spin_once(timeout_sec=0.02)
                if node.handled == before:
                    break
    finally:
        stats = recorder.close()
        if node is not None:
            node.destroy_node()
        if context.ok():
            context.shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return stats
