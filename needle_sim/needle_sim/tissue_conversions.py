"""Message conversions of the tissue simulation node (pure functions, at the edge)."""

from __future__ import annotations

import math
from typing import NamedTuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState

from needle_core.kinematics import TipPose
from needle_core.tissue.simulator import TissueOutput
from needle_interfaces.msg import StageLoad, TissueState

__all__ = [
    "WORLD_FRAME",
    "JointStateFields",
    "time_to_s",
    "s_to_time",
    "joint_state_from_msg",
    "tip_pose_msg",
    "tip_wrench_msg",
    "tissue_state_msg",
    "stage_load_msg",
    "set_stamp",
    "fill_tip_pose",
    "fill_tip_wrench",
    "fill_tissue_state",
    "fill_stage_load",
]

WORLD_FRAME = "world"


class JointStateFields(NamedTuple):
    """The fields of a JointState the core needs, unvalidated (the core checks them)."""

    t_s: float
    names: tuple[str, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]


def time_to_s(t: Time) -> float:
    """builtin_interfaces/Time to seconds."""
    return float(t.sec) + 1e-9 * float(t.nanosec)


def s_to_time(t_s: float) -> Time:
    """Seconds (>= 0) to builtin_interfaces/Time."""
    return set_stamp(Time(), t_s)


def set_stamp(stamp: Time, t_s: float) -> Time:
    """Write seconds (>= 0) into ``stamp`` (builtin_interfaces/Time); returns ``stamp``."""
    stamp.sec, stamp.nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)
    return stamp


def joint_state_from_msg(msg: JointState, *, fallback_t_s: float) -> JointStateFields:
    """Names, positions and velocities; a zero stamp is replaced by ``fallback_t_s`` (receive time)."""
    t = time_to_s(msg.header.stamp)
    # rclpy gives str names and array('d') values: tuple() already yields str and float.
    return JointStateFields(
        t_s=t if t > 0.0 else fallback_t_s,
        names=tuple(map(str, msg.name)),
        positions=tuple(map(float, msg.position)),
        velocities=tuple(map(float, msg.velocity)),
    )


def tip_pose_msg(t_s: float, pose: TipPose) -> PoseStamped:
    """Planar tip pose: position (m) in the world frame, heading as a rotation about z."""
    return fill_tip_pose(PoseStamped(), t_s, pose)


def fill_tip_pose(msg: PoseStamped, t_s: float, pose: TipPose) -> PoseStamped:
    """Write the tip pose into ``msg`` (every field :func:`tip_pose_msg` sets); returns ``msg``.

    A node publishing at a high rate reuses one message: rclpy serialises it during ``publish``.
    """
    set_stamp(msg.header.stamp, t_s)
    msg.header.frame_id = WORLD_FRAME
    position, orientation = msg.pose.position, msg.pose.orientation
    position.x = pose.x_m
    position.y = pose.y_m
    position.z = 0.0
    orientation.z = math.sin(0.5 * pose.heading_rad)
    orientation.w = math.cos(0.5 * pose.heading_rad)
    return msg


def tip_wrench_msg(out: TissueOutput) -> WrenchStamped:
    """The tissue's resultant force on the needle (N) and its moment about the tip (N m), world frame."""
    return fill_tip_wrench(WrenchStamped(), out)


def fill_tip_wrench(msg: WrenchStamped, out: TissueOutput) -> WrenchStamped:
    """Write the wrench into ``msg`` (every field :func:`tip_wrench_msg` sets); returns ``msg``."""
    set_stamp(msg.header.stamp, out.t_s)
    msg.header.frame_id = WORLD_FRAME
    msg.wrench.force.x = out.wrench_xy_n[0]
    msg.wrench.force.y = out.wrench_xy_n[1]
    msg.wrench.torque.z = out.wrench_torque_nm
    return msg


def tissue_state_msg(out: TissueOutput) -> TissueState:
    """TissueState; ``puncture_time`` is NaN before the first puncture."""
    return fill_tissue_state(TissueState(), out)


def fill_tissue_state(msg: TissueState, out: TissueOutput) -> TissueState:
    """Write the tissue state into ``msg`` (every field :func:`tissue_state_msg` sets); returns ``msg``."""
    set_stamp(msg.header.stamp, out.t_s)
    msg.header.frame_id = WORLD_FRAME
    msg.phase = out.phase
    msg.layer = out.layer
    msg.layer_index = int(out.layer_index)
    msg.depth = out.depth_m
    msg.inserted_length = out.inserted_length_m
    msg.stiffness_force = out.stiffness_force_n
    msg.cutting_force = out.cutting_force_n
    msg.friction_force = out.friction_force_n
    msg.axial_force = out.axial_force_n
    msg.lateral_force = out.lateral_force_n
    msg.tip_deflection = out.tip_deflection_m
    msg.bending_energy = out.bending_energy_j
    msg.puncture_time = out.puncture_time_s
    return msg


def stage_load_msg(out: TissueOutput) -> StageLoad:
    """Axial load on the forward stage (N, positive opposes insertion) at the stage velocity."""
    return fill_stage_load(StageLoad(), out)


def fill_stage_load(msg: StageLoad, out: TissueOutput) -> StageLoad:
    """Write the stage load into ``msg`` (every field :func:`stage_load_msg` sets); returns ``msg``."""
    set_stamp(msg.header.stamp, out.t_s)
    msg.force = out.stage_load_n
    msg.velocity = out.stage_velocity_mps
    return msg
