"""The rig's message types in a rosbags typestore, without a ROS installation.

The stock Kilted store knows every standard message the graph uses
(``trajectory_msgs``, ``sensor_msgs``, ``geometry_msgs``, ``diagnostic_msgs``,
``rosgraph_msgs``, ``action_msgs``); the rig's own ``needle_interfaces``
messages are parsed from their ``.msg`` text, as is the ``Insert`` action's
feedback message (the type of ``/needle/insert/_action/feedback``), which
rosidl generates from ``Insert.action``.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = ["TOPIC_TYPES", "interface_dirs", "typestore", "definition", "msgtype_of", "ACTION_FEEDBACK_TYPE", "ACTION_STATUS_TYPE"]

ACTION_FEEDBACK_TYPE = "needle_interfaces/action/Insert_FeedbackMessage"
ACTION_STATUS_TYPE = "action_msgs/msg/GoalStatusArray"

# The graph's topics and their types (what `needle record` expects to see).
TOPIC_TYPES: dict[str, str] = {
    "/needle/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "/needle/step_pulses": "needle_interfaces/msg/StepPulseTrain",
    "/needle/step_abort": "std_msgs/msg/Header",
    "/needle/step_abort_done": "sensor_msgs/msg/JointState",
    "/needle/joint_states": "sensor_msgs/msg/JointState",
    "/needle/motor_states": "sensor_msgs/msg/JointState",
    "/needle/motor_states_executed": "sensor_msgs/msg/JointState",
    "/needle/tip_pose": "geometry_msgs/msg/PoseStamped",
    "/needle/tip_wrench": "geometry_msgs/msg/WrenchStamped",
    "/needle/tissue_state": "needle_interfaces/msg/TissueState",
    "/needle/stage_load": "needle_interfaces/msg/StageLoad",
    "/needle/driver_events": "std_msgs/msg/String",
    "/needle/insert/_action/feedback": ACTION_FEEDBACK_TYPE,
    "/needle/insert/_action/status": ACTION_STATUS_TYPE,
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}

_ROOT = Path(__file__).resolve().parents[3]


def interface_dirs() -> list[Path]:
    """Directories that may hold ``needle_interfaces`` (``msg/``, ``action/``), best first.

    The source tree comes first (it is what the workspace was built from), then
    the installed share directories of the running prefix and of every
    ``AMENT_PREFIX_PATH`` entry.
    """
    candidates = [_ROOT / "needle_interfaces", Path(sys.prefix) / "share" / "needle_interfaces"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "needle_interfaces")
    return [c for c in candidates if (c / "msg").is_dir()]


def _action_feedback_types(action_text: str, *, kind: str = "action") -> dict[str, Any]:
    # An .action file is goal --- result --- feedback; rosidl wraps the feedback
    # with the goal id into <Action>_FeedbackMessage, the type on the wire.
    parts = action_text.split("\n---\n")
    if len(parts) != 3:
        raise ValueError("Insert.action: expected goal, result and feedback separated by '---'")
    feedback = parts[2]
    types: dict[str, Any] = {}
    types.update(get_types_from_msg(feedback, f"needle_interfaces/{kind}/Insert_Feedback"))
    types.update(
        get_types_from_msg(
            f"unique_identifier_msgs/UUID goal_id\nneedle_interfaces/{kind}/Insert_Feedback feedback\n",
            f"needle_interfaces/{kind}/Insert_FeedbackMessage",
        )
    )
    return types


@functools.lru_cache(maxsize=1)
def _alias_store() -> Any:
    # rosbags writes message definitions only for pkg/msg/Name types; the same
    # structure registered under msg/ names gives the definition text of the
    # action feedback (its nested type is then spelled needle_interfaces/Insert_Feedback).
    store = get_typestore(Stores.ROS2_KILTED)
    action = interface_dirs()[0] / "action" / "Insert.action"
    store.register(_action_feedback_types(action.read_text(), kind="msg"))
    return store


def definition(msgtype: str) -> tuple[str, str]:
    """(message definition text, RIHS01 hash) of ``msgtype`` for a bag's connection.

    The hash is always that of the true type (it matches what rosidl computes);
    for an action type the text comes from its msg/ alias (see ``_alias_store``).
    """
    store = typestore()
    rihs01 = store.hash_rihs01(msgtype)
    if "/action/" in msgtype:
        alias = msgtype.replace("/action/", "/msg/")
        return _alias_store().generate_msgdef(alias, ros_version=2)[0], rihs01
    return store.generate_msgdef(msgtype, ros_version=2)[0], rihs01


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """The Kilted typestore with ``needle_interfaces`` registered.

    Raises
    ------
    FileNotFoundError
        No ``needle_interfaces/msg`` directory was found.
    """
    dirs = interface_dirs()
    if not dirs:
        raise FileNotFoundError("needle_interfaces/msg not found in the source tree or under <prefix>/share")
    base = dirs[0]
    store = get_typestore(Stores.ROS2_KILTED)
    types: dict[str, Any] = {}
    for path in sorted((base / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"needle_interfaces/msg/{path.stem}"))
    action = base / "action" / "Insert.action"
    if action.is_file():
        types.update(_action_feedback_types(action.read_text()))
    store.register(types)
    return store


def msgtype_of(topic: str) -> str | None:
    """The rig's type for ``topic``, or None for a topic the rig does not define."""
    return TOPIC_TYPES.get(topic)
