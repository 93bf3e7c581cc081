"""The planner's raw JointTrajectory bytes, against rclpy's deserialisation of them."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from needle_core.trajectory import HermiteTrajectory
from needle_planner import conversions as cv
from needle_planner.trajectory_wire import hermite_to_cdr


def _traj(k: int, n: int, seed: int) -> HermiteTrajectory:
    rng = np.random.default_rng(seed)
    t = 3.25 + np.concatenate(([0.0], np.cumsum(rng.uniform(0.001, 0.9, k - 1))))
    return HermiteTrajectory(t, rng.normal(size=(k, n)), np.asfortranarray(rng.normal(size=(k, n))))


@pytest.mark.parametrize("k", [2, 3, 81, 500])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 7])
@pytest.mark.parametrize("frame_id", ["", "w", "world", "odd_frame"])
def test_the_bytes_deserialise_to_the_message_hermite_to_msg_builds(k: int, n: int, frame_id: str) -> None:
    names = [f"j{i}" * (i + 1) for i in range(n)]
    traj = _traj(k, n, seed=k + 7 * n)
    for stamp in (0, 1_797_196_023_161_524_588):
        raw = hermite_to_cdr(names, traj, stamp_ns=stamp, frame_id=frame_id)
        assert deserialize_message(raw, JointTrajectory) == cv.hermite_to_msg(names, traj, stamp_ns=stamp,
                                                                               frame_id=frame_id)


def test_names_that_do_not_match_the_columns_are_refused() -> None:
    with pytest.raises(ValueError, match="joint_names: got 2 names for 3 columns"):
        hermite_to_cdr(["a", "b"], _traj(3, 3, 0), stamp_ns=0, frame_id="world")
