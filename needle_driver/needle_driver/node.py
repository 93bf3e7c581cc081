"""The ``driver`` lifecycle node: wires :class:`~needle_driver.core.DriverCore` to ROS."""

from __future__ import annotations

import functools
import math
import sys
import threading
import time
from dataclasses import fields
from typing import Any, Callable, TypeVar

import rclpy
from rclpy.clock import Clock, ClockType
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rclpy.subscription_content_filter_options import ContentFilterOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from needle_core import realtime
from needle_core.actuation import JointTrajectoryData
from needle_core.clock_watch import ClockWatch
from needle_core.errors import NeedleError
from needle_core.heap import freeze_startup_heap
from needle_core.lifeline import LifelineWatch, lifeline_name, sender_process_key
from needle_core.profiles import load_profile
from needle_core.stop_signal import quiet_sigint
from needle_interfaces.msg import StepPulseTrain
from needle_ros.spinner import NodeSpinner

from .backends import MOTORS, BACKENDS, BackendOptions, OutgoingChunk, make_backend
from .conversions import (
    abort_to_msg,
    stop_report_from_msg,
    chunk_to_msg,
    diagnostics_msg,
    link_answer_from_msg,
    link_probe_msg,
    motor_states_msg,
    start_from_msg,
    trajectory_from_msg,
)
from .core import LIMIT_POLICIES, DriverConfig, DriverCore
from .link import StepLink
from .supersede import Hold, Queued, superseded
from .trajectory_wire import trajectory_from_cdr

__all__ = ["DriverNode", "main", "PARAMETERS", "check_parameter", "TRAJECTORY_TOPIC"]

TRAJECTORY_TOPIC = "/needle/joint_trajectory"
LINK_TOPIC = "/needle/step_link"
STREAM_PERIOD_S = 0.01
DIAGNOSTICS_PERIOD_S = 1.0
CLOCK_CHECK_PERIOD_S = 0.05  # steady time between checks of the ROS clock
# The lease watch's content filter: false for every message, so it delivers none; the
# liveliness of the writers it matches is reported all the same.
LEASE_WATCH_FILTER = "header.frame_id <> header.frame_id"
MAX_TRAJECTORIES_READ = 64  # trajectories read at once from the queue (needle_driver.supersede)
# Trajectories kept queued for this node: 0.5 s of a 200 Hz closed loop. A driver that got no
# CPU for longer than its queue lasts lost the oldest, and the oldest is the plan from rest the
# corrections after it splice onto: with 10, each correction was then refused ("the trajectory
# must start at rest") and nothing moved (tests/integration/test_driver_hardware.py, a driver
# frozen while 30 corrections queue). The planner's publisher keeps as many.
TRAJECTORY_QUEUE_DEPTH = 100
SPLICE_NOTE_PERIOD_S = 0.1  # accepted splices reach the log and /diagnostics at most this often (s)

_F = TypeVar("_F", bound=Callable[..., Any])


def _replaced_note(n: int) -> str:
    return f" ({n} older correction(s) from the same source replaced unread)" if n else ""


def _locked(method: _F) -> _F:
    """Run ``method`` holding the node's core lock (the e-stop runs on its own thread).

    An e-stop waiting for the lock goes first: a callback that has not yet taken
    the lock waits until the e-stop is done, so under a flood of trajectories the
    e-stop waits for at most the one callback running, not for the queue behind it
    (Python's locks are not fair: the thread that releases one usually takes it again).
    A thread already holding the lock (a nested call) does not wait.
    """
    @functools.wraps(method)
    def wrapper(self: "DriverNode", *args: Any, **kwargs: Any) -> Any:
        if not getattr(self._lock_depth, "n", 0):
            self._no_estop_waiting.wait()
        return _holding(self, method, args, kwargs)
    return wrapper  # type: ignore[return-value]


def _first(method: _F) -> _F:
    """Run ``method`` holding the core lock, ahead of every callback not yet holding it (see _locked)."""
    @functools.wraps(method)
    def wrapper(self: "DriverNode", *args: Any, **kwargs: Any) -> Any:
        self._no_estop_waiting.clear()
        try:
            return _holding(self, method, args, kwargs)
        finally:
            self._no_estop_waiting.set()
    return wrapper  # type: ignore[return-value]


