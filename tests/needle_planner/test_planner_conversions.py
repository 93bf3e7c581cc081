"""Message conversions of the planner package: round trips and field handling."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "needle_planner"))

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import Point, PoseStamped  # noqa: E402
from needle_core.errors import InputError  # noqa: E402
from needle_core.trajectory import HermiteTrajectory  # noqa: E402
from needle_planner import conversions as cv  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

NAMES = ("insertion", "theta2", "theta3")


def test_trajectory_round_trip_is_exact_at_ns_knots() -> None:
    t = np.array([0.0, 0.25, 0.5, 1.125])  # exact in ns
    q = np.array([[0.0, 0.0, 0.0], [0.001, 0.002, 0.004], [0.003, 0.005, 0.01], [0.004, 0.006, 0.012]])
    qd = np.array([[0.0, 0.0, 0.0], [0.01, 0.02, 0.04], [0.005, 0.005, 0.01], [0.0, 0.0, 0.0]])
    traj = HermiteTrajectory(t, q, qd)
    msg = cv.hermite_to_msg(NAMES, traj, stamp_ns=1_700_000_000_123_456_789)
    assert msg.header.stamp.sec == 1_700_000_000 and msg.header.stamp.nanosec == 123_456_789
    assert msg.points[-1].time_from_start.sec == 1 and msg.points[-1].time_from_start.nanosec == 125_000_000
    stamp, back = cv.msg_to_hermite(msg, names=NAMES)
    assert stamp == 1_700_000_000_123_456_789
    ts = np.linspace(0.0, 1.125, 97)
    np.testing.assert_array_equal(back.sample(ts).q, traj.sample(ts).q)


def test_msg_to_hermite_reorders_and_rejects() -> None:
    traj = HermiteTrajectory([0.0, 1.0], [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]], np.zeros((2, 3)))
    msg = cv.hermite_to_msg(("theta3", "insertion", "theta2"), traj, stamp_ns=0)
    _, back = cv.msg_to_hermite(msg, names=NAMES)
    np.testing.assert_array_equal(back.knot_q[0], [2.0, 3.0, 1.0])
    msg.points[1].velocities = []
    with pytest.raises(InputError, match="velocities"):
        cv.msg_to_hermite(msg, names=NAMES)
    with pytest.raises(InputError, match="missing"):
        cv.msg_to_hermite(msg, names=("insertion", "theta9"))


def test_yaw_quaternion_round_trip() -> None:
    for yaw in (-2.5, -0.3, 0.0, 0.01, 1.2, 3.0):
        assert cv.quaternion_yaw(cv.yaw_quaternion(yaw)) == pytest.approx(yaw, abs=1e-15)


def test_joint_state_picks_names_in_any_order() -> None:
    js = JointState(name=["theta3", "swim_motor", "insertion", "theta2"], position=[0.3, 9.0, 0.01, 0.2])
    np.testing.assert_array_equal(cv.joint_state_to_q(js, NAMES), [0.01, 0.2, 0.3])
    assert cv.joint_state_to_q(JointState(name=["insertion"], position=[0.0]), NAMES) is None
    js.position[0] = math.nan
    assert cv.joint_state_to_q(js, NAMES) is None


def test_pose_and_estop() -> None:
    pose = PoseStamped()
    pose.pose.position = Point(x=0.2, y=-0.001, z=0.0)
    pose.header.stamp.sec = 5
    xy, ns = cv.pose_stamped_to_xy(pose)
    assert xy.tolist() == [0.2, -0.001] and ns == 5_000_000_000
    pose.pose.position.x = math.inf
    assert cv.pose_stamped_to_xy(pose) is None
    arr = DiagnosticArray(status=[DiagnosticStatus(name="sim"), DiagnosticStatus(
        name="driver", values=[KeyValue(key="estop_latched", value="True")])])
    assert cv.estop_latched(arr) is True
    arr.status[1].values[0].value = "false"
    assert cv.estop_latched(arr) is False
    assert cv.estop_latched(DiagnosticArray()) is None


def _checked_msg(names: tuple[str, ...], t_ns: list[int], q: np.ndarray, qd: np.ndarray, stamp_ns: int) -> object:
    """The message built element by element through the checked keyword constructors."""
    from builtin_interfaces.msg import Duration, Time
    from std_msgs.msg import Header
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    points = [JointTrajectoryPoint(positions=[float(v) for v in q[i]], velocities=[float(v) for v in qd[i]],
                                   time_from_start=Duration(sec=t // 10**9, nanosec=t % 10**9, check_fields=True),
                                   check_fields=True) for i, t in enumerate(t_ns)]
    header = Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=cv.FRAME_ID)
    return JointTrajectory(header=header, joint_names=list(names), points=points, check_fields=True)


def test_hermite_to_msg_equals_the_checked_constructors_and_serialises_the_same() -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory

    rng = np.random.default_rng(8)
    t = np.concatenate(([0.0], np.cumsum(rng.uniform(0.01, 0.4, 80))))
    q = rng.normal(size=(81, 3))
    qd = np.asfortranarray(rng.normal(size=(81, 3)))  # any memory layout
    traj = HermiteTrajectory(t, q, qd)
    stamp = 1_700_000_000_987_654_321
    msg = cv.hermite_to_msg(NAMES, traj, stamp_ns=stamp)
    want = _checked_msg(NAMES, [int(round(x * 1e9)) for x in t], q, qd, stamp)
    assert msg == want
    # What goes on the wire reads back as the same message. (Not the bytes themselves: rclpy's
    # serialisation leaves CDR's alignment padding as it found the memory, so two serialisations
    # of equal messages can differ there; a fresh-clone run saw one byte of padding differ.)
    assert deserialize_message(serialize_message(msg), JointTrajectory) == want
    p = msg.points[5]
    assert list(p.positions) == q[5].tolist() and list(p.velocities) == qd[5].tolist()
    assert len(p.accelerations) == 0 and len(p.effort) == 0
    p.positions = [1.0, 2.0, 3.0]  # a point's field is its own: the others keep their values
    assert list(p.positions) == [1.0, 2.0, 3.0] and list(msg.points[6].positions) == q[6].tolist()
