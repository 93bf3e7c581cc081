"""Malformed and unsafe JointTrajectory messages, each with the words its rejection must contain.

Shared by the ROS-free unit test (tests/needle_driver/test_malformed.py) and the
process-level test (tests/integration/test_driver_bad_input.py). Every case
starts from a valid 1 s, 3 mm rest-to-rest insertion (11 knots) and breaks one
thing, except where a case needs its own trajectory.
"""

from __future__ import annotations

import copy
import math
import sys
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajectories import GAIN, NAMES, insertion, swim_angle  # noqa: E402,F401 - swim_angle for the tests


def duration(t_s: float) -> Duration:
    ns = int(round(t_s * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def to_msg(names, t, pos, vel, acc=None) -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = list(names)
    for k in range(len(t)):
        p = JointTrajectoryPoint()
        p.time_from_start = duration(float(t[k]))
        p.positions = [float(x) for x in pos[k]]
        p.velocities = [float(x) for x in vel[k]]
        if acc is not None:
            p.accelerations = [float(x) for x in acc[k]]
        msg.points.append(p)
    return msg


def valid(**kw) -> JointTrajectory:
    args = dict(depth_m=0.003, duration_s=1.0, n=11)
    args.update(kw)
    return to_msg(*insertion(**args))


class Case(NamedTuple):
    name: str
    build: Callable[[], JointTrajectory]
    expect: str | tuple[str, ...]

    def matches(self, message: str) -> bool:
        """Every expected fragment is in ``message``."""
        parts = (self.expect,) if isinstance(self.expect, str) else self.expect
        return all(p in message for p in parts)


def _edit(fn: Callable[[JointTrajectory], None], **kw) -> Callable[[], JointTrajectory]:
    def build() -> JointTrajectory:
        m = valid(**kw)
        fn(m)
        return m
    return build


def _set(k: int, field: str, j: int, value: float):
    def fn(m: JointTrajectory) -> None:
        row = list(getattr(m.points[k], field))
        row[j] = value
        setattr(m.points[k], field, row)
    return fn


def _swap_times(m: JointTrajectory) -> None:
    m.points[3].time_from_start, m.points[4].time_from_start = m.points[4].time_from_start, m.points[3].time_from_start


def _repeat_time(m: JointTrajectory) -> None:
    m.points[4].time_from_start = copy.copy(m.points[3].time_from_start)


def _negative_start(m: JointTrajectory) -> None:
    m.points[0].time_from_start = Duration(sec=-1, nanosec=0)


def _names(names):
    def fn(m: JointTrajectory) -> None:
        m.joint_names = list(names)
    return fn


def _drop_column(j: int):
    def fn(m: JointTrajectory) -> None:
        m.joint_names = [n for i, n in enumerate(m.joint_names) if i != j]
        for p in m.points:
            p.positions = [x for i, x in enumerate(p.positions) if i != j]
            p.velocities = [x for i, x in enumerate(p.velocities) if i != j]
    return fn


def _short_row(k: int, field: str):
    def fn(m: JointTrajectory) -> None:
        setattr(m.points[k], field, list(getattr(m.points[k], field))[:2])
    return fn


def _no_velocities(m: JointTrajectory) -> None:
    for p in m.points:
        p.velocities = []


def _accelerations_short(m: JointTrajectory) -> None:
    for p in m.points:
        p.accelerations = [0.0, 0.0, 0.0]
    m.points[2].accelerations = [0.0]


def _acceleration_given(m: JointTrajectory) -> None:
    for p in m.points:
        p.accelerations = [0.0, 0.0, 0.0]
    m.points[5].accelerations = [1.0, 0.0, 0.0]


def _empty(m: JointTrajectory) -> None:
    m.joint_names = []
    m.points = []


def _no_points(m: JointTrajectory) -> None:
    m.points = []


def _one_point(m: JointTrajectory) -> None:
    m.points = [m.points[0]]


def _joints(theta2: float, theta3: float, *, peak_at: int = 5):
    """Move the revolute joints to (theta2, theta3) at one interior knot, at rest elsewhere."""
    def fn(m: JointTrajectory) -> None:
        for k, p in enumerate(m.points):
            w = math.sin(math.pi * k / (len(m.points) - 1)) ** 2
            pos = list(p.positions)
            pos[1], pos[2] = theta2 * w, theta3 * w
            p.positions = pos
            vel = list(p.velocities)
            vel[1] = vel[2] = 0.0
            p.velocities = vel
    return fn


def _midway_inconsistent(m: JointTrajectory) -> None:
    # Consistent knots (all straight) but theta2 alone has a velocity at knot 5: between knots
    # the Hermite bends theta2 while theta3 stays 0, which one motor cannot do.
    v = list(m.points[5].velocities)
    v[1] = 0.05
    m.points[5].velocities = v


def _overshoot() -> JointTrajectory:
    t = np.array([0.0, 3.0, 6.0])
    pos = np.array([[0.046, 0.0, 0.0], [0.05, 0.0, 0.0], [0.05, 0.0, 0.0]])
    vel = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.0, 0.0]])
    return to_msg(NAMES, t, pos, vel)


