"""The ``hardware_sim`` node: the rig's two motors and their drivers, simulated.

Wires :class:`needle_core.motor_sim.HardwareModel` to ROS; all the work is in the model.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from needle_core import realtime
from needle_core.chunking import is_link_probe_msg
from needle_core.errors import NeedleError
from needle_core.heap import freeze_startup_heap
from needle_core.stop_signal import quiet_sigint
from needle_core.motor_sim import HardwareModel
from needle_core.profiles import load_profile
from needle_interfaces.msg import StageLoad, StepPulseTrain
from needle_ros.spinner import NodeSpinner

from .hardware_conversions import (
    abort_done_msg,
    abort_from_msg,
    chunk_from_msg,
    diagnostics_msg,
    fill_executed,
    fill_joint_state,
    link_answer_msg,
    load_from_msg,
)

__all__ = ["HardwareSimConfig", "HardwareSimNode", "main", "THRUST_MODELS"]

THRUST_MODELS = ("profile", "torque", "thesis_literal")


@dataclass(frozen=True)
class HardwareSimConfig:
    """Validated parameters of the node."""

    profile: str = "prototype"
    thrust_model: str = "profile"
    joint_state_rate_hz: float = 500.0
    diagnostics_rate_hz: float = 2.0
    executed_decimation: int = 1


def _check(name: str, value: object) -> str:
    """'' if the parameter value is acceptable, else the reason."""
    if name == "thrust_model" and value not in THRUST_MODELS:
        return f"thrust_model: got {value!r}, expected one of {', '.join(THRUST_MODELS)}"
    if name == "joint_state_rate_hz" and not (isinstance(value, float) and 1.0 <= value <= 2000.0):
        return f"joint_state_rate_hz: got {value!r}, expected 1..2000 Hz"
    if name == "executed_decimation" and not (isinstance(value, int) and not isinstance(value, bool)
                                              and 1 <= value <= 1000):
        return f"executed_decimation: got {value!r}, expected an integer 1..1000"
    if name == "diagnostics_rate_hz" and not (isinstance(value, float) and 0.1 <= value <= 50.0):
        return f"diagnostics_rate_hz: got {value!r}, expected 0.1..50 Hz"
    if name == "profile" and not (isinstance(value, str) and value):
        return f"profile: got {value!r}, expected a profile name or .yaml path"
    return ""


class HardwareSimNode(Node):
    """Simulated step/dir drivers, motors, mechanism and stage load.

    Parameters
    ----------
    profile : str
        Rig profile (``prototype``). Read once at start.
    thrust_model : str
        ``profile`` (the profile's own), ``torque`` or ``thesis_literal`` (Table 6.1's 0.53 N).
    joint_state_rate_hz : float
        Rate of ``/needle/joint_states`` (500 Hz): the tick of the simulation.
    executed_decimation : int
        ``/needle/motor_states_executed`` goes out on every this many ticks (1: every tick).
        No node of the graph reads it; an observer at rest checks does not need 500 Hz of it.
    diagnostics_rate_hz : float
    realtime_priority : int
        0 (default): the scheduling the process was started with; 1..99: ``SCHED_FIFO`` at that
        priority for every thread of the process, set once at start (``needle_core.realtime``).

    Subscribes
    ----------
    /needle/step_pulses : needle_interfaces/StepPulseTrain (reliable)
        Chunks of exact step times; every timing rule is checked on arrival. A link
        probe (no motor, no steps, trajectory id 0) is answered on /needle/step_link.
    /needle/step_abort : std_msgs/Header
        Drop queued steps at or after ``stamp`` of trajectories up to ``int(frame_id)``.
    /needle/stage_load : needle_interfaces/StageLoad
        Axial load on the stage (N); above the thrust, forward steps are lost.

    Publishes
    ---------
    /needle/joint_states : sensor_msgs/JointState
        Executed joints (insertion, theta2, ...) through the mechanism with backlash.
    /needle/motor_states_executed : sensor_msgs/JointState
        ``stage``/``swim``: steps executed (position), steps/s (velocity), steps lost (effort).
    /needle/step_abort_done : sensor_msgs/JointState (reliable)
        One per abort, with the abort's header: ``stage``/``swim`` net steps executed at or
        after the cut because the abort came late (position), and how many (effort). The
        driver adds them to its count, as a host reads a controller's step counter after a stop.
    /needle/step_link : std_msgs/Header (reliable)
        One answer per link probe: its stamp, and its ``sequence`` as ``frame_id``. It tells
        the driver that this reader has matched its writer, so steps sent now arrive
        (``needle_driver.link``).
    /diagnostics : diagnostic_msgs/DiagnosticArray
        Every violation count, stall, steps received/executed/lost.
    """

    def __init__(self) -> None:
        super().__init__("hardware_sim")
        self.declare_parameter("profile", "prototype", ParameterDescriptor(description="rig profile name or path", read_only=True))
        self.declare_parameter("thrust_model", "profile", ParameterDescriptor(
            description="profile | torque | thesis_literal", read_only=True))
        self.declare_parameter("joint_state_rate_hz", 500.0, ParameterDescriptor(
            description="joint state rate (Hz)", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=1.0, to_value=2000.0)]))
        self.declare_parameter("executed_decimation", 1, ParameterDescriptor(
            description="/needle/motor_states_executed on every this many ticks", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)]))
        self.declare_parameter("diagnostics_rate_hz", 2.0, ParameterDescriptor(
            description="diagnostics rate (Hz)", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.1, to_value=50.0)]))
        self.declare_parameter(realtime.PARAMETER_NAME, 0, ParameterDescriptor(
            description=realtime.PARAMETER_TEXT, read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=realtime.PRIORITY_MAX, step=1)]))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        values = {n: self.get_parameter(n).value for n in ("profile", "thrust_model", "joint_state_rate_hz",
                                                             "diagnostics_rate_hz", "executed_decimation")}
        for n, v in values.items():
            problem = _check(n, v)
            if problem:
                raise NeedleError(problem)
        self.realtime_priority = self.get_parameter(realtime.PARAMETER_NAME).value
        self.config = HardwareSimConfig(**values)
        profile = load_profile(self.config.profile)
        tm = None if self.config.thrust_model == "profile" else self.config.thrust_model
        self.thrust_model = tm or profile.stage.thrust_model
        self.model = HardwareModel(profile=profile, thrust_model=tm)
        self._last_violation = ""
        self._sender: bytes | None = None  # publisher GID of the step pulses (the driver in charge)
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(StepPulseTrain, "/needle/step_pulses", self._on_chunk, reliable)
        self.create_subscription(Header, "/needle/step_abort", self._on_abort, reliable)
        self.create_subscription(StageLoad, "/needle/stage_load", self._on_load, 10)
        self._joints_pub = self.create_publisher(JointState, "/needle/joint_states", 10)
        self._executed_pub = self.create_publisher(JointState, "/needle/motor_states_executed", 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._abort_done_pub = self.create_publisher(JointState, "/needle/step_abort_done", reliable)
        self._link_pub = self.create_publisher(Header, "/needle/step_link", reliable)
        # One message per tick topic, refilled every tick (publish serialises it at once);
        # both headers share one stamp, as one to_msg() per tick did.
        self._stamp = Time()
        self._joints_msg = JointState(header=Header(stamp=self._stamp))
        self._executed_msg = JointState(header=Header(stamp=self._stamp))
        self._ticks = 0
        self.create_timer(1.0 / self.config.joint_state_rate_hz, self._on_tick)
        self.create_timer(1.0 / self.config.diagnostics_rate_hz, self._publish_diagnostics)
        self.get_logger().info(
            f"hardware_sim: profile {profile.name}, stage thrust {self.model.thrust_n:.3g} N ({self.thrust_model})"
        )

    def _on_set_parameters(self, params: list) -> SetParametersResult:  # type: ignore[type-arg]
        for p in params:
            problem = _check(p.name, p.value)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_chunk(self, msg: StepPulseTrain, info: Any) -> None:
        now = self._now_s()
        # The arrival is when the middleware received the chunk (system clock), not when this
        # callback runs: a busy executor must not be mistaken for a late driver. Under
        # use_sim_time the middleware stamp is on another clock, so the node clock is used.
        arrived = now if self._sim_time else min(now, info["received_timestamp"] * 1e-9)
        # Steps due before this chunk's must execute first, so the load and order are right.
        self.model.advance(now)
        # A chunk from another publisher is a new driver (a restarted process): its trajectory
        # ids start again from 1 and must not be taken for those the old one aborted.
        gid = info.get("publisher_gid")
        sender = bytes(gid["data"]) if isinstance(gid, dict) and "data" in gid else None
        if sender is not None and sender != self._sender:
            if self._sender is not None:
                self.model.new_session()
                self.get_logger().info("step pulses from a new driver: trajectory ids start afresh")
            self._sender = sender
        if is_link_probe_msg(msg):
            self._link_pub.publish(link_answer_msg(msg))  # this reader has matched the driver: say so
            return
        found = self.model.receive(chunk_from_msg(msg), now_s=arrived)
        if found:
            self._last_violation = f"{found[0].kind}: {found[0].motor} trajectory {found[0].trajectory_id} " \
                                   f"chunk {found[0].sequence}: {found[0].message}"
            self.get_logger().error(
                f"{len(found)} violation(s) in {msg.motor} chunk {msg.sequence} of trajectory {msg.trajectory_id}: "
                + "; ".join(f"{v.kind}: {v.message}" for v in found[:5]) + (" ..." if len(found) > 5 else "")
            )
            self._publish_diagnostics()

    def _on_abort(self, msg: Header) -> None:
        at_s, tid = abort_from_msg(msg)
        self.model.advance(min(self._now_s(), at_s))
        result = self.model.abort(at_s=at_s, trajectory_id=tid)
        self._abort_done_pub.publish(abort_done_msg(at_s, tid, result))
        self.get_logger().info(
            f"abort from t = {at_s:.6f} s (trajectories <= {tid}): {result.dropped} queued step(s) dropped")
        if result.late_steps:
            self._last_violation = f"abort_late: {result.message}"
            self.get_logger().error(self._last_violation)
            self._publish_diagnostics()

    def _on_load(self, msg: StageLoad) -> None:
        force = load_from_msg(msg)
        if not math.isfinite(force):
            self.get_logger().warning(f"stage_load.force: got {force!r}, ignored (must be finite)")
            return
        self.model.advance(self._now_s())
        was = self.model.stalled
        self.model.set_load(force)
        stalled = self.model.load_force_n > self.model.thrust_n
        if stalled != was:
            self.get_logger().warning(
                f"stage load {force:.3g} N {'exceeds' if stalled else 'is within'} the thrust "
                f"{self.model.thrust_n:.3g} N ({self.thrust_model}): forward steps "
                f"{'are lost' if stalled else 'execute again'}"
            )

    def _on_tick(self) -> None:
        ns = self.get_clock().now().nanoseconds
        self.model.advance(ns * 1e-9)
        self._stamp.sec, self._stamp.nanosec = divmod(ns, 1_000_000_000)
        self._joints_pub.publish(fill_joint_state(self._joints_msg, self.model.joint_sample()))
        if self._ticks % self.config.executed_decimation == 0:
            self._executed_pub.publish(fill_executed(self._executed_msg, self.model))
        self._ticks += 1

    def _publish_diagnostics(self) -> None:
        self._diag_pub.publish(diagnostics_msg(self.model, stamp=self.get_clock().now().to_msg(),
                                               thrust_model=self.thrust_model, last_violation=self._last_violation))


def main(args: list[str] | None = None) -> None:
    quiet_sigint()  # a Ctrl-C stops the node through rclpy's handler only (needle_core.stop_signal)
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = HardwareSimNode()
        freeze_startup_heap()  # full collector passes then skip start-up's objects (needle_core.heap)
        realtime.apply_at_start(node.realtime_priority, node.get_logger())
        # One wait set, no executor: its per-wake cost is most of this node's CPU at ~700 wakes
        # a second (ticks, chunks, loads); needle_ros.spinner, bench_executor.
        spinner = NodeSpinner(node)
        try:
            spinner.spin()
        finally:
            spinner.destroy()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (NeedleError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        # A bad parameter stops the node before it starts, with one line naming it.
        sys.stderr.write(f"hardware_sim: {exc}\n")
        code = 2
    except Exception:
        # A stop signal shuts the context down at once. A callback under way can then fail
        # ("publisher's context is invalid"), or the executor's take of a message (pybind11's
        # "Unable to convert call argument"). That is a normal stop, not a crash.
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if code:
        raise SystemExit(code)


if __name__ == "__main__":
    main()
