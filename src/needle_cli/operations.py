"""The operator API that the graph verbs (and the demo) call: plan, insert,
e-stop, reset, status. Each function takes a :class:`RigClient` and returns
plain data; printing is the verbs' job."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from .rosclient import GraphError, Latest, RigClient, wait_until

GOAL_SETTLE_S = 1.0  # an Insert goal waits this long after the action server is first seen

__all__ = [
    "PlanOutcome",
    "InsertOutcome",
    "InsertProgress",
    "plan",
    "insert",
    "estop",
    "reset",
    "status",
    "diagnostics_values",
]


@dataclass(frozen=True)
class PlanOutcome:
    success: bool
    message: str
    joint_names: tuple[str, ...]
    n_points: int
    duration_s: float
    final_positions: tuple[float, ...]
    tip_end_xy_m: tuple[float, float]
    bending_energy_j: float


@dataclass(frozen=True)
class InsertProgress:
    phase: str
    progress: float
    distance_m: float
    tip_xy_m: tuple[float, float]
    axial_force_n: float


@dataclass(frozen=True)
class InsertOutcome:
    success: bool
    message: str
    final_tip_xy_m: tuple[float, float]
    error_m: float
    duration_s: float
    cancelled: bool
    feedback_count: int
    feedback: list[InsertProgress] = field(default_factory=list)


def _point(x: float, y: float) -> Any:
    from geometry_msgs.msg import Point

    return Point(x=float(x), y=float(y), z=0.0)


def plan(client: RigClient, *, target_xy_m: tuple[float, float], strategy: str, duration_s: float) -> PlanOutcome:
    """Call /needle/plan (``ros2 service call /needle/plan needle_interfaces/srv/PlanInsertion``)."""
    from needle_interfaces.srv import PlanInsertion

    req = PlanInsertion.Request(target=_point(*target_xy_m), duration=float(duration_s), strategy=strategy)
    resp = client.call(PlanInsertion, "/needle/plan", req, timeout_s=15.0)
    pts = resp.trajectory.points
    last = pts[-1] if pts else None
    dur = (last.time_from_start.sec + last.time_from_start.nanosec * 1e-9) if last else 0.0
    poses = resp.tip_path.poses
    tip_end = (poses[-1].position.x, poses[-1].position.y) if poses else (math.nan, math.nan)
    return PlanOutcome(
        success=bool(resp.success),
        message=str(resp.message),
        joint_names=tuple(resp.trajectory.joint_names),
        n_points=len(pts),
        duration_s=dur,
        final_positions=tuple(last.positions) if last else (),
        tip_end_xy_m=tip_end,
        bending_energy_j=float(resp.bending_energy),
    )


def insert(
    client: RigClient,
    *,
    target_xy_m: tuple[float, float],
    closed_loop: bool,
    duration_s: float,
    on_feedback: Callable[[InsertProgress], None] | None = None,
    cancel: threading.Event | None = None,
    timeout_s: float = 120.0,
) -> InsertOutcome:
    """Send an Insert goal (``ros2 action send_goal /needle/insert ...``) and follow it.

    Setting ``cancel`` cancels the goal; the function then waits for the
    planner's stop and returns its (cancelled) result.
    """
    from needle_interfaces.action import Insert

    from .rosclient import action_client

    tissue: Latest = client.latest("/needle/tissue_state")
    ac = action_client(client.node, Insert, "/needle/insert")
    wait_until(ac.server_is_ready, timeout_s=15.0, what="the /needle/insert action server")
    # This side sees the server first; a goal sent before the server has matched this new
    # client is dropped (and a goal is not idempotent, so it is not sent twice): settle first.
    settled = time.monotonic() + GOAL_SETTLE_S
    wait_until(lambda: time.monotonic() >= settled, timeout_s=GOAL_SETTLE_S + 1.0, what="the action match to settle")
    feedback: list[InsertProgress] = []

    def fb_cb(msg: Any) -> None:
        fb = msg.feedback
        force = float(tissue.msg.axial_force) if tissue.msg is not None else math.nan
        p = InsertProgress(
            phase=str(fb.phase),
            progress=float(fb.progress),
            distance_m=float(fb.distance_to_target),
            tip_xy_m=(float(fb.tip.position.x), float(fb.tip.position.y)),
            axial_force_n=force,
        )
        feedback.append(p)
        if on_feedback is not None:
            on_feedback(p)

    goal = Insert.Goal(target=_point(*target_xy_m), duration=float(duration_s), closed_loop=bool(closed_loop))
    send = ac.send_goal_async(goal, feedback_callback=fb_cb)
    try:
        wait_until(send.done, timeout_s=15.0, what="goal acceptance")
    except GraphError:
        # The answer may be what was lost, with the goal running: cancel every goal (a zero goal
        # id and stamp mean all of them), so nothing moves that this command no longer follows.
        from action_msgs.srv import CancelGoal

        client.call(CancelGoal, "/needle/insert/_action/cancel_goal", CancelGoal.Request(), timeout_s=5.0)
        raise GraphError("timed out after 15 s waiting for goal acceptance; every /needle/insert goal was "
                         "cancelled in case only the answer was lost") from None
    handle = send.result()
    if not handle.accepted:
        raise GraphError("the planner rejected the goal (see the planner's log or `needle status`)")
    result_future = handle.get_result_async()
    deadline = time.monotonic() + timeout_s
    cancelled = False
    gate = threading.Event()
    while not result_future.done():
        if cancel is not None and cancel.is_set() and not cancelled:
            cancelled = True
            handle.cancel_goal_async()
        if time.monotonic() > deadline:
            handle.cancel_goal_async()
            raise GraphError(f"insertion did not finish within {timeout_s:g} s; goal cancelled")
        gate.wait(0.02)
    res = result_future.result().result
    return InsertOutcome(
        success=bool(res.success),
        message=str(res.message),
        final_tip_xy_m=(float(res.final_tip.x), float(res.final_tip.y)),
        error_m=float(res.error),
        duration_s=float(res.duration),
        cancelled=cancelled,
        feedback_count=len(feedback),
        feedback=feedback,
    )


def estop(client: RigClient) -> tuple[bool, str]:
    """``ros2 service call /needle/estop std_srvs/srv/Trigger``"""
    return client.trigger("/needle/estop")


def reset(client: RigClient) -> tuple[bool, str]:
    """``ros2 service call /needle/reset std_srvs/srv/Trigger``"""
    return client.trigger("/needle/reset")


def diagnostics_values(msg: Any) -> dict[str, dict[str, str]]:
    """DiagnosticArray -> {status name: {key: value}} (plus level and message)."""
    out: dict[str, dict[str, str]] = {}
    for st in msg.status:
        vals = {kv.key: kv.value for kv in st.values}
        level = st.level if isinstance(st.level, int) else int.from_bytes(bytes(st.level), "little")
        vals["_level"] = str(level)
        vals["_message"] = str(st.message)
        out[str(st.name)] = vals
    return out


def status(client: RigClient, *, wait_s: float = 2.5) -> dict[str, Any]:
    """The nodes on the graph, the driver's lifecycle state, faults and steps lost."""
    diag: dict[str, dict[str, str]] = {}
    sub_latest = client.latest("/diagnostics")
    gate = threading.Event()
    deadline = time.monotonic() + wait_s
    # /diagnostics comes from several nodes: collect for a short window.
    seen: dict[str, dict[str, str]] = {}
    last_count = 0
    while time.monotonic() < deadline:
        if sub_latest.count != last_count and sub_latest.msg is not None:
            last_count = sub_latest.count
            seen.update(diagnostics_values(sub_latest.msg))
        gate.wait(0.02)
    diag = seen
    nodes = sorted(set(client.node_names()))
    try:
        driver_state = client.lifecycle_state("driver", timeout_s=2.0) if "driver" in nodes else "not running"
    except GraphError as exc:
        driver_state = f"unknown ({exc})"
    faults = {name: vals["_message"] for name, vals in diag.items() if vals.get("_level", "0") not in ("0",)}
    steps_lost = {name: vals[k] for name, vals in diag.items() for k in vals if "lost" in k}
    return {"nodes": nodes, "driver_state": driver_state, "faults": faults, "steps_lost": steps_lost, "diagnostics": diag}
