"""The ``tissue_sim`` node: the needle-tissue interaction, simulated.

Wires :class:`needle_core.tissue.runner.TissueRunner` to ROS; all the work is in the core.
"""

from __future__ import annotations

import sys

import rclpy
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from needle_core import realtime
from needle_core.errors import ConfigError, InputError, NeedleError
from needle_core.heap import freeze_startup_heap
from needle_core.stop_signal import quiet_sigint
from needle_core.tissue.runner import PARAMETER_RANGES, TissueNodeConfig, TissueRunner
from needle_interfaces.msg import StageLoad, TissueState

from .tissue_conversions import (
    fill_stage_load,
    fill_tip_pose,
    fill_tip_wrench,
    fill_tissue_state,
    joint_state_from_msg,
)

__all__ = ["TissueSimNode", "main"]

_DEFAULTS = TissueNodeConfig()
_TEXT = {
    "profile": "rig profile name or .yaml path",
    "tissue_profile": "tissue profile name (liver, skin_fat_muscle) or .yaml path",
    "rate_hz": "physics rate (Hz), stepped between joint states",
    "publish_rate_hz": "rate of the published topics (Hz)",
    "noise_sigma_m": "standard deviation of the tip-pose noise (m)",
    "latency_s": "tip-pose latency (s), rounded to whole publish periods",
    "seed": "seed of the noise generator",
    "state_decimation": "tip_wrench, tissue_state and stage_load on every this many tip poses",
}


def _check(name: str, value: object) -> str:
    """'' if ``value`` is acceptable for parameter ``name``, else the reason (names value and limit)."""
    try:
        TissueNodeConfig(**{**_DEFAULTS.__dict__, name: value})
    except ConfigError as exc:
        return str(exc)
    except TypeError:
        return f"{name}: no such parameter"
    return ""


