"""The ``planner`` node: targets to trajectories, open or closed loop.

Three tiers: ``needle_core.planning`` does the work (``Planner``,
``InsertionController``), :class:`PlannerNode` only wires it to ROS, and
:func:`main` spins it. Messages are converted in ``conversions.py``.
"""

from __future__ import annotations

import math
import os
import threading
import time
import traceback
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PoseStamped
from needle_core import realtime
from needle_ros.spinner import NodeSpinner
from needle_core.clock_watch import ClockWatch
from needle_core.errors import NeedleError
from needle_core.heap import freeze_startup_heap
from needle_core.lifeline import Lifeline, lifeline_name
from needle_core.planning import Planner, PlannerConfig, STRATEGIES
from needle_core.planning.closed_loop import ControllerConfig, InsertionController, Observation, StepOutput
from needle_core.stop_signal import quiet_sigint
from needle_interfaces.action import Insert
from needle_interfaces.srv import PlanInsertion
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.duration import Duration
from rclpy.qos import LivelinessPolicy, QoSProfile, QoSReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from . import conversions as cv
from .trajectory_wire import hermite_to_cdr

__all__ = ["PlannerNode", "main", "PARAMETERS"]

MODES = ("open_loop", "closed_loop")
DRIVER_STOP_MARK = "queued step(s) dropped; holding position"  # the driver's event when it aborts a trajectory
MATCH_SETTLE_S = 0.5  # a goal's first trajectory waits this long after the newest subscriber match
TRAJECTORY_QUEUE_DEPTH = 100  # /needle/joint_trajectory's history: the driver's queue (0.5 s at 200 Hz)
WATCHDOG_MARK = "watchdog:"  # the driver's stop events that say it lost this node, not that it refused to go on
RESUME_WAIT_S = 0.1  # after a watchdog stop, the re-plan waits this long for the motors to settle at rest (s)
# ... and for the driver's event that its count is final (the hardware reported what ran past the cut);
# the driver gives up waiting for that report after 0.5 s (its STOP_CONFIRM_TIMEOUT_S), so this bounds it.
STOP_SETTLED_MARK = "stop settled:"
RESUME_MAX_WAIT_S = 0.7
# A goal that reached its target reports it once the driver has run its last trajectory: the driver
# joins a correction after the steps it already sent (up to lead_s ahead), so the motion can end
# after the plan did. The driver's events say so ("accepted trajectory", "... complete; holding
# position"); without them the goal reports after this long (s).
FINISH_WAIT_S = 1.0
DRIVER_ACCEPTED_MARK = "accepted trajectory"
DRIVER_REJECTED_MARK = "rejected"
DRIVER_DONE_MARK = "complete; holding position"
# A goal's motion ended early because the driver refused a correction and ran the trajectory before it
# to its end: the goal re-plans from rest, as after a watchdog stop.
REFUSED_STOP_MARK = "the driver ran its trajectory to the end after refusing a correction: "
RESUME_STRETCH = (1.0, 1.25, 1.6, 2.0, 3.0)  # the re-plan's duration: the time left, stretched until it plans

# name: (default, description, (low, high) or choices)
PARAMETERS: dict[str, tuple[Any, str, Any]] = {
    "profile": ("prototype", "rig profile name or YAML path (changed only while no goal runs)", None),
    "insertion_speed_mps": (0.003, "tip speed that sets default durations (m/s); thesis 3 mm/s", (1e-5, 0.02)),
    "control_rate_hz": (20.0, "monitoring rate (Hz): a goal's checks and, closed loop, a due correction from a "
                        "tip pose that came before it fell due", (10.0, 200.0)),
    "feedback_rate_hz": (20.0, "action feedback rate (Hz); at most control_rate_hz", (1.0, 200.0)),
    "replan_period_s": (0.2, "closed loop: time between corrections (s)", (0.005, 5.0)),
    "goal_tolerance_m": (5e-4, "success radius around the target (m)", (1e-6, 0.01)),
    "correction_deadband_m": (1e-6, "closed loop: a due correction whose aim moved less than this is not "
                              "published (m); 0 publishes every one", (0.0, 1e-3)),
    "stale_pose_timeout_s": (0.5, "closed loop: a tip pose older than this holds the rig (s)", (0.02, 10.0)),
    "max_hold_s": (2.0, "closed loop: holding longer than this aborts (s)", (0.1, 60.0)),
    "splice_lead_s": (0.1, "a new trajectory starts this long after it is computed (s)", (0.0, 1.0)),
    "liveliness_lease_s": (0.05, "DDS liveliness lease offered on /needle/joint_trajectory, so the driver's "
                           "watchdog sees this node die within its source_lease_s (s)", (0.005, 10.0)),
    "max_watchdog_resumes": (3, "a goal whose motion the driver's watchdog stopped while this node was alive (a "
                             "late liveliness assertion) re-plans from rest this many times, then aborts", (0, 100)),
    "driver_timeout_s": (1.0, "a goal aborts when /needle/motor_states, seen before, stop this long (s)", (0.05, 30.0)),
    "settle_timeout_s": (3.0, "time after the planned end to reach the tolerance (s)", (0.1, 60.0)),
    "consumer_timeout_s": (3.0, "a goal waits this long for the trajectory subscribers (s)", (0.0, 60.0)),
    "min_trajectory_subscribers": (1, "matched subscribers of /needle/joint_trajectory a goal waits for", (1, 16)),
    "trajectory_consumer": ("", "node whose /needle/joint_trajectory subscription a goal waits for, by name "
                            "(the driver); '' = count subscribers only", None),
    "mode": ("open_loop", "default loop; a goal with closed_loop=true always runs closed loop", MODES),
    "default_strategy": ("cubic", "strategy used when a request's strategy is ''", STRATEGIES),
    "compensate_backlash": (True, "closed loop, coupled rigs: model the swim motor's play (mechanism "
                            "backlash_rad) in each correction; false: the rigid mechanism", None),
}