def _long() -> JointTrajectory:
    return to_msg(NAMES, [0.0, 4000.0], np.zeros((2, 3)), np.zeros((2, 3)))


def _close_points() -> JointTrajectory:
    return to_msg(NAMES, [0.0, 0.0005, 1.0], np.zeros((3, 3)), np.zeros((3, 3)))


CASES: list[Case] = [
    Case("empty message", _edit(_empty), "joint_names: empty"),
    Case("names but no points", _edit(_no_points), "points: empty trajectory"),
    Case("a single point", _edit(_one_point), "only 1 point"),
    Case("unsorted time_from_start", _edit(_swap_times), "times must increase"),
    Case("repeated time_from_start", _edit(_repeat_time), "repeats the previous point's time"),
    Case("negative time_from_start", _edit(_negative_start), "time_from_start must be >= 0"),
    Case("NaN position", _edit(_set(5, "positions", 0, math.nan)), ("positions[5][insertion]: got", "nan", "must be finite")),
    Case("inf position", _edit(_set(2, "positions", 2, math.inf)), ("positions[2][theta3]: got", "inf", "must be finite")),
    Case("inf velocity", _edit(_set(5, "velocities", 1, math.inf)), ("velocities[5][theta2]: got", "inf", "must be finite")),
    Case("-inf velocity", _edit(_set(3, "velocities", 0, -math.inf)), ("velocities[3][insertion]: got", "-inf", "must be finite")),
    Case("NaN acceleration", _edit(lambda m: [setattr(p, "accelerations", [0.0, math.nan, 0.0]) for p in m.points]),
         ("accelerations[0][theta2]: got", "nan", "must be finite")),
    Case("missing joint name", _edit(_drop_column(2)), "joint_names: missing ['theta3']"),
    Case("unknown joint name", _edit(_names(("insertion", "theta2", "elbow"))), "unknown joint 'elbow'"),
    Case("repeated joint name", _edit(_names(("insertion", "theta2", "theta2"))), "'theta2' appears 2 times"),
    Case("empty joint name", _edit(_names(("insertion", "", "theta3"))), "joint_names[1]: got ''"),
    Case("positions shorter than names", _edit(_short_row(3, "positions")), "positions[3]: got 2 values, expected 3"),
    Case("velocities shorter than names", _edit(_short_row(6, "velocities")), "velocities[6]: got 2 values, expected 3"),
    Case("no velocities at all", _edit(_no_velocities), "velocities[0]: missing"),
    Case("velocities missing at one point", _edit(lambda m: setattr(m.points[4], "velocities", [])),
         "velocities[4]: missing at point 4"),
    Case("accelerations length disagrees", _edit(_accelerations_short), "accelerations[2]: got 1 values"),
    Case("not at rest at the start", _edit(_set(0, "velocities", 0, 0.001)), "must start at rest"),
    Case("not at rest at the end", _edit(_set(10, "velocities", 0, 0.001)), "must end at rest"),
    Case("over speed", lambda: valid(depth_m=0.02, duration_s=0.5), "exceeds the limit"),
    Case("over acceleration", lambda: valid(depth_m=0.001, duration_s=0.1), "acceleration"),
    Case("acceleration given over the limit", _edit(_acceleration_given), "given at point 5 exceeds the limit"),
    Case("beyond travel maximum", lambda: valid(depth_m=0.06, duration_s=6.0), "exceeds the travel maximum 0.05 m"),
    Case("below travel minimum", lambda: valid(depth_m=-0.001), "below the travel minimum 0 m"),
    Case("overshoot between knots", _overshoot, "overshoot between knots"),
    # Slow (10 s) so that the joints' own rate limits are not what trips.
    Case("joints inconsistent with the mechanism", _edit(_joints(0.002, 0.0), duration_s=10.0),
         "cannot be produced by the single swim-wave motor"),
    Case("beyond the mechanism's reach", _edit(_joints(0.02, 0.04), duration_s=10.0), "beyond the mechanism's reach"),
    Case("velocities inconsistent with the mechanism", _edit(_midway_inconsistent), "midway through the segment"),
    Case("start far from the current position", lambda: valid(x0_m=0.004), "more than the start tolerance"),
    Case("start off the commanded step", lambda: valid(x0_m=0.0005), "exceeds the limit 0.05 m/s^2"),
    Case("longer than the duration bound", _long, "longer than the limit of 3600 s"),
    Case("points closer than the minimum interval", _close_points, "shorter than the minimum interval"),
]

assert len({c.name for c in CASES}) == len(CASES)
del GAIN
