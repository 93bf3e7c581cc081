"""A small rclpy client shared by the operator verbs: the rclpy equivalents of
``ros2 service call``, ``ros2 action send_goal``, ``ros2 lifecycle set`` and
``ros2 topic echo``.

rclpy is imported here, not at module import of the CLI, so the model verbs
work without a ROS graph.
"""

from __future__ import annotations

import functools
import os
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable

__all__ = ["RigClient", "TOPIC_TYPES", "wait_until", "GraphError"]

# The rig's topics and their types, for echo and for readiness checks.
TOPIC_TYPES: dict[str, str] = {
    "/needle/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "/needle/step_pulses": "needle_interfaces/msg/StepPulseTrain",
    "/needle/step_abort": "std_msgs/msg/Header",
    "/needle/step_abort_done": "sensor_msgs/msg/JointState",
    "/needle/joint_states": "sensor_msgs/msg/JointState",
    "/needle/motor_states": "sensor_msgs/msg/JointState",
    "/needle/motor_states_executed": "sensor_msgs/msg/JointState",
    "/needle/tip_pose": "geometry_msgs/msg/PoseStamped",
    "/needle/tip_wrench": "geometry_msgs/msg/WrenchStamped",
    "/needle/tissue_state": "needle_interfaces/msg/TissueState",
    "/needle/stage_load": "needle_interfaces/msg/StageLoad",
    "/needle/driver_events": "std_msgs/msg/String",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}


RESEND_S = 0.3  # an unanswered (idempotent) service request is sent again after this long


class GraphError(Exception):
    """The graph did not answer as expected (no service, rejected goal, ...)."""


def wait_until(predicate: Callable[[], Any], *, timeout_s: float, what: str, interval_s: float = 0.01) -> Any:
    """Poll ``predicate`` until truthy, or raise GraphError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    gate = threading.Event()
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise GraphError(f"timed out after {timeout_s:g} s waiting for {what}")
        gate.wait(interval_s)


def import_type(name: str) -> Any:
    """``pkg/msg/Type`` -> the Python class."""
    import importlib

    pkg, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


def action_client(node: Any, action_type: Any, name: str) -> Any:
    """An rclpy ActionClient that is safe to create on a node another thread spins.

    rclpy's ``ActionClient.__init__`` adds itself to the node's waitables before it creates
    its lock, and an executor spinning the node meanwhile reads that lock at once
    ("'ActionClient' object has no attribute '_lock'"): the exception ends the spin thread
    and nothing more is received (seen once in ``make soak``). The lock is made first here.
    """
    return _locked_first_class()(node, action_type, name)


@functools.cache
def _locked_first_class() -> Any:
    from rclpy.action import ActionClient

    class LockedFirstActionClient(ActionClient):  # type: ignore[misc]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            self._lock = threading.Lock()
            super().__init__(*args, **kwargs)

    return LockedFirstActionClient


class RigClient:
    """An rclpy node in its own context, spun in a background thread."""

    def __init__(self, name: str = "needle_cli", *, domain_id: int | None = None, signal_handlers: bool = True) -> None:
        os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parents[2] / ".venv"))
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.ALL if signal_handlers else SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"{name}_{os.getpid()}", context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:  # the context was shut down under the executor at exit
            if self.context.ok():
                raise

    def close(self, *, wait_gone: Iterable[str] = (), wait_s: float = 4.0) -> None:
        """Stop spinning and release the node.

        ``wait_gone``: names (or prefixes) of nodes that have just been stopped. Their
        participants' removal is waited out (at most ``wait_s``) before this node's
        writers are destroyed: Fast DDS 3.2 can deadlock when a writer is destroyed while
        a remote participant is being removed (eProsima/Fast-DDS#6502), and rclpy holds
        the GIL there, so the whole process hangs (seen once in ``make soak``, as a test's graph was stopped).
        """
        self._executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=2.0)
        prefixes = tuple(wait_gone)
        if prefixes:
            gate = threading.Event()
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(
                    n.startswith(prefixes) for n in self.node.get_node_names()):
                gate.wait(0.05)
        self.node.destroy_node()
        if self.context.ok():
            self.context.shutdown()

    def __enter__(self) -> "RigClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ services
    def call(self, srv_type: Any, name: str, request: Any, *, timeout_s: float = 10.0) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            wait_until(client.service_is_ready, timeout_s=timeout_s, what=f"service {name}")
            # A new client is seen by this side first: a request sent before the server has
            # matched it is dropped. Our services are idempotent (plan, estop, reset, parameters),
            # so an unanswered request is sent again every RESEND_S until the deadline.
            deadline = time.monotonic() + timeout_s
            while True:
                future = client.call_async(request)
                resend = min(deadline, time.monotonic() + RESEND_S)
                wait_until(lambda: future.done() or time.monotonic() > resend, timeout_s=timeout_s + 1.0,
                           what=f"the response of {name}")
                if future.done():
                    return future.result()
                client.remove_pending_request(future)
                if time.monotonic() >= deadline:
                    raise GraphError(f"timed out after {timeout_s:g} s waiting for the response of {name}")
        finally:
            self.node.destroy_client(client)

    def service_ready(self, srv_type: Any, name: str) -> bool:
        client = self.node.create_client(srv_type, name)
        try:
            return bool(client.service_is_ready())
        finally:
            self.node.destroy_client(client)

    def trigger(self, name: str, *, timeout_s: float = 5.0) -> tuple[bool, str]:
        from std_srvs.srv import Trigger

        resp = self.call(Trigger, name, Trigger.Request(), timeout_s=timeout_s)
        return bool(resp.success), str(resp.message)

    # ----------------------------------------------------------------- lifecycle
    def lifecycle_state(self, node_name: str, *, timeout_s: float = 5.0) -> str:
        from lifecycle_msgs.srv import GetState

        resp = self.call(GetState, f"/{node_name}/get_state", GetState.Request(), timeout_s=timeout_s)
        return str(resp.current_state.label)

    def lifecycle_transition(self, node_name: str, transition: str, *, timeout_s: float = 10.0) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        ids = {
            "configure": Transition.TRANSITION_CONFIGURE,
            "activate": Transition.TRANSITION_ACTIVATE,
            "deactivate": Transition.TRANSITION_DEACTIVATE,
            "cleanup": Transition.TRANSITION_CLEANUP,
            "shutdown": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
        }
        req = ChangeState.Request()
        req.transition.id = ids[transition]
        resp = self.call(ChangeState, f"/{node_name}/change_state", req, timeout_s=timeout_s)
        return bool(resp.success)

    # -------------------------------------------------------------------- topics
    def latest(self, topic: str, type_name: str | None = None, *, qos: Any = 10) -> "Latest":
        msg_type = import_type(type_name or TOPIC_TYPES[topic])
        latest = Latest()
        latest.subscription = self.node.create_subscription(msg_type, topic, latest.put, qos)
        return latest

    def node_names(self) -> list[str]:
        return [n for n in self.node.get_node_names() if not n.startswith("needle_cli")]


class Latest:
    """Holds the last message of a subscription and how many have arrived."""

    def __init__(self) -> None:
        self.msg: Any = None
        self.subscription: Any = None  # the rclpy subscription filling it (destroy it to stop)
        self.count = 0
        self.stamp_monotonic = 0.0
        self._lock = threading.Lock()

    def put(self, msg: Any) -> None:
        with self._lock:
            self.msg = msg
            self.count += 1
            self.stamp_monotonic = time.monotonic()