def _holding(node: "DriverNode", method: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
    with node._core_lock:
        depth = node._lock_depth
        depth.n = getattr(depth, "n", 0) + 1
        try:
            return method(node, *args, **kwargs)
        finally:
            depth.n -= 1

# name: (default, description, range (lo, hi) or choices)
PARAMETERS: dict[str, tuple[Any, str, Any]] = {
    "profile": ("prototype", "rig profile name or .yaml path", None),
    "backend": ("sim", "stepper backend", tuple(BACKENDS)),
    "limit_policy": ("reject", "over a motor limit: reject, or slow down uniformly", LIMIT_POLICIES),
    "lead_s": (0.1, "chunks are sent this long before they start (s)", (0.01, 2.0)),
    "max_steps_per_chunk": (200, "steps per chunk at most", (1, 100_000)),
    "chunk_duration_s": (0.05, "time span of a chunk at most (s)", (0.001, 1.0)),
    "watchdog_timeout_s": (0.02, "no trajectory publisher this long stops a running trajectory (s)", (0.0, 5.0)),
    "start_tolerance": (1e-3, "first point vs commanded position, per joint (m, rad)", (0.0, 0.1)),
    "pulse_width_s": (2e-5, "width of every step pulse (s)", (1e-7, 1e-3)),
    "motor_state_rate_hz": (50.0, "rate of /needle/motor_states (Hz)", (1.0, 1000.0)),
    "device": ("", "backend device: daqmx device name, gpiod chip path; empty for the default", None),
    "sample_rate_hz": (100_000.0, "sample clock of the daqmx/gpiod waveform (Hz)", (1_000.0, 10_000_000.0)),
    "source_lease_s": (0.0, "0: watch the publisher count only; > 0: also DDS liveliness with this lease (s); "
                            "the trajectory publisher must offer a lease <= this", (0.0, 5.0)),
}


def check_parameter(name: str, value: Any) -> str:
    """'' if ``value`` is acceptable for parameter ``name``, else the reason (naming value and limit)."""
    if name not in PARAMETERS:
        return ""
    default, _, spec = PARAMETERS[name]
    if isinstance(default, bool) or type(value) is not type(default):
        return f"{name}: got {value!r}, expected a {type(default).__name__}"
    if isinstance(spec, tuple) and spec and isinstance(spec[0], str):
        if value not in spec:
            return f"{name}: got {value!r}, expected one of {', '.join(spec)}"
    elif isinstance(spec, tuple):
        lo, hi = spec
        if not (lo <= value <= hi):
            return f"{name}: got {value!r}, expected {lo:g} <= {name} <= {hi:g}"
    elif name == "profile" and not value:
        return "profile: got '', expected a profile name or .yaml path"
    return ""


def _descriptor(name: str) -> ParameterDescriptor:
    default, text, spec = PARAMETERS[name]
    # dynamic_typing: a value of the wrong type reaches check_parameter, whose refusal names the
    # parameter (rclpy's own type check answers "Wrong parameter type" without saying which).
    d = ParameterDescriptor(description=text, dynamic_typing=True)
    if isinstance(spec, tuple) and spec and isinstance(spec[0], str):
        d.additional_constraints = f"one of: {', '.join(spec)}"
    elif isinstance(spec, tuple) and isinstance(default, int):
        d.integer_range = [IntegerRange(from_value=int(spec[0]), to_value=int(spec[1]), step=1)]
    elif isinstance(spec, tuple):
        d.floating_point_range = [FloatingPointRange(from_value=float(spec[0]), to_value=float(spec[1]), step=0.0)]
    return d


class DriverNode(LifecycleNode):
    """Joint trajectories to exact, validated step/dir pulses for the stage and swim motors.

    Lifecycle: ``configure`` loads the profile and opens the backend (a missing
    library or device fails here, with the reason logged); ``activate`` starts
    streaming; ``deactivate`` aborts the queue (motors at rest) and stops;
    ``cleanup`` releases the backend. Parameters are frozen from ``configure``
    to ``cleanup`` (changes are refused meanwhile).

    Parameters
    ----------
    profile, backend, limit_policy, lead_s, max_steps_per_chunk, chunk_duration_s,
    watchdog_timeout_s, start_tolerance, pulse_width_s, motor_state_rate_hz, device,
    sample_rate_hz, source_lease_s
        See :data:`PARAMETERS` and :class:`~needle_driver.core.DriverConfig`.
    realtime_priority : int (read-only)
        0 (default): the scheduling the process was started with; 1..99: ``SCHED_FIFO`` at that
        priority for every thread of the process (the e-stop thread included), set once at start.

    Subscribes
    ----------
    /needle/joint_trajectory : trajectory_msgs/JointTrajectory (reliable)
        Replaces the running trajectory; starts from the commanded position, at
        ``header.stamp`` if later than now + ``lead_s``. With ``source_lease_s`` > 0
        the subscription requests AUTOMATIC liveliness with that lease: the
        publisher must offer a lease no longer (else DDS never connects them).
        The publishing process's lifeline (``needle_core.lifeline``), when it runs
        on this host and holds one, is watched too: its ending trips the watchdog at once.
    /needle/step_link : std_msgs/Header (reliable; backend ``sim``)
        hardware_sim's answers to the link probes. A trajectory from rest waits for
        one (``LINK_TIMEOUT_S``) when the readers of the chunks changed, and is
        refused without it.
    /needle/step_abort_done : sensor_msgs/JointState (reliable; backend ``sim``)
        hardware_sim's report of each abort: steps that ran past the cut join the
        commanded count (``DriverCore.confirm_stop``); until it comes (at most
        ``STOP_CONFIRM_TIMEOUT_S``) no trajectory starts.

    Publishes
    ---------
    /needle/step_pulses : needle_interfaces/StepPulseTrain (reliable; backend ``sim``)
        The chunks; before a motion from rest, link probes (no motor, no steps,
        trajectory id 0) until hardware_sim answers one (``needle_driver.link``).
    /needle/step_abort : std_msgs/Header (reliable; backend ``sim``)
        Steps at or after ``stamp`` of trajectories <= ``int(frame_id)`` are dropped.
    /needle/motor_states : sensor_msgs/JointState
        ``stage``, ``swim``: steps commanded so far (position), steps/s (velocity).
    /needle/driver_events : std_msgs/String
        Every acceptance, rejection (with its reason), abort and completion.
    /diagnostics : diagnostic_msgs/DiagnosticArray
        Status ``driver``: lifecycle_state, phase, estop_latched, trajectories_accepted,
        trajectories_rejected, last_rejection, time_scale, trajectory_id, chunks_sent,
        watchdog_trips, late_chunks, steps_commanded.<motor>, step_pulse_subscribers; backend
        ``sim``: step_link (confirmed / unconfirmed), step_link_probes, step_link_last_wait_s.

    Services
    --------
    /needle/estop : std_srvs/Trigger
        Abort every queued step (within ``ABORT_MARGIN_S``) and latch.
    /needle/reset : std_srvs/Trigger
        Clear the latch.
    /driver/change_state, /driver/get_state, ... : lifecycle_msgs
    """

    def __init__(self) -> None:
        super().__init__("driver")
        for name, (default, _, _) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(name))
        # A property of the process, not of the device: set once at start, kept across configure.
        self.declare_parameter(realtime.PARAMETER_NAME, 0, ParameterDescriptor(
            description=realtime.PARAMETER_TEXT, read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=realtime.PRIORITY_MAX, step=1)]))
        self.realtime_priority = self.get_parameter(realtime.PARAMETER_NAME).value
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.core: DriverCore | None = None
        # Open-loop motors keep their position across cleanup/configure of this node.
        self._positions: dict[str, int] = {m: 0 for m in MOTORS}
        self._last_trajectory_id = 0
        self._config: DriverConfig | None = None
        self._entities: list[Any] = []
        self._trajectories: Subscription | None = None
        self._alive_writers: int | None = None
        self._lease_watch: Subscription | None = None  # on the safety node (see on_configure)
        self._splice_logged_s = -math.inf  # when an accepted splice was last logged (steady s)
        self._link_answers: Subscription | None = None  # on the safety node: hardware_sim's answers
        self._pulses_pub: Any = None
        self._link: StepLink | None = None  # backend sim: the probe-and-answer check of /needle/step_pulses
        self._stream_timers: list[Any] = []
        self._events_pub = self.create_publisher(String, "/needle/driver_events", 50)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # The e-stop lives on a second node of this process, spun on its own thread (see main):
        # it must not wait behind a queue of trajectories in this node's executor. The core
        # lock orders it with everything else that touches the core.
        self._core_lock = threading.RLock()
        self._hold: Hold[tuple[JointTrajectoryData | str, float | None, bytes]] = Hold()
        self._lock_depth = threading.local()  # .n: how deep this thread holds _core_lock
        self._no_estop_waiting = threading.Event()
        self._motor_states_at_s = -math.inf  # when /needle/motor_states last went out (monotonic s)
        self._no_estop_waiting.set()
        self._last_diagnostics_s = -math.inf  # steady time (s) of the last diagnostics published
        self.safety = rclpy.create_node(f"{self.get_name()}_safety", context=self.context, use_global_arguments=False)
        self.safety.create_service(Trigger, "/needle/estop", self._on_estop)
        self.create_service(Trigger, "/needle/reset", self._on_reset)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        # The ROS clock checked against the host's steady clock (on which this timer runs):
        # a /clock that jumps back aborts the motion, one that stops is reported.
        self._clock_watch = ClockWatch()
        self._clock_note = ""
        self.create_timer(CLOCK_CHECK_PERIOD_S, self._check_clock, clock=Clock(clock_type=ClockType.STEADY_TIME))
        # The running trajectory's publisher, by node, and its lifeline if it runs on this host:
        # a process that ends (kill -9 too) closes it, and the watchdog trips at once.
        self._source_names: dict[bytes, str] = {}  # publisher GID (16 bytes) -> node's full name
        self._running_line = ""  # the lifeline of the running trajectory's process ('' if none)
        self._running_sender = b""
        self._lifeline_notes: set[str] = set()
        self._lifelines = LifelineWatch(self._on_lifeline_closed)

    def destroy_node(self) -> None:
        # Also after a constructor that failed part-way (a bad start-up parameter): what it
        # did not create is not there to close.
        lifelines = getattr(self, "_lifelines", None)
        if lifelines is not None:
            lifelines.close()
        super().destroy_node()

    # ------------------------------------------------------------- parameters
    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name in PARAMETERS and self.core is not None:
                return SetParametersResult(successful=False, reason=(
                    f"{p.name}: the driver is configured and its parameters are frozen; "
                    f"cleanup, set, configure again"))
            problem = check_parameter(p.name, p.value)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _read_config(self) -> DriverConfig:
        values = {f.name: self.get_parameter(f.name).value for f in fields(DriverConfig)}
        for name, value in values.items():
            problem = check_parameter(name, value)
            if problem:
                raise NeedleError(problem)
        return DriverConfig(**values)

    # ------------------------------------------------------------- helpers
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _state_label(self) -> str:
        return str(self._state_machine.current_state[1])

    def _event(self, text: str, *, level: str = "info") -> None:
        # rclpy ties a severity to each logging call site: one site per level.
        log = self.get_logger()
        if level == "error":
            log.error(text)
        elif level == "warning":
            log.warning(text)
        elif level == "splice":
            # Throttled here: rclpy's own throttle is checked only after it has found the
            # caller's frame and file (a realpath per call), at every one of 100s a second.
            now = time.monotonic()
            if now - self._splice_logged_s >= SPLICE_NOTE_PERIOD_S:
                self._splice_logged_s = now
                log.info(text)
        else:
            log.info(text)
        self._events_pub.publish(String(data=text))

    # ------------------------------------------------------------- lifecycle
    @_locked
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            config = self._read_config()
            profile = load_profile(config.profile)
        except NeedleError as exc:
            self._event(f"configure failed: {exc}", level="error")
            return TransitionCallbackReturn.FAILURE
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        link: StepLink | None = None
        pulses = self.create_publisher(StepPulseTrain, "/needle/step_pulses", reliable, event_callbacks=(
            PublisherEventCallbacks(matched=lambda info: self._on_pulses_matched(info, link))))
        aborts = self.create_publisher(Header, "/needle/step_abort", reliable)
        clock = self.get_clock()

        def publish_chunk(chunk: OutgoingChunk) -> None:
            pulses.publish(chunk_to_msg(chunk, stamp=clock.now().to_msg()))

        if config.backend == "sim":
            # The wait for hardware_sim's answer holds this thread (not the lock, see
            # _take_trajectory): the motor states go on meanwhile, and an e-stop ends it.
            link = StepLink(lambda n: pulses.publish(link_probe_msg(n, stamp=clock.now().to_msg())),
                            pulses.get_subscription_count, while_waiting=self._motor_states_if_due,
                            interrupted=self._link_wait_interrupted)

        def publish_abort(at_s: float, trajectory_id: int) -> None:
            aborts.publish(abort_to_msg(at_s, trajectory_id))

        options = BackendOptions(
            rules={"stage": profile.stage.timing, "swim": profile.swim.timing},
            pulse_width_s=config.pulse_width_s,
            device=config.device,
            sample_rate_hz=config.sample_rate_hz,
            pad_ahead_s=0.5 * config.lead_s,
            publish_chunk=publish_chunk,
            publish_abort=publish_abort,
            subscriber_count=pulses.get_subscription_count,
            link=link,
            stop_reports=config.backend == "sim",
        )
        try:
            core = DriverCore(config=config, backend=make_backend(config.backend, options), profile=profile,
                              initial_steps=self._positions, last_trajectory_id=self._last_trajectory_id)
            core.open()
        except NeedleError as exc:
            self.destroy_publisher(pulses)
            self.destroy_publisher(aborts)
            self._event(f"configure failed: {exc}", level="error")
            return TransitionCallbackReturn.FAILURE
        self.core, self._config = core, config
        self._entities = [pulses, aborts]
        if config.backend == "sim":
            # hardware_sim makes the cut when the abort arrives and says what ran past it.
            self._entities.append(self.create_subscription(JointState, "/needle/step_abort_done",
                                                           self._on_stop_report, reliable))
            # The answers come on the safety thread: a trajectory from rest waits for one on this one.
            self._link_answers = self.safety.create_subscription(
                Header, LINK_TOPIC, lambda msg: self._on_link_answer(msg, link), reliable)
        self._pulses_pub = pulses
        self._link = link
        self._motor_pub = self.create_publisher(JointState, "/needle/motor_states", 10)
        self._entities.append(self._motor_pub)
        qos = QoSProfile(depth=TRAJECTORY_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self._alive_writers = None
        if config.source_lease_s > 0.0:
            qos.liveliness = LivelinessPolicy.AUTOMATIC
            qos.liveliness_lease_duration = Duration(seconds=config.source_lease_s)
            # The lease is watched on the safety thread, so a lost source is acted on at once,
            # not after the trajectories queued on this node's executor. That subscription takes
            # the messages raw (no deserialisation); the node's own one has the same lease, so
            # both match exactly the publishers that offer one. It wants the lease, not the
            # messages: a content filter no message passes (LEASE_WATCH_FILTER) keeps the
            # safety thread from waking for each of them. A middleware without content
            # filters delivers them, and the callback drops them.
            self._lease_watch = self.safety.create_subscription(
                JointTrajectory, TRAJECTORY_TOPIC, lambda _raw: None, qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_liveliness),
                content_filter_options=ContentFilterOptions(filter_expression=LEASE_WATCH_FILTER,
                                                            expression_parameters=[]))
        # Raw: the bytes are read by needle_driver.trajectory_wire (no Python object per point).
        self._trajectories = self.create_subscription(JointTrajectory, TRAJECTORY_TOPIC, self._on_trajectory, qos,
                                                      raw=True)
        self._entities.append(self._trajectories)
        self._event(f"configured: profile {profile.name}, backend {config.backend}, policy {config.limit_policy}, "
                    f"soft limits {core.limits_steps} steps")
        return TransitionCallbackReturn.SUCCESS

    @_locked
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        assert self.core is not None and self._config is not None
        try:
            self.core.start(self._now_s())
        except NeedleError as exc:
            self._event(f"activate failed: {exc}", level="error")
            return TransitionCallbackReturn.FAILURE
        self._stream_timers = [
            self.create_timer(STREAM_PERIOD_S, self._on_stream_tick),
            self.create_timer(1.0 / self._config.motor_state_rate_hz, self._publish_motor_states),
        ]
        self._event("activated: streaming")
        return super().on_activate(state)

    @_locked
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        assert self.core is not None
        for e in self.core.stop(self._now_s()):
            self._event(e)
        self._destroy_timers()
        self._publish_motor_states()
        self._event("deactivated: motors at rest, streaming stopped")
        return super().on_deactivate(state)

    @_locked
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self._event("cleaned up: backend released")
        return TransitionCallbackReturn.SUCCESS

    @_locked
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.core is not None:
            if self._stream_timers:
                self.core.stop(self._now_s())
            self._release()
        return TransitionCallbackReturn.SUCCESS

    @_locked
    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.core is not None:
            self._release()
        return TransitionCallbackReturn.SUCCESS

    def _destroy_timers(self) -> None:
        for t in self._stream_timers:
            self.destroy_timer(t)
        self._stream_timers = []

    def _release(self) -> None:
        self._destroy_timers()
        core, self.core = self.core, None
        if core is not None:
            self._positions = core.positions_steps()
            self._last_trajectory_id = core.status().trajectory_id
        for e in self._entities:
            if isinstance(e, Subscription):
                self.destroy_subscription(e)
            else:
                self.destroy_publisher(e)
        self._entities = []
        self._trajectories = None
        self._hold.take()  # a correction held for a stream tick that will not come: nothing runs it
        for sub in (self._lease_watch, self._link_answers):
            if sub is not None:
                self.safety.destroy_subscription(sub)
        self._lease_watch = self._link_answers = None
        self._pulses_pub = None
        self._link = None
        if core is not None:
            try:
                core.close()
            except NeedleError as exc:
                self._event(f"releasing the backend: {exc}", level="error")

    # ------------------------------------------------------------- callbacks
    @_locked
    def _on_stop_report(self, msg: JointState) -> None:
        core = self.core
        if core is None:
            return
        try:
            report = stop_report_from_msg(msg)
        except ValueError as exc:
            self._event(f"/needle/step_abort_done ignored: {exc}", level="error")
            return
        for e in core.confirm_stop(report):
            self._event(e, level="warning" if "past the cut" in e else "info")

    def _on_trajectory(self, raw: bytes, info: Any) -> None:
        # What else is queued is read now too: while the motors run, a newer correction from
        # the same source replaces an older one unread (needle_driver.supersede).
        batch = [(raw, info)]
        sub = self._trajectories
        while sub is not None and len(batch) < MAX_TRAJECTORIES_READ:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                break
            batch.append(got)
        reads = [self._read_trajectory(r, i) for r, i in batch]
        core = self.core
        running = core is not None and not core.at_rest(self._now_s())
        queued = [Queued(not isinstance(t, str), s is not None, snd) for t, s, snd in reads]
        drop = superseded(queued, running=running)
        unread: dict[bytes, int] = {}
        for read, q, replaced in zip(reads, queued, drop):
            if replaced:
                unread[q.sender] = unread.get(q.sender, 0) + 1
                continue
            # A correction that a newer one may replace waits for the stream tick where its splice
            # is due (Hold, DriverCore.splice_due).
            for (traj, start_s, sender), n in self._hold.offer(read, q, running=running,
                                                               replaced=unread.pop(q.sender, 0)):
                self._take_trajectory(traj, start_s, sender, _replaced_note(n))

    def _on_stream_tick(self) -> None:
        # A held correction is spliced at the tick where it is due, before the tick sends
        # chunks; outside the core lock, as a trajectory's callback runs (_take_trajectory).
        if self._held_due():
            held = self._hold.take()
            if held is not None:
                (traj, start_s, sender), n = held
                self._take_trajectory(traj, start_s, sender, _replaced_note(n))
        self._on_stream()

    @_locked
    def _held_due(self) -> bool:
        held, core = self._hold.peek(), self.core
        if held is None:
            return False
        start_s = held[1]
        now = self._now_s()
        return core is None or start_s is None or core.splice_due(now, start_s, next_tick_s=now + STREAM_PERIOD_S)

    def _read_trajectory(self, raw: bytes, info: Any) -> tuple[JointTrajectoryData | str, float | None, bytes]:
        """(the trajectory or why it was refused, its splice stamp, the publisher's GID)."""
        start_s: float | None = None
        try:
            got = trajectory_from_cdr(raw)
            if got is None:  # not the regular shape: as a message (the same data, the same checks)
                msg = deserialize_message(raw, JointTrajectory)
                got = trajectory_from_msg(msg), start_from_msg(msg)
            traj: JointTrajectoryData | str = got[0]
            start_s = got[1]
        except (ValueError, TypeError, RuntimeError) as exc:
            traj = f"rejected: malformed JointTrajectory ({exc})"
        gid = info.get("publisher_gid") if isinstance(info, dict) else None
        sender = bytes(gid["data"])[:16] if isinstance(gid, dict) and "data" in gid else b""
        return traj, start_s, sender

    def _take_trajectory(self, traj: JointTrajectoryData | str, start_s: float | None, sender: bytes,
                         note: str = "") -> None:
        # The conversion read only the message: it ran before the core lock is taken.
        core = self.core
        if core is not None and not isinstance(traj, str) and core.at_rest(self._now_s()):
            # Before a motion from rest, hardware_sim must have answered a link probe (see
            # needle_driver.link). The wait is outside the core lock: an e-stop meanwhile is
            # not delayed, and the latch it sets refuses this trajectory below.
            problem = core.backend.confirm_link()
            if problem:
                traj = f"rejected: {problem}"
        self._submit(traj, start_s, sender, note)

    def _on_pulses_matched(self, info: Any, link: StepLink | None) -> None:
        if link is not None and info.current_count_change > 0:
            link.invalidate()  # a new reader: the next motion from rest asks for an answer again

    def _on_link_answer(self, msg: Header, link: StepLink | None) -> None:
        probe = link_answer_from_msg(msg)
        if link is None or probe is None:
            self.get_logger().warning(f"{LINK_TOPIC}: frame_id {msg.frame_id!r} ignored (expected a probe number: 1-10 digits)",
                                      throttle_duration_sec=5.0)
            return
        link.on_answer(probe)

    def _source_name(self, sender: bytes) -> str:
        """The full name of the node whose publisher has GID ``sender``, for messages only
        ('' until the graph's ``ros_discovery_info`` has named it)."""
        name = self._source_names.get(sender)
        if name is None and sender:
            for ep in self.get_publishers_info_by_topic(TRAJECTORY_TOPIC):
                if bytes(ep.endpoint_gid)[:16] == sender and not ep.node_name.startswith("_NODE_NAME_UNKNOWN"):
                    ns = ep.node_namespace.rstrip("/")
                    name = self._source_names[sender] = f"{ns}/{ep.node_name}"
                    break
        return name or ""

    def _watch_source(self, sender: bytes) -> None:
        """The running trajectory came from a new source ``sender``: watch its process's lifeline.

        The lifeline is found from the GID alone (``needle_core.lifeline.sender_process_key``),
        so it is watched from the first trajectory on, however new the publisher is.
        """
        key = sender_process_key(sender)
        line = "" if key is None else lifeline_name(key, domain_id=self.context.get_domain_id())
        self._running_line = line
        if line and self._lifelines.watching(line):
            return
        problem = self._lifelines.watch(line) if line else "its publisher GID is not a Fast DDS one"
        if problem and line in self._lifeline_notes:
            return
        label = self._source_name(sender) or f"GID {sender.hex()}"
        if problem:
            self._lifeline_notes.add(line)
            self.get_logger().info(f"trajectory source {label}: no lifeline ({problem}); its DDS lease alone is watched")
        else:
            self._lifeline_notes.discard(line)
            self.get_logger().info(f"trajectory source {label}: watching its lifeline {line}")

    @_first
    def _on_lifeline_closed(self, line: str) -> None:
        # On the lifeline thread: the kernel closed the socket of a process that ended.
        core = self.core
        if core is None or line != self._running_line:
            return
        label = self._source_name(self._running_sender)
        who = f"the trajectory publisher {label}" if label else "the trajectory publisher's process"
        for e in core.source_lost(self._now_s(), reason=f"{who} ended (its lifeline {line} closed)"):
            self._event(e, level="warning")

    @_locked
    def _submit(self, traj: JointTrajectoryData | str, start_s: float | None, sender: bytes = b"",
                note: str = "") -> None:
        core = self.core
        if core is None:
            return
        if isinstance(traj, str):
            core.note_rejection(traj)
            self._event(traj, level="warning")
            return
        try:
            result = core.submit(traj, now_s=self._now_s(), start_s=start_s)
        except Exception as exc:  # noqa: BLE001 - bad input never kills the node; a bug here is reported, not hidden
            text = f"rejected: internal error while validating ({type(exc).__name__}: {exc})"
            core.note_rejection(text)
            self._event(text, level="error")
            return
        spliced = result.spliced
        if result.accepted and sender != self._running_sender:
            # Once per source, not per trajectory: a closed loop splices up to hundreds a second.
            self._running_sender = sender
            self._watch_source(sender)
        # A closed loop splices up to hundreds of times a second: each one is on
        # /needle/driver_events, but the log and /diagnostics get at most SPLICE_NOTE_PERIOD_S of them.
        self._event(result.message + note, level="splice" if spliced else "info" if result.accepted else "warning")
        if not spliced or time.monotonic() - self._last_diagnostics_s >= SPLICE_NOTE_PERIOD_S:
            self._publish_diagnostics()

    @_first
    def _on_liveliness(self, info: Any) -> None:
        # Only reported with a finite lease (source_lease_s > 0). The lease is the timeout
        # already: a lost publisher trips the watchdog now, not after watchdog_timeout_s more.
        self._alive_writers = int(info.alive_count)
        if self.core is not None and info.alive_count == 0 and info.alive_count_change < 0:
            for e in self.core.source_lost(self._now_s(), reason="the trajectory publisher's liveliness lease expired"):
                self._event(e, level="warning")

    @_locked
    def _on_stream(self) -> None:
        core = self.core
        if core is None:
            return
        now = self._now_s()
        sources = self.count_publishers(TRAJECTORY_TOPIC)
        if self._alive_writers is not None:
            sources = min(sources, self._alive_writers)
        for e in core.source_count(sources, now):
            self._event(e, level="warning")
        for e in core.tick(now):
            self._event(e)

    def _motor_states_if_due(self) -> None:
        # While a trajectory from rest waits for the step link's answer (its timer cannot run).
        cfg = self._config
        if cfg is not None and time.monotonic() - self._motor_states_at_s >= 1.0 / cfg.motor_state_rate_hz:
            self._publish_motor_states()

    def _link_wait_interrupted(self) -> str:
        core = self.core
        if core is not None and core.estop_latched:
            return "e-stop latched while waiting for hardware_sim's answer on /needle/step_link"
        if not self.context.ok():
            return "the driver is shutting down"
        return ""

    @_locked
    def _publish_motor_states(self) -> None:
        core = self.core
        if core is None:
            return
        self._motor_states_at_s = time.monotonic()
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        self._motor_pub.publish(motor_states_msg({m: core.reading(m, t) for m in MOTORS}, stamp=now.to_msg()))

    @_locked
    def _publish_diagnostics(self) -> None:
        core, cfg = self.core, self._config
        if core is None or cfg is None:
            from .core import DriverPhase, DriverStatus

            status = DriverStatus(DriverPhase.STOPPED, False, 0, 0, "", 1.0, 0, {m: 0 for m in MOTORS}, 0, 0)
            backend = profile = policy = ""
        else:
            status = core.status()
            backend, profile, policy = cfg.backend, cfg.profile, cfg.limit_policy
        pulses = self._pulses_pub
        extra = {"step_pulse_subscribers": str(pulses.get_subscription_count() if pulses is not None else 0),
                 "clock": self._clock_note or "ok"}
        link = self._link
        if link is not None:
            # Whether hardware_sim has answered a link probe since the readers last changed
            # (a match reported after the answer counts as a change: the next motion asks again).
            extra.update({"step_link": "confirmed" if link.confirmed else "unconfirmed",
                          "step_link_probes": str(link.probes_sent),
                          "step_link_last_wait_s": f"{link.last_wait_s:.3f}"})
        self._last_diagnostics_s = time.monotonic()
        self._diag_pub.publish(diagnostics_msg(status, stamp=self.get_clock().now().to_msg(),
                                               lifecycle_state=self._state_label(), backend=backend,
                                               profile=profile, limit_policy=policy, extra=extra))

    @_locked
    def _check_clock(self) -> None:
        ev = self._clock_watch.sample(self._now_s(), time.monotonic())
        if ev is None:
            return
        self._clock_note = "" if ev.kind == "resumed" else ev.message
        core = self.core
        if ev.kind == "backwards" and core is not None:
            aborted = core.fault(self._now_s(), reason=ev.message)
            self._event("; ".join(aborted) if aborted else f"{ev.message}: no motion to abort", level="error")
        else:
            self._event(ev.message, level="info" if ev.kind == "resumed" else "warning")
        self._publish_diagnostics()

    @_first
    def _on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        core = self.core
        if core is None:
            response.success, response.message = False, "driver not configured: no motors to stop"
            return response
        events = core.estop(self._now_s())
        for e in events:
            self._event(e, level="warning")
        response.success, response.message = True, "; ".join(events) + "; latched until /needle/reset"
        self._publish_diagnostics()
        return response

    @_locked
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        core = self.core
        if core is None:
            response.success, response.message = False, "driver not configured"
            return response
        response.success, response.message = True, core.reset()
        self._event(response.message)
        self._publish_diagnostics()
        return response