def _descriptor(name: str) -> ParameterDescriptor:
    default, text, rng = PARAMETERS[name]
    if isinstance(default, bool):
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_BOOL, description=text,
                                   dynamic_typing=True)
    if isinstance(default, int):
        lo, hi = rng
        return ParameterDescriptor(
            name=name, type=ParameterType.PARAMETER_INTEGER, description=text, dynamic_typing=True,
            integer_range=[IntegerRange(from_value=lo, to_value=hi, step=1)],
        )
    if isinstance(default, float):
        lo, hi = rng
        return ParameterDescriptor(
            name=name, type=ParameterType.PARAMETER_DOUBLE, description=text, dynamic_typing=True,
            floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)],
        )
    extra = f"one of {', '.join(rng)}" if rng else ""
    # dynamic_typing: a value of the wrong type reaches check_parameter, whose refusal names the
    # parameter (rclpy's own type check answers "Wrong parameter type" without saying which).
    return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING, description=text,
                               additional_constraints=extra, dynamic_typing=True)


def check_parameter(name: str, value: Any) -> str | None:
    """The reason ``value`` is not acceptable for ``name``, or None."""
    if name not in PARAMETERS:
        return None
    default, _, rng = PARAMETERS[name]
    if isinstance(default, bool):
        return None if isinstance(value, bool) else f"{name}: got {value!r}, expected true or false"
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"{name}: got {value!r}, expected an integer"
        lo, hi = rng
        if not lo <= value <= hi:
            return f"{name}: {value} is outside {lo}..{hi}"
        return None
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{name}: got {value!r}, expected a number"
        v = float(value)
        lo, hi = rng
        if not math.isfinite(v):
            return f"{name}: got {v!r}, must be finite"
        if v < lo:
            return f"{name}: {v:g} is below limit {lo:g} by {lo - v:.3g}"
        if v > hi:
            return f"{name}: {v:g} exceeds limit {hi:g} by {v - hi:.3g}"
        return None
    if not isinstance(value, str):
        return f"{name}: got {value!r}, expected a string"
    if rng and value not in rng:
        return f"{name}: got {value!r}, expected one of {', '.join(rng)}"
    return None


