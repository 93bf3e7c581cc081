"""Pure conversions between ROS messages and the planning core's types.

No node, no I/O: every function takes message objects or plain values and
returns the other side. Times are integer nanoseconds at the edge
(``builtin_interfaces/Time``) and float seconds inside the core.
"""

from __future__ import annotations

import array
import math
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from needle_core.errors import InputError
from needle_core.planning import PlanRequest
from needle_core.trajectory import HermiteTrajectory
from numpy.typing import NDArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

__all__ = [
    "FRAME_ID",
    "time_to_ns",
    "ns_to_time",
    "s_to_duration",
    "duration_to_s",
    "hermite_to_msg",
    "msg_to_hermite",
    "yaw_quaternion",
    "quaternion_yaw",
    "xy_to_pose",
    "tip_path_to_pose_array",
    "pose_stamped_to_xy",
    "joint_state_to_q",
    "estop_latched",
    "plan_request_from_fields",
]

F64 = NDArray[np.float64]
FRAME_ID = "world"


def time_to_ns(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def ns_to_time(ns: int) -> Time:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def s_to_duration(t_s: float) -> Duration:
    sec, nsec = divmod(int(round(t_s * 1e9)), 1_000_000_000)
    return Duration(sec=sec, nanosec=nsec)


def duration_to_s(d: Duration) -> float:
    return int(d.sec) + int(d.nanosec) * 1e-9


def _points(ns: Sequence[int], q: array.array, qd: array.array, n: int) -> list[JointTrajectoryPoint]:
    """Points with positions ``q[i n:(i + 1) n]``, velocities likewise, at ``ns[i]`` ns."""
    points = []
    for i, t_ns in enumerate(ns):
        p = JointTrajectoryPoint()
        p.positions = q[i * n:(i + 1) * n]
        p.velocities = qd[i * n:(i + 1) * n]
        d = p.time_from_start
        d.sec, d.nanosec = divmod(t_ns, 1_000_000_000)
        points.append(p)
    return points


def hermite_to_msg(names: Sequence[str], traj: HermiteTrajectory, *, stamp_ns: int, frame_id: str = FRAME_ID) -> JointTrajectory:
    """A JointTrajectory with positions and velocities at every knot, knot times from ``stamp_ns``."""
    msg = JointTrajectory()
    msg.header = Header(stamp=ns_to_time(stamp_ns), frame_id=frame_id)
    msg.joint_names = list(names)
    ns = np.rint((traj.knot_t_s - traj.knot_t_s[0]) * 1e9).astype(np.int64).tolist()
    # Every knot's values in one float64 buffer each; a point's field is a slice of it
    # (array.array('d'), what the message stores anyway), with no per-element checks.
    n = traj.knot_q.shape[1]
    q = array.array("d", np.ascontiguousarray(traj.knot_q, dtype=np.float64).tobytes())
    qd = array.array("d", np.ascontiguousarray(traj.knot_qd, dtype=np.float64).tobytes())
    msg.points = _points(ns, q, qd, n)
    return msg


def msg_to_hermite(msg: JointTrajectory, *, names: Sequence[str] | None = None) -> tuple[int, HermiteTrajectory]:
    """``(stamp_ns, trajectory)``, knot times relative to the stamp, joints in ``names`` order.

    Raises
    ------
    InputError
        Missing joints, missing velocities, non-finite values or times that do not increase.
    """
    order = list(msg.joint_names)
    want = list(names) if names is not None else order
    missing = [n for n in want if n not in order]
    if missing:
        raise InputError("joint_names", order, f"missing {missing}")
    idx = [order.index(n) for n in want]
    if len(msg.points) < 2:
        raise InputError("points", len(msg.points), "need at least 2 points")
    t, q, qd = [], [], []
    for i, p in enumerate(msg.points):
        if len(p.positions) != len(order) or len(p.velocities) != len(order):
            raise InputError(f"points[{i}]", (len(p.positions), len(p.velocities)),
                             f"need {len(order)} positions and {len(order)} velocities")
        t.append(duration_to_s(p.time_from_start))
        q.append([p.positions[j] for j in idx])
        qd.append([p.velocities[j] for j in idx])
    ta, qa, qda = (np.asarray(v, dtype=np.float64) for v in (t, q, qd))
    if not (np.all(np.isfinite(qa)) and np.all(np.isfinite(qda))):
        raise InputError("points", "non-finite", "positions and velocities must be finite")
    if np.any(np.diff(ta) <= 0.0):
        raise InputError("points.time_from_start", ta.tolist(), "must increase strictly")
    return time_to_ns(msg.header.stamp), HermiteTrajectory(ta, qa, qda)


def yaw_quaternion(yaw_rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw_rad), w=math.cos(0.5 * yaw_rad))


def quaternion_yaw(q: Quaternion) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def xy_to_pose(xy_m: Sequence[float] | F64, heading_rad: float) -> Pose:
    return Pose(position=Point(x=float(xy_m[0]), y=float(xy_m[1]), z=0.0), orientation=yaw_quaternion(heading_rad))


def tip_path_to_pose_array(xy_m: F64, heading_rad: F64, *, stamp_ns: int, frame_id: str = FRAME_ID) -> PoseArray:
    msg = PoseArray()
    msg.header = Header(stamp=ns_to_time(stamp_ns), frame_id=frame_id)
    half = 0.5 * np.asarray(heading_rad, dtype=np.float64)
    poses = []
    for (x, y), qz, qw in zip(np.asarray(xy_m).tolist(), np.sin(half).tolist(), np.cos(half).tolist()):
        pose = Pose()
        pos, rot = pose.position, pose.orientation
        pos.x, pos.y = x, y
        rot.z, rot.w = qz, qw
        poses.append(pose)
    msg.poses = poses
    return msg


def pose_stamped_to_xy(msg: PoseStamped) -> tuple[F64, int] | None:
    """Tip (x, y) in m and the stamp in ns; None for a non-finite pose."""
    xy = np.array([msg.pose.position.x, msg.pose.position.y], dtype=np.float64)
    if not np.all(np.isfinite(xy)):
        return None
    return xy, time_to_ns(msg.header.stamp)


def joint_state_to_q(msg: JointState, names: Sequence[str]) -> F64 | None:
    """Positions of ``names`` from a JointState (any order, extra joints ignored); None if incomplete."""
    order = list(msg.name)
    if len(msg.position) != len(order) or any(n not in order for n in names):
        return None
    q = np.array([msg.position[order.index(n)] for n in names], dtype=np.float64)
    return q if np.all(np.isfinite(q)) else None


def estop_latched(msg: DiagnosticArray, *, status_name: str = "driver", key: str = "estop_latched") -> bool | None:
    """True/False from the driver's status (``estop_latched`` = 'true'/'false'); None if absent."""
    for status in msg.status:
        if status.name != status_name:
            continue
        for kv in status.values:
            if kv.key == key:
                return bool(str(kv.value).strip().lower() == "true")
    return None


def plan_request_from_fields(target: Point, duration_s: float, strategy: str, start_q: F64 | None) -> PlanRequest:
    return PlanRequest(
        target_x_m=float(target.x),
        target_y_m=float(target.y),
        target_z_m=float(target.z),
        duration_s=float(duration_s),
        strategy=str(strategy),
        start_q=None if start_q is None else tuple(float(v) for v in start_q),
    )
