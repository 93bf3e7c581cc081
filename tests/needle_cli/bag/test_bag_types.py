"""The typestore knows the rig's types with the hashes rosidl computed at build time."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from needle_cli.bag.types import TOPIC_TYPES, definition, interface_dirs, typestore

SHARE = Path(sys.prefix) / "share" / "needle_interfaces"


def _rosidl_hashes() -> dict[str, str]:
    # rosidl writes the RIHS01 hash of every type into <share>/<pkg>/{msg,action}/*.json at build time.
    out: dict[str, str] = {}
    for path in list((SHARE / "msg").glob("*.json")) + list((SHARE / "action").glob("*.json")):
        for entry in json.loads(path.read_text())["type_hashes"]:
            out[entry["type_name"]] = entry["hash_string"]
    return out


@pytest.mark.parametrize("name", [
    "needle_interfaces/msg/StepPulseTrain",
    "needle_interfaces/msg/TissueState",
    "needle_interfaces/msg/StageLoad",
    "needle_interfaces/action/Insert_Feedback",
    "needle_interfaces/action/Insert_FeedbackMessage",
])
def test_hash_matches_the_one_rosidl_generated(name: str) -> None:
    hashes = _rosidl_hashes()
    assert typestore().hash_rihs01(name) == hashes[name]
    assert definition(name)[1] == hashes[name]


def test_every_rig_topic_type_is_known() -> None:
    store = typestore()
    assert all(t in store.fielddefs for t in TOPIC_TYPES.values())
    assert interface_dirs()[0].name == "needle_interfaces"


def test_tissue_state_round_trips_through_cdr_with_nan() -> None:
    store = typestore()
    T = store.types
    msg = T["needle_interfaces/msg/TissueState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=3, nanosec=7), frame_id="w"),
        phase="punctured", layer="capsule", layer_index=1, depth=0.01, inserted_length=0.02,
        stiffness_force=1.5, cutting_force=0.25, friction_force=0.125, axial_force=1.875, lateral_force=-0.5,
        tip_deflection=1e-4, bending_energy=2e-3, puncture_time=math.nan)
    back = store.deserialize_cdr(store.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)
    assert back.phase == "punctured" and back.axial_force == 1.875 and math.isnan(back.puncture_time)


def test_action_feedback_definition_names_its_nested_type_in_msg_form() -> None:
    text, _ = definition("needle_interfaces/action/Insert_FeedbackMessage")
    assert text.splitlines()[:2] == ["unique_identifier_msgs/UUID goal_id", "needle_interfaces/Insert_Feedback feedback"]
    assert "MSG: needle_interfaces/Insert_Feedback" in text and "float64 distance_to_target" in text
    store = typestore()
    T = store.types
    fb = T["needle_interfaces/action/Insert_FeedbackMessage"](
        goal_id=T["unique_identifier_msgs/msg/UUID"](uuid=np.arange(16, dtype=np.uint8)),
        feedback=T["needle_interfaces/action/Insert_Feedback"](
            tip=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0),
                                           orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            distance_to_target=0.5, phase="done", progress=1.0))
    back = store.deserialize_cdr(store.serialize_cdr(fb, fb.__msgtype__), fb.__msgtype__)
    assert back.feedback.phase == "done" and list(back.goal_id.uuid) == list(range(16))
