"""Regenerate the small bags under tests/fixtures/bags/ (``make fixtures``).

``synthetic_run``: every topic of the rig for 2 s at 50 Hz, written with the
project's recorder core (rosbags, MCAP, raw CDR), from closed forms whose
figures are known without running anything:

* tip path: straight from (0.200, 0) m to (0.2200, 0.0030) m; the bag's
  ``needle.target`` is (0.2203, 0.0034) m, so the targeting error is
  hypot(0.3, 0.4) mm = 0.5 mm;
* tip force (3 s, 4 s, 0) N with s = sin(pi t / 2): peak 5 N at t = 1 s;
* tissue phase outside (t < 0.3 s), pre_puncture, punctured from t = 0.8 s
  (puncture_time 0.8 s); bending energy 1e-3 t J;
* motor steps commanded 1000 t (stage) and 200 t (swim) steps; the stage
  loses 7 steps at t = 1 s (executed = commanded - 7 after, effort = 7);
* a planned trajectory: insertion 0 -> 0.02 m, all angles 0.

No ROS graph is needed: messages are built and serialised with rosbags.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from needle_cli.bag.recorder import Recorder  # noqa: E402
from needle_cli.bag.types import TOPIC_TYPES, typestore  # noqa: E402

OUT = ROOT / "tests" / "fixtures" / "bags"
T0_NS = 1_700_000_000_000_000_000
RATE_HZ = 50
DURATION_S = 2.0
TARGET_M = (0.2203, 0.0034)
PUNCTURE_S = 0.8
LOST_STAGE_STEPS = 7


def synthetic_run(path: Path) -> Path:
    store = typestore()
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def stamp(t_s: float) -> object:
        ns = T0_NS + int(round(t_s * 1e9))
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(t_s: float) -> object:
        return Header(stamp=stamp(t_s), frame_id="world")

    if path.exists():
        shutil.rmtree(path)
    params = {"profile": "prototype", "use_sim_time": True}
    rec = Recorder(path, custom_data={
        "needle.target": f"{TARGET_M[0]},{TARGET_M[1]}",
        "needle.params./planner": json.dumps(params),
        "needle.params./tissue_sim": json.dumps({**params, "seed": 3}),
    }).open()
    for topic, msgtype in TOPIC_TYPES.items():
        rec.add_topic(topic, msgtype)

    def put(topic: str, t_s: float, msg: object) -> None:
        rec.write(topic, store.serialize_cdr(msg, TOPIC_TYPES[topic]), T0_NS + int(round(t_s * 1e9)))

    Point, Quat, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
    Vec = T["geometry_msgs/msg/Vector3"]
    JTP, Dur = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
    names = ["insertion", "theta2", "theta3"]
    points = [
        JTP(positions=np.array([0.02 * k / 4, 0.0, 0.0]), velocities=np.zeros(0), accelerations=np.zeros(0),
            effort=np.zeros(0), time_from_start=Dur(sec=int(k // 2), nanosec=int(500_000_000 * (k % 2))))
        for k in range(5)
    ]
    put("/needle/joint_trajectory", 0.0, T["trajectory_msgs/msg/JointTrajectory"](header=header(0.0), joint_names=names, points=points))
    n = int(DURATION_S * RATE_HZ)
    for i in range(1, n + 1):
        t = i / RATE_HZ
        u = t / DURATION_S
        put("/clock", t, T["rosgraph_msgs/msg/Clock"](clock=stamp(t)))
        x, y = 0.200 + 0.020 * u, 0.0030 * u
        put("/needle/tip_pose", t, T["geometry_msgs/msg/PoseStamped"](
            header=header(t), pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))))
        s = math.sin(math.pi * t / 2.0)
        put("/needle/tip_wrench", t, T["geometry_msgs/msg/WrenchStamped"](
            header=header(t), wrench=T["geometry_msgs/msg/Wrench"](force=Vec(x=3 * s, y=4 * s, z=0.0), torque=Vec(x=0.0, y=0.0, z=0.0))))
        phase = "outside" if t < 0.3 else ("pre_puncture" if t < PUNCTURE_S else "punctured")
        put("/needle/tissue_state", t, T["needle_interfaces/msg/TissueState"](
            header=header(t), phase=phase, layer="" if phase == "outside" else "capsule",
            layer_index=-1 if phase == "outside" else 0, depth=max(0.0, 0.02 * (u - 0.15)),
            inserted_length=max(0.0, 0.02 * (u - 0.15)), stiffness_force=0.0, cutting_force=0.0,
            friction_force=0.0, axial_force=2.0 * s, lateral_force=0.0, tip_deflection=0.0,
            bending_energy=1e-3 * t, puncture_time=PUNCTURE_S if t >= PUNCTURE_S else math.nan))
        put("/needle/joint_states", t, T["sensor_msgs/msg/JointState"](
            header=header(t), name=names, position=np.array([0.02 * u, 0.01 * u, -0.005 * u]),
            velocity=np.zeros(3), effort=np.zeros(0)))
        stage, swim = round(1000 * t), round(200 * t)
        lost = LOST_STAGE_STEPS if t >= 1.0 else 0
        put("/needle/motor_states", t, T["sensor_msgs/msg/JointState"](
            header=header(t), name=["stage", "swim"], position=np.array([float(stage), float(swim)]),
            velocity=np.array([1000.0, 200.0]), effort=np.zeros(0)))
        put("/needle/motor_states_executed", t, T["sensor_msgs/msg/JointState"](
            header=header(t), name=["stage", "swim"], position=np.array([float(stage - lost), float(swim)]),
            velocity=np.array([1000.0, 200.0]), effort=np.array([float(lost), 0.0])))
        put("/needle/stage_load", t, T["needle_interfaces/msg/StageLoad"](header=header(t), force=2.0 * s, velocity=0.01))
        if i % 25 == 0:
            put("/needle/step_pulses", t, T["needle_interfaces/msg/StepPulseTrain"](
                header=header(t), motor="stage", trajectory_id=1, sequence=i // 25 - 1, last=i == n,
                start_time=stamp(t + 0.1), step_offsets=np.arange(1, 6) * 1e-3, directions=np.ones(5, dtype=np.int8),
                position_before=i, position_after=i + 5, pulse_width=2e-5, min_pulse_width=1e-5,
                min_step_spacing=1e-4, dir_setup=1e-6, dir_hold=1e-6))
            put("/needle/driver_events", t, T["std_msgs/msg/String"](data=f"chunk {i // 25 - 1}"))
    DS, KV = T["diagnostic_msgs/msg/DiagnosticStatus"], T["diagnostic_msgs/msg/KeyValue"]
    put("/diagnostics", DURATION_S, T["diagnostic_msgs/msg/DiagnosticArray"](
        header=header(DURATION_S), status=[DS(level=0, name="driver", message="ok", hardware_id="sim", values=[KV(key="lost", value="7")])]))
    UUID = T["unique_identifier_msgs/msg/UUID"]
    fb = T["needle_interfaces/action/Insert_Feedback"](
        tip=Pose(position=Point(x=0.22, y=0.003, z=0.0), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)),
        distance_to_target=5e-4, phase="done", progress=1.0)
    put("/needle/insert/_action/feedback", DURATION_S, T["needle_interfaces/action/Insert_FeedbackMessage"](
        goal_id=UUID(uuid=np.arange(16, dtype=np.uint8)), feedback=fb))
    GS, GI = T["action_msgs/msg/GoalStatus"], T["action_msgs/msg/GoalInfo"]
    put("/needle/insert/_action/status", DURATION_S, T["action_msgs/msg/GoalStatusArray"](status_list=[
        GS(goal_info=GI(goal_id=UUID(uuid=np.arange(16, dtype=np.uint8)), stamp=stamp(0.0)), status=4)]))
    stats = rec.close()
    assert stats.complete
    return path


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for make in (synthetic_run,):
        path = make(OUT / make.__name__)
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f"{path.relative_to(ROOT)}: {size / 1024:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
