"""Message conversions of tissue_sim: round trips and the fields the node fills."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from needle_core.kinematics import TipPose
from needle_core.profiles import load_profile
from needle_core.tissue.profile import load_tissue_profile
from needle_core.tissue.simulator import TissueSimulator
from geometry_msgs.msg import PoseStamped, WrenchStamped

from needle_interfaces.msg import StageLoad, TissueState
from needle_sim.tissue_conversions import (
    fill_stage_load,
    fill_tip_pose,
    fill_tip_wrench,
    fill_tissue_state,
    joint_state_from_msg,
    s_to_time,
    stage_load_msg,
    time_to_s,
    tip_pose_msg,
    tip_wrench_msg,
    tissue_state_msg,
)


def test_time_round_trip() -> None:
    for t in (0.0, 1.5, 123.000000001, 1.8e9 + 0.25):
        assert abs(time_to_s(s_to_time(t)) - t) < 1e-9 * max(1.0, t) * 2


def test_joint_state_fields_and_zero_stamp_fallback() -> None:
    msg = JointState()
    msg.name = ["insertion", "theta2", "theta3"]
    msg.position = [0.01, 0.02, 0.03]
    f = joint_state_from_msg(msg, fallback_t_s=7.5)
    assert f.t_s == 7.5 and f.names == ("insertion", "theta2", "theta3") and f.velocities == ()
    msg.header.stamp = Time(sec=3, nanosec=500_000_000)
    assert joint_state_from_msg(msg, fallback_t_s=7.5).t_s == 3.5


def test_tip_pose_heading_is_a_rotation_about_z() -> None:
    m = tip_pose_msg(2.0, TipPose(0.21, -0.003, 0.3))
    assert m.header.frame_id == "world"
    q = m.pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), 0.3)
    assert math.isclose(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w, 1.0)


def test_output_messages_carry_the_simulator_fields() -> None:
    sim = TissueSimulator(rig=load_profile("prototype"), tissue=load_tissue_profile("liver"))
    for k in range(0, 8001, 4):
        t = k * 1e-3
        out = sim.step(t, [0.003 * t, 0.0, 0.0], [0.003, 0.0, 0.0])
    state = tissue_state_msg(out)
    assert state.phase == "punctured" and state.layer == "parenchyma" and state.layer_index == 1
    assert state.cutting_force == 0.94 and state.axial_force == out.axial_force_n
    assert math.isclose(state.puncture_time, out.puncture_time_s)
    load = stage_load_msg(out)
    assert load.force == out.stage_load_n and load.velocity == 0.003
    w = tip_wrench_msg(out)
    assert w.wrench.force.x == -out.axial_force_n and w.header.frame_id == "world"
    before = tissue_state_msg(TissueSimulator(rig=load_profile("prototype"),
                                              tissue=load_tissue_profile("liver")).step(0.0, [0.0] * 3, [0.0] * 3))
    assert math.isnan(before.puncture_time) and before.phase == "outside" and before.layer_index == -1


def test_reused_messages_are_refilled_whole() -> None:
    # One message per topic is refilled at every publish: each fill must leave exactly what a
    # fresh message would carry, whatever the previous fill left (here: inside tissue, then outside).
    sim = TissueSimulator(rig=load_profile("prototype"), tissue=load_tissue_profile("liver"))
    for k in range(0, 8001, 4):
        t = k * 1e-3
        inside = sim.step(t, [0.003 * t, 0.0, 0.0], [0.003, 0.0, 0.0])
    outside = TissueSimulator(rig=load_profile("prototype"), tissue=load_tissue_profile("liver")).step(
        1.25, [0.0] * 3, [0.0] * 3)
    pose, wrench, state, load = PoseStamped(), WrenchStamped(), TissueState(), StageLoad()
    for out in (inside, outside):
        fill_tip_pose(pose, out.t_s, out.tip)
        fill_tip_wrench(wrench, out)
        fill_tissue_state(state, out)
        fill_stage_load(load, out)
        sec, nsec = (8, 0) if out is inside else (1, 250_000_000)
        for m in (pose, wrench, state, load):
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (sec, nsec)
        p, q = pose.pose.position, pose.pose.orientation
        assert (p.x, p.y, p.z) == (out.tip.x_m, out.tip.y_m, 0.0) and pose.header.frame_id == "world"
        assert (q.x, q.y) == (0.0, 0.0) and math.isclose(2 * math.atan2(q.z, q.w), out.tip.heading_rad, abs_tol=1e-15)
        assert (wrench.wrench.force.x, wrench.wrench.force.y, wrench.wrench.torque.z) == (
            out.wrench_xy_n[0], out.wrench_xy_n[1], out.wrench_torque_nm)
        assert (wrench.wrench.force.z, wrench.wrench.torque.x, wrench.wrench.torque.y) == (0.0, 0.0, 0.0)
        assert (state.phase, state.layer, state.layer_index) == (out.phase, out.layer, out.layer_index)
        assert (state.depth, state.axial_force, state.tip_deflection) == (
            out.depth_m, out.axial_force_n, out.tip_deflection_m)
        assert (load.force, load.velocity, load.header.frame_id) == (out.stage_load_n, out.stage_velocity_mps, "")
        assert pose == tip_pose_msg(out.t_s, out.tip) and wrench == tip_wrench_msg(out)
        assert load == stage_load_msg(out)
        if out is inside:
            assert state == tissue_state_msg(out) and state.phase == "punctured"
    assert state.phase == "outside" and state.layer == "" and math.isnan(state.puncture_time)
