"""The driver's reading of /needle/joint_trajectory bytes, against rclpy's own deserialisation."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from needle_driver.conversions import start_from_msg, trajectory_from_msg
from needle_driver.trajectory_wire import WireError, trajectory_from_cdr

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["insertion", "theta2", "theta3", "theta4"]


def _msg(k: int, n: int, *, stamp=(12, 345_678_901), frame_id="world", acc=False, seed=0) -> JointTrajectory:
    rng = np.random.default_rng(seed)
    m = JointTrajectory(joint_names=[f"joint{j}" for j in range(n)] if n != 4 else list(NAMES))
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id = frame_id
    for i in range(k):
        p = JointTrajectoryPoint(positions=rng.normal(size=n).tolist(), velocities=rng.normal(size=n).tolist(),
                                 time_from_start=Duration(sec=i // 3, nanosec=int(rng.integers(0, 10**9))))
        if acc:
            p.accelerations = rng.normal(size=n).tolist()
        m.points.append(p)
    return m


def _same(msg: JointTrajectory) -> None:
    got = trajectory_from_cdr(serialize_message(msg))
    assert got is not None
    traj, start = got
    want = trajectory_from_msg(msg)
    assert traj.joint_names == want.joint_names
    np.testing.assert_array_equal(np.asarray(traj.t_s), np.asarray(want.t_s))
    np.testing.assert_array_equal(traj.positions, np.asarray(want.positions))
    np.testing.assert_array_equal(traj.velocities, np.asarray(want.velocities))
    if any(len(a) for a in want.accelerations):
        np.testing.assert_array_equal(traj.accelerations, np.asarray(want.accelerations))
    else:
        assert traj.accelerations is None
    assert start == start_from_msg(msg)


@pytest.mark.parametrize("k", [2, 3, 81, 400])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_a_regular_trajectory_reads_as_rclpy_deserialises_it(k: int, n: int) -> None:
    _same(_msg(k, n, seed=k * 10 + n))


@pytest.mark.parametrize("frame_id", ["", "w", "wor", "world", "a_longer_frame_name", "f" * 300])
@pytest.mark.parametrize("acc", [False, True])
def test_every_alignment_of_the_points_and_accelerations_read_the_same(frame_id: str, acc: bool) -> None:
    # The frame id's length moves the points against the 8-byte alignment of their doubles.
    _same(_msg(5, 4, frame_id=frame_id, acc=acc))
    _same(_msg(5, 3, frame_id=frame_id, acc=acc, stamp=(0, 0)))


def test_the_planners_own_messages_read_the_same() -> None:
    sys.path.insert(0, str(ROOT / "needle_planner"))
    from needle_core.trajectory import HermiteTrajectory
    from needle_planner import conversions as cv

    t = np.concatenate(([0.0], np.cumsum(np.random.default_rng(3).uniform(0.01, 0.2, 80))))
    q = np.random.default_rng(4).normal(size=(81, 4))
    _same(cv.hermite_to_msg(NAMES, HermiteTrajectory(t, q, q[::-1].copy()), stamp_ns=1_797_000_000_123_456_789))


def test_an_irregular_trajectory_is_left_to_rclpy() -> None:
    # Ragged rows, a missing velocity, accelerations at one point only, too few points or
    # names: read as a message, so validation names the point as before.
    ragged = _msg(4, 4)
    ragged.points[2].positions = [0.0, 1.0, 2.0]
    no_vel = _msg(4, 4)
    no_vel.points[0].velocities = []
    some_acc = _msg(4, 4)
    some_acc.points[3].accelerations = [0.0] * 4
    for m in (ragged, no_vel, some_acc, _msg(1, 4), _msg(0, 4), JointTrajectory()):
        assert trajectory_from_cdr(serialize_message(m)) is None


def test_bytes_cut_short_are_refused_or_left_to_rclpy_never_misread() -> None:
    raw = serialize_message(_msg(6, 4))
    whole = trajectory_from_cdr(raw)
    assert whole is not None
    for cut in range(len(raw) - 1, 3, -1):
        try:
            got = trajectory_from_cdr(raw[:cut])
        except (WireError, UnicodeDecodeError):
            continue
        # What is read from a prefix can only be the whole message's data (trailing padding cut).
        if got is not None:
            np.testing.assert_array_equal(got[0].positions, whole[0].positions)
            np.testing.assert_array_equal(got[0].velocities, whole[0].velocities)
    assert trajectory_from_cdr(b"") is None and trajectory_from_cdr(b"\x00\x00\x00\x00" + raw[4:]) is None