class TissueSimNode(Node):
    """Simulated tissue around the needle: forces, deflection, the measured tip pose.

    Parameters (read once at start; every one validated, a bad value stops the node
    with a message naming it)
    ----------
    profile : str
        Rig profile (``prototype``).
    tissue_profile : str
        Tissue profile (``liver``) or a .yaml path.
    rate_hz : float
        Physics rate (1000 Hz; 100-20000), stepped between joint-state messages by interpolation.
    publish_rate_hz : float
        Rate of every published topic (100 Hz; 1-1000, <= rate_hz), in physics time:
        outputs go out from the joint-state callback once per period of the stamps,
        so what is published depends on the messages only.
    noise_sigma_m : float
        Gaussian noise on the published tip position (0 m; 0-0.01).
    latency_s : float
        Latency of the published tip pose (0 s; 0-1), whole publish periods.
    seed : int
        Seed of the noise (0): the same messages give the same output.
    state_decimation : int
        ``/needle/tip_wrench``, ``/needle/tissue_state`` and ``/needle/stage_load`` go out
        with every this many tip poses (1: each, so all at ``publish_rate_hz``). The tip pose
        closes the loop; a fast loop need not pay for the rest at its rate.
    realtime_priority : int
        0 (default): the scheduling the process was started with; 1..99: ``SCHED_FIFO`` at that
        priority for every thread of the process, set once at start (``needle_core.realtime``).
    use_sim_time : bool
        The physics steps on the joint states' stamps (on /clock's timeline under sim
        time; a zero stamp takes the node clock's now), so a replay is deterministic.

    Subscribes
    ----------
    /needle/joint_states : sensor_msgs/JointState
        Names ``insertion``, ``theta2``, ...; positions (m, rad), velocities optional.
        A bad message (NaN, unknown or missing names, stamp going backwards) is
        rejected with a warning naming the field; nothing is published from it.

    Publishes
    ---------
    /needle/tip_pose : geometry_msgs/PoseStamped
        Tip with the links' deflection, frame ``world``, through the noise and latency model.
    /needle/tip_wrench : geometry_msgs/WrenchStamped
        The tissue's resultant force on the needle (N) and moment about the tip (N m).
    /needle/tissue_state : needle_interfaces/TissueState
    /needle/stage_load : needle_interfaces/StageLoad
        Axial load for hardware_sim (lost steps above the stage's thrust).

    Services, actions: none.
    """

    def __init__(self) -> None:
        super().__init__("tissue_sim")
        for name in ("profile", "tissue_profile"):
            self.declare_parameter(name, getattr(_DEFAULTS, name),
                                   ParameterDescriptor(description=_TEXT[name], read_only=True,
                                                       type=ParameterType.PARAMETER_STRING))
        for name, (lo, hi, unit) in PARAMETER_RANGES.items():
            default = getattr(_DEFAULTS, name)
            if name in ("seed", "state_decimation"):
                desc = ParameterDescriptor(description=_TEXT[name], read_only=True,
                                           type=ParameterType.PARAMETER_INTEGER,
                                           integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi), step=1)])
            else:
                desc = ParameterDescriptor(description=f"{_TEXT[name]} [{unit}]", read_only=True,
                                           type=ParameterType.PARAMETER_DOUBLE,
                                           floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)])
            self.declare_parameter(name, default, desc)
        self.declare_parameter(realtime.PARAMETER_NAME, 0, ParameterDescriptor(
            description=realtime.PARAMETER_TEXT, read_only=True, type=ParameterType.PARAMETER_INTEGER,
            integer_range=[IntegerRange(from_value=0, to_value=realtime.PRIORITY_MAX, step=1)]))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.realtime_priority = self.get_parameter(realtime.PARAMETER_NAME).value
        values = {n: self.get_parameter(n).value for n in _TEXT}
        self.config = TissueNodeConfig(**values)
        self.runner = TissueRunner(self.config)
        # A short queue (20 ms at 500 Hz): the runner interpolates across a
        # skipped sample, so a busy machine costs resolution, not seconds of lag.
        self.create_subscription(JointState, "/needle/joint_states", self._on_joint_state, 10)
        self._pose_pub = self.create_publisher(PoseStamped, "/needle/tip_pose", 10)
        self._wrench_pub = self.create_publisher(WrenchStamped, "/needle/tip_wrench", 10)
        self._state_pub = self.create_publisher(TissueState, "/needle/tissue_state", 10)
        self._load_pub = self.create_publisher(StageLoad, "/needle/stage_load", 10)
        # One message per topic, refilled at every publish (rclpy serialises it in publish()).
        self._pose_msg = PoseStamped()
        self._wrench_msg = WrenchStamped()
        self._state_msg = TissueState()
        self._load_msg = StageLoad()
        self.get_logger().info(
            f"tissue_sim: rig {self.runner.rig.name}, tissue {self.runner.tissue.name} "
            f"(surface x = {self.runner.tissue.surface_x_m:g} m), physics {self.config.rate_hz:g} Hz, "
            f"publish {self.config.publish_rate_hz:g} Hz"
        )

    def _on_set_parameters(self, params: list) -> SetParametersResult:  # type: ignore[type-arg]
        for p in params:
            problem = _check(p.name, p.value) if p.name in _TEXT else ""
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _on_joint_state(self, msg: JointState) -> None:
        fields = joint_state_from_msg(msg, fallback_t_s=self.get_clock().now().nanoseconds * 1e-9)
        try:
            self.runner.accept(t_s=fields.t_s, names=fields.names, positions=fields.positions,
                               velocities=fields.velocities)
        except InputError as exc:
            self.runner.rejected += 1
            self.get_logger().warning(f"joint_states rejected: {exc}")
            return
        if self.runner.publish_due():
            self._publish()

    def _publish(self) -> None:
        out = self.runner.latest
        if out is None:
            return
        measured = self.runner.measure()
        if measured is not None:
            self._pose_pub.publish(fill_tip_pose(self._pose_msg, *measured))
        if not self.runner.state_due():
            return
        self._wrench_pub.publish(fill_tip_wrench(self._wrench_msg, out))
        self._state_pub.publish(fill_tissue_state(self._state_msg, out))
        self._load_pub.publish(fill_stage_load(self._load_msg, out))


def main(args: list[str] | None = None) -> None:
    quiet_sigint()  # a Ctrl-C stops the node through rclpy's handler only (needle_core.stop_signal)
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = TissueSimNode()
        freeze_startup_heap()  # full collector passes then skip start-up's objects (needle_core.heap)
        realtime.apply_at_start(node.realtime_priority, node.get_logger())
        # rclpy's C++ events executor: a joint state costs this node about a fifth less CPU
        # than on the Python executor, which rebuilds its wait set at every message. Its
        # spin() without a timeout busy-waits (Kilted wheels), so it spins in bounded waits.
        # No callback of this node takes the message info (the events executor fails those).
        executor = EventsExecutor()
        executor.add_node(node)
        while executor.context.ok():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (NeedleError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        # A bad parameter stops the node before it starts, with one line naming it.
        sys.stderr.write(f"tissue_sim: {exc}\n")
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