class PlannerNode(Node):
    """Plans needle insertions and runs them, open or closed loop.

    Parameters
    ----------
    profile (str, prototype), insertion_speed_mps (0.003), control_rate_hz (20), feedback_rate_hz (20),
    replan_period_s (0.2), goal_tolerance_m (5e-4), correction_deadband_m (1e-6), stale_pose_timeout_s (0.5),
    max_hold_s (2.0), splice_lead_s (0.1), liveliness_lease_s (0.05), settle_timeout_s (3.0), consumer_timeout_s (3.0),
    min_trajectory_subscribers (1),
    mode (open_loop | closed_loop), default_strategy (cubic | spline | wave | min_energy),
    compensate_backlash (true).
    Ranges in ``PARAMETERS``; a rejected set names the parameter and the limit.
    realtime_priority (0; read-only): 1..99 puts every thread of the process on ``SCHED_FIFO`` at
    that priority once at start (``needle_core.realtime``); 0 keeps the scheduling it was started with.

    Subscriptions
    -------------
    /needle/motor_states (sensor_msgs/JointState: the driver's commanded steps, which goals are planned from), /needle/joint_states (sensor_msgs/JointState; the newest taken when an observation is made, on the
    planner_samples node: see NewestMessage), /needle/tip_pose
    (geometry_msgs/PoseStamped), /diagnostics (diagnostic_msgs/DiagnosticArray:
    status 'driver', key 'estop_latched'), /needle/driver_events (std_msgs/String: the driver's
    stops, and its 'stop settled:' event a watchdog re-plan waits for).

    Publications
    ------------
    /needle/joint_trajectory (trajectory_msgs/JointTrajectory, reliable, depth 100):
    positions and velocities at every point; header.stamp is the trajectory's
    start, and a trajectory replaces the running one from that instant.

    Lifeline
    --------
    ``needle-lifeline/<domain>/pid-<pid & 0xffff>`` (``needle_core.lifeline``): a Unix
    socket the kernel closes when this process ends, which the driver on this host watches.

    Services
    --------
    /needle/plan (needle_interfaces/srv/PlanInsertion): plan only.

    Actions
    -------
    /needle/insert (needle_interfaces/action/Insert): plan, publish, monitor,
    correct. One goal at a time: a goal that arrives while another runs (or
    while the rig is e-stopped, or with bad fields) is accepted only to be
    aborted at once with ``message`` "rejected: <reason>" (a ROS 2 goal
    response cannot carry a reason).
    """

    def __init__(self) -> None:
        super().__init__("planner")
        for name in PARAMETERS:
            self.declare_parameter(name, PARAMETERS[name][0], _descriptor(name))
        self.declare_parameter(realtime.PARAMETER_NAME, 0, ParameterDescriptor(
            description=realtime.PARAMETER_TEXT, read_only=True, type=ParameterType.PARAMETER_INTEGER,
            integer_range=[IntegerRange(from_value=0, to_value=realtime.PRIORITY_MAX, step=1)]))
        values = {n: self.get_parameter(n).value for n in PARAMETERS}
        for n, v in values.items():
            reason = check_parameter(n, v)
            if reason:
                raise NeedleError(reason)
        self.realtime_priority = self.get_parameter(realtime.PARAMETER_NAME).value
        self._values = values
        self._planner = self._make_planner(values)
        self._lock = threading.Lock()
        self._active: Any = None
        self._q: np.ndarray | None = None
        self._motor_steps: tuple[float, float] | None = None
        self._motor_ns: int | None = None  # arrival of the last /needle/motor_states (node clock)
        self._q_ns: int | None = None
        self._tip: np.ndarray | None = None
        self._tip_ns: int | None = None
        self._tip_rx_ns: int | None = None  # when the newest tip pose was taken (this node's clock)
        self._estop: bool | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._run_lock = threading.Lock()
        self._goal_run: _GoalRun | None = None
        reentrant = ReentrantCallbackGroup()
        # The measurements (500 Hz joint states and tip poses) arrive on a second node of this
        # process, spun by its own single-threaded executor (see main): rclpy's
        # MultiThreadedExecutor costs a thread-pool hand-off and wait-set rebuilds per message,
        # which at these rates took half a core; the services and the action stay here.
        # Its own arguments only: a launcher's "-r __node:=<name>" renames this node, not that one;
        # its topics are named as this node resolves them, so the command line's remaps hold.
        # It is spun by a NodeSpinner on the inputs thread, with no parameter or type-description
        # services: the parameters are the planner's, on its own node.
        self.inputs = rclpy.create_node(
            f"{self.get_name()}_inputs", context=self.context, use_global_arguments=False,
            start_parameter_services=False,
            parameter_overrides=[Parameter("start_type_description_service", Parameter.Type.BOOL, False)])
        topic = self.resolve_topic_name
        self.inputs.create_subscription(JointState, topic("/needle/motor_states"), self._on_motor_states,
                                        qos_profile_sensor_data)
        # The 500 Hz joint states are only ever read as "the newest": they are taken when an
        # observation is made, from a subscription no executor waits on (its own node, never
        # spun), so they cost no wake-up per message.
        # No parameter services on it: nothing would answer them.
        self.samples = rclpy.create_node(f"{self.get_name()}_samples", context=self.context,
                                         use_global_arguments=False, start_parameter_services=False)
        self._joint_states = NewestMessage(self.samples, JointState, topic("/needle/joint_states"))
        self._tip_poses = self.inputs.create_subscription(PoseStamped, topic("/needle/tip_pose"), self._on_tip_pose,
                                                          qos_profile_sensor_data)
        # The driver says when it stops a trajectory itself (watchdog, e-stop, clock, deactivate):
        # the goal then ends with that reason instead of sending corrections nothing runs.
        self._driver_stop: str | None = None
        self._stops_settled = 0  # the driver's "stop settled:" events seen
        self._settled_before_stop = 0  # ... when the last stop event came
        # Whether the driver runs what this node sent last: its answers (accepted / rejected)
        # counted, and whether the newest of its accept / complete / stop events was an accept.
        self._driver_answers = 0
        self._answers_at_publish = 0
        self._refused: str | None = None  # the driver's newest answer, when it was a refusal
        self._driver_moving = False
        self.inputs.create_subscription(String, topic("/needle/driver_events"), self._on_driver_event,
                                        QoSProfile(depth=50, reliability=QoSReliabilityPolicy.RELIABLE))
        # Best effort matches both reliable and best-effort publishers of the inputs.
        self.inputs.create_subscription(DiagnosticArray, topic("/diagnostics"), self._on_diagnostics,
                                        qos_profile_sensor_data)
        # As deep as the driver's queue (needle_driver.node.TRAJECTORY_QUEUE_DEPTH): a reliable
        # writer keeps only its last `depth` messages for a reader that has not taken them, so
        # a driver without the CPU for a while still finds the plan its corrections splice onto.
        traj_qos = QoSProfile(depth=TRAJECTORY_QUEUE_DEPTH, reliability=QoSReliabilityPolicy.RELIABLE)
        # An offered lease no longer than the driver's requested one keeps the two
        # compatible and lets the driver trip its watchdog when this process dies.
        traj_qos.liveliness = LivelinessPolicy.AUTOMATIC
        traj_qos.liveliness_lease_duration = Duration(seconds=float(self.get_parameter("liveliness_lease_s").value))
        # When a subscriber last matched (steady s): DDS matches the two sides one at a time, and a
        # volatile reader that has not yet matched this writer drops what it sends, so a goal's
        # first trajectory waits MATCH_SETTLE_S after the newest match (see _wait_for_consumer).
        self._matched_at_s = -math.inf
        self._traj_pub = self.create_publisher(
            JointTrajectory, "/needle/joint_trajectory", traj_qos,
            event_callbacks=PublisherEventCallbacks(matched=self._on_matched))
        # On this host the driver also watches this process's lifeline (a Unix socket the kernel
        # closes when the process ends, kill -9 included): it sees a death at once, where the
        # lease above takes its whole length (and remains the watch across hosts).
        self._lifeline = Lifeline(lifeline_name(os.getpid(), domain_id=self.context.get_domain_id()))
        if self._lifeline.problem:
            self.get_logger().warning(f"{self._lifeline.problem}; the driver watches the DDS lease alone")
        self.create_service(PlanInsertion, "/needle/plan", self._on_plan, callback_group=reentrant)
        self._action = ActionServer(
            self, Insert, "/needle/insert", self._execute, callback_group=reentrant,
            goal_callback=self._on_goal, cancel_callback=lambda _h: CancelResponse.ACCEPT,
        )
        # The ROS clock checked against the host's steady clock: a jump back aborts the goal,
        # a stall is reported (see needle_core.clock_watch).
        self._clock_watch = ClockWatch()
        self._clock_fault: str | None = None
        self.create_timer(0.05, self._check_clock, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"planner ready: profile {self._planner.profile.name}, mode {values['mode']}")

    # ------------------------------------------------------------------ parameters

    @staticmethod
    def _make_planner(values: dict[str, Any]) -> Planner:
        return Planner(config=PlannerConfig(profile=values["profile"], insertion_speed_mps=values["insertion_speed_mps"],
                                            default_strategy=values["default_strategy"]))

    def _on_set_parameters(self, params: list[Parameter[Any]]) -> SetParametersResult:
        proposed = dict(self._values)
        for p in params:
            reason = check_parameter(p.name, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            if p.name in proposed:
                proposed[p.name] = p.value
        if proposed["profile"] != self._values["profile"] and self._active is not None:
            return SetParametersResult(successful=False, reason="profile: cannot change while an insertion runs")
        try:
            planner = self._make_planner(proposed)
        except NeedleError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._values, self._planner = proposed, planner
        return SetParametersResult(successful=True)

    def _check_clock(self) -> None:
        ev = self._clock_watch.sample(self._now_ns() * 1e-9, time.monotonic())
        if ev is None:
            return
        running = self._goal_run is not None
        if ev.kind == "backwards":
            self.get_logger().error(f"{ev.message}: " + ("the insertion is aborted" if running else "no goal running"))
            if running:
                self._clock_fault = ev.message
        elif ev.kind == "stalled":
            self.get_logger().warning(ev.message + (": the insertion waits on it" if running else ""))
        else:
            self.get_logger().info(ev.message)

    # ------------------------------------------------------------------ inputs

    def _now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _take_joint_state(self) -> None:
        """The newest /needle/joint_states message, if one came since the last take, becomes ``_q``."""
        with self._lock:
            msg = self._joint_states.take()
            if msg is None:
                return
            q = cv.joint_state_to_q(msg, self._planner.profile.joint_names)
            if q is None:
                return
            stamp = cv.time_to_ns(msg.header.stamp)
            self._q, self._q_ns = q, stamp if stamp > 0 else self._now_ns()

    def _on_tip_pose(self, msg: PoseStamped) -> None:
        # Poses that queued behind this one while the thread was busy (a correction, a wait
        # for the CPU): the newest is the one to correct from.
        sub = self._tip_poses
        while True:
            with sub.handle:
                newer = sub.handle.take_message(sub.msg_type, sub.raw)
            if newer is None:
                break
            msg = newer[0]
        got = cv.pose_stamped_to_xy(msg)
        if got is None:
            return
        rx = self._now_ns()
        with self._lock:
            self._tip, self._tip_ns, self._tip_rx_ns = got[0], got[1] if got[1] > 0 else rx, rx
        run = self._goal_run
        if run is not None:
            # A due correction is computed now, from this pose, not at the next control tick.
            run.advance(feedback=False, only_if_due=True)

    def destroy_node(self) -> None:
        # Also after a constructor that failed part-way (a bad parameter override at start-up):
        # what it did not create is not there to close.
        lifeline = getattr(self, "_lifeline", None)
        if lifeline is not None:
            lifeline.close()
        samples = getattr(self, "samples", None)
        if samples is not None:
            samples.destroy_node()
        super().destroy_node()

    def _on_driver_event(self, msg: String) -> None:
        text = msg.data
        if text.startswith(DRIVER_ACCEPTED_MARK):
            self._driver_answers += 1
            self._driver_moving = True
            self._refused = None
        elif text.startswith(DRIVER_REJECTED_MARK):
            self._driver_answers += 1
            self._refused = text
        if DRIVER_DONE_MARK in text or DRIVER_STOP_MARK in text:
            self._driver_moving = False
        if text.startswith(STOP_SETTLED_MARK):
            self._stops_settled += 1
        elif DRIVER_STOP_MARK in text and self._goal_run is not None:
            self._driver_stop = text
            self._settled_before_stop = self._stops_settled
        elif DRIVER_DONE_MARK in text and self._refused is not None and self._goal_run is not None:
            # The driver ran an older trajectory to its end because it refused the correction
            # after it: the plan this node corrects from is not what ran. Re-plan from rest.
            self._driver_stop = f"{REFUSED_STOP_MARK}{self._refused}"

    def driver_at_rest(self) -> bool:
        """The driver answered the last trajectory this node sent and has run it to its end."""
        return self._driver_answers > self._answers_at_publish and not self._driver_moving

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        latched = cv.estop_latched(msg)
        if latched is not None:
            self._estop = latched

    def _on_motor_states(self, msg: JointState) -> None:
        counts = dict(zip(msg.name, msg.position))
        if "stage" in counts and "swim" in counts and all(np.isfinite([counts["stage"], counts["swim"]])):
            with self._lock:
                self._motor_steps = (float(counts["stage"]), float(counts["swim"]))
                self._motor_ns = self._now_ns() or None

    def _start_observation(self, epoch_ns: int, planner: Any) -> Observation:
        """The observation a goal is planned from: the driver's commanded motor
        positions where known. The joint states carry the mechanism's backlash,
        which no motor angle reproduces, and the driver checks a new trajectory's
        start against what it commanded."""
        obs = self._observe(epoch_ns)
        with self._lock:
            steps = self._motor_steps
        prof = planner.profile
        if steps is None or obs.q is None:
            return obs
        q = obs.q.copy()
        q[0] = steps[0] * prof.stage.units_per_step
        if prof.coupled:
            from needle_core.mechanism import BarMechanism

            q[1:] = BarMechanism.from_profile(prof).joint_angles(steps[1] * prof.swim.units_per_step)
        return obs._replace(q=q)

    def driver_silence(self, limit_s: float) -> str | None:
        """Why the driver looks gone, or None: its /needle/motor_states, seen before, stopped."""
        with self._lock:
            last = self._motor_ns
        if last is None:
            return None
        age = (self._now_ns() - last) * 1e-9
        if age <= limit_s:
            return None
        return (f"driver lost: no /needle/motor_states for {age:.3g} s (driver_timeout_s {limit_s:g} s); "
                f"is the driver running?")

    def _observe(self, epoch_ns: int) -> Observation:
        self._take_joint_state()
        now = self._now_ns()
        with self._lock:
            q, q_ns, tip, tip_ns, tip_rx_ns = self._q, self._q_ns, self._tip, self._tip_ns, self._tip_rx_ns

        def rel(ns: int | None) -> float | None:
            return None if ns is None else (ns - epoch_ns) * 1e-9

        return Observation((now - epoch_ns) * 1e-9, None if q is None else q.copy(), rel(q_ns),
                           None if tip is None else tip.copy(), rel(tip_ns), rel(tip_rx_ns))

    # ------------------------------------------------------------------ service

    def _on_plan(self, request: PlanInsertion.Request, response: PlanInsertion.Response) -> PlanInsertion.Response:
        try:
            planner = self._planner
            self._take_joint_state()
            with self._lock:
                start_q = None if self._q is None else self._q.copy()
            if start_q is not None:
                lim = planner.profile.limits
                start_q = np.clip(start_q, lim.position_min, lim.position_max)
            result = planner.plan(cv.plan_request_from_fields(request.target, request.duration, request.strategy, start_q))
            response.success, response.message = result.success, result.message
            if result.planned is not None:
                stamp = self._now_ns()
                p = result.planned
                response.trajectory = cv.hermite_to_msg(p.joint_names, p.joints, stamp_ns=stamp)
                response.tip_path = cv.tip_path_to_pose_array(p.tip_xy_m, p.tip_heading_rad, stamp_ns=stamp)
                response.bending_energy = float(p.bending_energy_j)
        except Exception as exc:  # the node must survive any request; the reason goes back to the caller
            self.get_logger().error(f"/needle/plan failed: {traceback.format_exc()}")
            response.success, response.message = False, f"internal error: {type(exc).__name__}: {exc}"
        return response

    # ------------------------------------------------------------------ action

    def _publish(self, out: StepOutput, epoch_ns: int) -> None:
        if out.publish is not None:
            self._answers_at_publish = self._driver_answers
            stamp = epoch_ns + int(round(out.publish.t0_s * 1e9))
            # As bytes: the message hermite_to_msg builds, serialised without a Python object per knot.
            self._traj_pub.publish(hermite_to_cdr(self._planner.profile.joint_names, out.publish.joints,
                                                  stamp_ns=stamp, frame_id=cv.FRAME_ID))

    def _feedback(self, goal_handle: Any, out: StepOutput) -> None:
        fb = Insert.Feedback()
        fb.tip = cv.xy_to_pose(out.feedback.tip_xy_m, out.feedback.heading_rad)
        fb.distance_to_target = float(out.feedback.distance_m)
        fb.phase = out.feedback.phase.value
        fb.progress = float(out.feedback.progress)
        goal_handle.publish_feedback(fb)

    @staticmethod
    def _result(success: bool, message: str, tip: Any = None, error: float = math.nan, duration: float = 0.0) -> Insert.Result:
        res = Insert.Result(success=success, message=message, error=float(error), duration=float(duration))
        if tip is not None:
            res.final_tip = Point(x=float(tip[0]), y=float(tip[1]), z=0.0)
        return res

    def _refuse(self, goal_handle: Any, reason: str) -> Insert.Result:
        self.get_logger().warning(f"insert goal rejected: {reason}")
        goal_handle.abort()
        return self._result(False, f"rejected: {reason}")

    def _goal_problem(self, goal: Insert.Goal) -> str | None:
        if self._estop:
            return "e-stop latched (diagnostics 'driver' estop_latched = true): release it first"
        try:
            self._planner.validate(cv.plan_request_from_fields(goal.target, goal.duration, "", None))
        except NeedleError as exc:
            return str(exc)
        return None

    def _wait_for_consumer(self, gate: threading.Event, timeout_s: float, count: int) -> str | None:
        """None once /needle/joint_trajectory has ``count`` matched subscribers, else the reason.

        A trajectory published before the driver has matched the publisher is lost (reliable,
        volatile), so a goal does not start until its consumers are listening.
        """
        deadline = time.monotonic() + timeout_s
        while self._now_ns() <= 0:  # use_sim_time and no /clock message yet: time 0 is no time
            if time.monotonic() > deadline:
                return f"no /clock message after consumer_timeout_s {timeout_s:g} s (use_sim_time is true)"
            gate.wait(0.01)
        while (have := self._traj_pub.get_subscription_count()) < count:
            if time.monotonic() > deadline:
                return (f"no subscriber on /needle/joint_trajectory after consumer_timeout_s {timeout_s:g} s "
                        f"({have} matched, min_trajectory_subscribers {count}; is the driver running?)")
            gate.wait(0.01)
        consumer = str(self._values["trajectory_consumer"])
        while consumer and not any(i.node_name == consumer
                                   for i in self.get_subscriptions_info_by_topic("/needle/joint_trajectory")):
            if time.monotonic() > deadline:
                return (f"node {consumer!r} (trajectory_consumer) has no subscription on /needle/joint_trajectory "
                        f"after consumer_timeout_s {timeout_s:g} s; is it running and active?")
            gate.wait(0.01)
        gate.wait(max(0.0, self._matched_at_s + MATCH_SETTLE_S - time.monotonic()))
        return None

    def _on_matched(self, info: Any) -> None:
        if info.current_count_change > 0:
            self._matched_at_s = time.monotonic()

    def _on_goal(self, goal: Insert.Goal) -> GoalResponse:
        # Every goal is accepted here and judged in _run, which can say why it is refused. The
        # line says the request arrived: a goal whose acceptance never reached its client
        # (seen once in 50 soak insertions) is then told apart from one that never came.
        t = goal.target
        self.get_logger().info(f"insert goal received: target ({t.x:.4g}, {t.y:.4g}) m, duration {goal.duration:g} s, "
                               f"closed_loop {bool(goal.closed_loop)}")
        return GoalResponse.ACCEPT

    def _execute(self, goal_handle: Any) -> Insert.Result:
        try:
            return self._run(goal_handle)
        except Exception as exc:  # never let an exception kill the executor thread; report it
            self.get_logger().error(f"/needle/insert failed: {traceback.format_exc()}")
            with self._lock:
                if self._active is goal_handle:
                    self._active = None
            goal_handle.abort()
            return self._result(False, f"internal error: {type(exc).__name__}: {exc}")

    def _run(self, goal_handle: Any) -> Insert.Result:
        goal = goal_handle.request
        with self._lock:
            busy = self._active is not None
            if not busy:
                self._active = goal_handle
        if busy:
            return self._refuse(goal_handle, "another insertion is running; cancel it first")
        try:
            problem = self._goal_problem(goal)
            if problem:
                return self._refuse(goal_handle, problem)
            return self._monitor(goal_handle, goal)
        finally:
            self._goal_run = None
            with self._lock:
                self._active = None

    def _monitor(self, goal_handle: Any, goal: Insert.Goal) -> Insert.Result:
        v = self._values
        closed = bool(goal.closed_loop) or v["mode"] == "closed_loop"
        cfg = ControllerConfig(
            closed_loop=closed, replan_period_s=v["replan_period_s"], goal_tolerance_m=v["goal_tolerance_m"],
            stale_pose_timeout_s=v["stale_pose_timeout_s"], splice_lead_s=v["splice_lead_s"],
            max_hold_s=v["max_hold_s"], settle_timeout_s=v["settle_timeout_s"],
            correction_deadband_m=v["correction_deadband_m"], compensate_backlash=v["compensate_backlash"],
        )
        planner = self._planner
        gate = threading.Event()
        waited = self._wait_for_consumer(gate, v["consumer_timeout_s"], v["min_trajectory_subscribers"])
        if waited is not None:
            goal_handle.abort()
            return self._result(False, waited)
        ctrl = InsertionController(planner=planner, target_xy_m=np.array([goal.target.x, goal.target.y]),
                                   duration_s=goal.duration, strategy="", config=cfg)
        epoch = self._now_ns()
        period = 1.0 / v["control_rate_hz"]
        # Feedback on its own grid: a terminal or an action client needs no 200 Hz of it, and
        # every message costs this process and each client a publish and a callback.
        feedback_period = max(1.0 / v["feedback_rate_hz"], period)
        self._clock_fault = self._driver_stop = self._refused = None
        run = _GoalRun(self, goal_handle, ctrl, epoch, self._start_observation(epoch, planner))
        self._goal_run = run
        out = run.out
        try:
            next_t = next_feedback = (self._now_ns() - epoch) * 1e-9
            while (o := out.outcome) is None:
                next_t += period
                gate.wait(max(0.0, next_t - (self._now_ns() - epoch) * 1e-9))
                feedback = next_t >= next_feedback - 1e-9
                if feedback:
                    next_feedback += feedback_period
                out = run.advance(feedback=feedback)
        finally:
            self._goal_run = None
        self._feedback(goal_handle, out)
        result = self._result(o.success, o.message, o.final_tip_xy_m, o.error_m, o.duration_s)
        if o.message == "cancelled":
            goal_handle.canceled()
        elif o.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        self.get_logger().info(f"insert goal finished: {o.message}")
        return result


class NewestMessage:
    """The newest message of a topic, taken on demand: no callback, no executor wake-up per message.

    ``node`` must not be spun by any executor. The queue holds one message (keep-last 1, best
    effort, so any publisher matches), so a take is the newest or None (nothing since the last).
    """

    def __init__(self, node: Node, msg_type: Any, topic: str) -> None:
        qos = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
        self._sub = node.create_subscription(msg_type, topic, lambda _msg: None, qos)

    def take(self) -> Any:
        """The newest message that arrived since the last take, or None."""
        with self._sub.handle:
            got = self._sub.handle.take_message(self._sub.msg_type, self._sub.raw)
        return None if got is None else got[0]


class _GoalRun:
    """One Insert goal in progress.

    The action's execute thread advances it every control period (with
    feedback); the inputs thread advances it as soon as a tip pose arrives and
    a correction is due, so a correction is computed from the newest pose at
    once. ``lock`` orders the two; ``out`` is the last step's output.
    """

    def __init__(self, node: PlannerNode, goal_handle: Any, ctrl: InsertionController, epoch_ns: int,
                 start: Observation) -> None:
        """Start the insertion from ``start`` (plan, publish, first feedback)."""
        self.node, self.goal_handle, self.ctrl, self.epoch_ns = node, goal_handle, ctrl, epoch_ns
        self.lock = threading.Lock()
        self.resumes: list[str] = []  # the watchdog stops this goal re-planned after
        self._resume_at_s: float | None = None
        self._stopped_at_s = 0.0
        self._settled_base = 0  # the driver's settled-stop count before the stop being waited out
        self._finished: StepOutput | None = None  # a success held until the driver has run its last trajectory
        self._finished_at_s = 0.0
        self.out: StepOutput = ctrl.start(start)
        node._publish(self.out, epoch_ns)
        node._feedback(goal_handle, self.out)

    def _watchdog_stop(self, obs: Observation, event: str) -> StepOutput:
        """The motion stopped under this (living) node: hold, then re-plan from rest.

        The driver's watchdog lost this node and aborted (its "stop settled" event follows),
        or it ran an older trajectory to its end after refusing a correction (nothing to settle).
        """
        limit = int(self.node._values["max_watchdog_resumes"])
        if len(self.resumes) >= limit:
            return self.ctrl.abort(obs, f"the driver stopped the motion: {event} (max_watchdog_resumes {limit} "
                                        f"reached)")
        self.resumes.append(event)
        self._stopped_at_s = obs.t_s
        self._resume_at_s = obs.t_s + RESUME_WAIT_S
        # A trajectory run to its end leaves no stop to settle: only RESUME_WAIT_S is waited.
        self._settled_base = self.node._settled_before_stop if event.startswith(WATCHDOG_MARK) else -1
        self.node.get_logger().warning(f"insert goal: {event}; re-planning from rest in {RESUME_WAIT_S:g} s "
                                       f"({len(self.resumes)} of max_watchdog_resumes {limit})")
        return self._waiting()

    def _may_resume(self, t_s: float) -> bool:
        """The motors have settled and the driver's count is final (or it is past waiting for)."""
        if self._resume_at_s is None or t_s < self._resume_at_s:
            return False
        return self.node._stops_settled > self._settled_base or t_s >= self._stopped_at_s + RESUME_MAX_WAIT_S

    def _waiting(self) -> StepOutput:
        """The last output without its trajectory: nothing is published while the motors settle."""
        return self.out._replace(publish=None)

    def _resume(self) -> StepOutput:
        """A new controller to the same target from where the motors stopped (what the driver commanded).

        The rest of the insertion keeps the goal's pace: it takes the time the plan had left
        when the motion stopped. Starting from rest, that can be too fast for the limits: then
        the least of 1.25, 1.6, 2 and 3 times as long that plans, else the planner's default
        duration (insertion_speed_mps).
        """
        node, old = self.node, self.ctrl
        start = node._start_observation(self.epoch_ns, old.planner)
        tip = old.planner.tip_xy(start.q) if start.q is not None else old.planner.tip_xy(old.planner.home_q())
        self._resume_at_s = None
        out = self.out
        left_s = max(old.planned_end_s - self._stopped_at_s, old.config.min_correction_s)
        tries = [left_s * f for f in RESUME_STRETCH] + [old.planner.default_duration(tip, old.target)]
        for duration in tries:
            self.ctrl = InsertionController(planner=old.planner, target_xy_m=old.target,
                                            duration_s=max(duration, old.config.min_correction_s),
                                            strategy=old.strategy, config=old.config)
            out = self.ctrl.start(start)
            if out.outcome is None:
                break
        return out

    def _noted(self, out: StepOutput) -> StepOutput:
        """The outcome's message says how often the goal re-planned after a watchdog stop."""
        if out.outcome is None or not self.resumes:
            return out
        kind = "watchdog stop(s)" if all(e.startswith(WATCHDOG_MARK) for e in self.resumes) else "stop(s)"
        note = f" (re-planned from rest after {len(self.resumes)} {kind}; first: {self.resumes[0]})"
        return out._replace(outcome=out.outcome._replace(message=out.outcome.message + note))

    def advance(self, *, feedback: bool, only_if_due: bool = False) -> StepOutput:
        """One step (unless finished, or ``only_if_due`` and no correction is due); the latest output."""
        with self.lock:
            if self.out.outcome is not None:
                return self.out
            node, gh, ctrl = self.node, self.goal_handle, self.ctrl
            if only_if_due and not ctrl.correction_due((node._now_ns() - self.epoch_ns) * 1e-9):
                return self.out  # decided on the clock alone: no joint state taken for a pose that is not used
            obs = node._observe(self.epoch_ns)
            if self._finished is not None:
                done = node.driver_at_rest() or obs.t_s - self._finished_at_s >= FINISH_WAIT_S
                out = self._finished if done else self._waiting()
            elif not rclpy.ok() or not gh.is_active:
                out = ctrl.abort(obs, "planner shutting down")
            elif gh.is_cancel_requested:
                out = ctrl.cancel(obs)
            elif node._estop:
                out = ctrl.abort(obs, "e-stop latched during the insertion (diagnostics 'driver' estop_latched)")
            elif node._driver_stop is not None:
                event, node._driver_stop = node._driver_stop, None
                if event.startswith(WATCHDOG_MARK) or event.startswith(REFUSED_STOP_MARK):
                    out = self._watchdog_stop(obs, event)
                else:
                    out = ctrl.abort(obs, f"the driver stopped the motion: {event}")
            elif self._resume_at_s is not None:
                out = self._resume() if self._may_resume(obs.t_s) else self._waiting()
            elif node._clock_fault is not None:
                out = ctrl.abort(obs, node._clock_fault)
                node._clock_fault = None
            elif (silent := node.driver_silence(float(node._values["driver_timeout_s"]))) is not None:
                out = ctrl.abort(obs, silent)
            else:
                out = ctrl.step(obs)
            if out.outcome is not None and out.outcome.success and self._finished is None \
                    and not node.driver_at_rest():
                # Reached: reported once the motion the driver still runs is over (FINISH_WAIT_S at most).
                self._finished, self._finished_at_s = out._replace(publish=None), obs.t_s
                out = out._replace(outcome=None)
            out = self._noted(out)
            node._publish(out, self.epoch_ns)
            if feedback and out.outcome is None:
                node._feedback(gh, out)
            self.out = out
            return out


def main(args: list[str] | None = None) -> None:
    quiet_sigint()  # a Ctrl-C stops the node through rclpy's handler only (needle_core.stop_signal)
    rclpy.init(args=args)
    try:
        node = PlannerNode()
    except Exception as exc:  # a bad parameter override at start-up: say which and exit non-zero
        print(f"planner: bad configuration: {exc}", flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    freeze_startup_heap()  # full collector passes then skip start-up's objects (needle_core.heap)
    # Before the executor's and the inputs' threads start: they inherit the policy.
    realtime.apply_at_start(node.realtime_priority, node.get_logger())
    # The action's execute callback runs a whole insertion, so the node needs threads; its
    # measurements are spun apart, on one thread (see PlannerNode.__init__).
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    inputs = NodeSpinner(node.inputs)
    spinner = threading.Thread(target=_spin_inputs, args=(inputs,), name="planner_inputs", daemon=True)
    spinner.start()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A stop signal shuts the context down at once. A callback under way can then fail
        # ("publisher's context is invalid"), or the executor's take of a message (pybind11's
        # "Unable to convert call argument"). That is a normal stop, not a crash.
        if node.context.ok():
            raise
    finally:
        executor.shutdown()
        inputs.shutdown()
        spinner.join(timeout=2.0)  # its callback under way, then the loop ends
        inputs.destroy()
        node.inputs.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()


def _spin_inputs(spinner: NodeSpinner) -> None:
    # Not rclpy's C++ events executor, though it costs less CPU: in the fault suite its
    # subscriptions stopped delivering after their publisher was killed and restarted. Nor
    # SingleThreadedExecutor: it costs more CPU per message (needle_ros.spinner, bench_executor).
    try:
        spinner.spin()
    except Exception:
        if spinner.context.ok():  # else a stop signal's shutdown caught it mid-callback: a normal stop
            raise


if __name__ == "__main__":
    main()