def main(args: list[str] | None = None) -> None:
    quiet_sigint()  # a Ctrl-C stops the node through rclpy's handler only (needle_core.stop_signal)
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = DriverNode()
        except (NeedleError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
            # A bad start-up parameter: one line naming it, exit 2 (no traceback).
            sys.stderr.write(f"driver: {exc}\n")
            rclpy.try_shutdown()
            raise SystemExit(2) from None
        # Hand the interpreter between threads every 0.5 ms (Python's default is 5 ms): the
        # e-stop thread then waits at most that long behind a busy trajectory callback.
        sys.setswitchinterval(5e-4)
        freeze_startup_heap()  # full collector passes then skip start-up's objects (needle_core.heap)
        # Before the e-stop thread starts: it inherits the policy.
        realtime.apply_at_start(node.realtime_priority, node.get_logger())
        safety = SingleThreadedExecutor()
        safety.add_node(node.safety)
        threading.Thread(target=_spin_safety, args=(safety,), name="driver_safety", daemon=True).start()
        # The node's own callbacks (trajectories, the stream and state timers, the lifecycle and
        # parameter services) from one wait set, no executor: at ~400 wakes a second its cost
        # per wake is much of this node's CPU (needle_ros.spinner, bench_executor). The
        # lifecycle transitions' timers and subscriptions are served from the next wake.
        spinner = NodeSpinner(node)
        try:
            spinner.spin()
        finally:
            spinner.destroy()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A stop signal shuts the context down at once. A callback under way can then fail
        # ("publisher's context is invalid"), or the executor's take of a message (pybind11's
        # "Unable to convert call argument"). That is a normal stop, not a crash.
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.safety.destroy_node()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def _spin_safety(executor: SingleThreadedExecutor) -> None:
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    except Exception:
        if executor.context.ok():  # else a stop signal's shutdown caught it mid-callback: a normal stop
            raise


if __name__ == "__main__":
    main()
