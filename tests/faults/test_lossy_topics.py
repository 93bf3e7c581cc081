"""10 % loss on the state topics the closed loop feeds on.

hardware_sim is started with ``-r /needle/joint_states:=/needle/joint_states_raw``
and tissue_sim with ``-r /needle/tip_pose:=/needle/tip_pose_raw``; a seeded relay
(tests/faults/peers/lossy_relay.py, seed 7) forwards each to its usual name
and drops 10 % of the messages. A closed-loop insertion must then either reach
the target within the planner's ``goal_tolerance_m`` (checked against the last
tip pose measured, not only the planner's word), or hold and abort safely: a
reason, and no step due after the abort plus the driver's queue-ahead.
"""

from __future__ import annotations

import json
import math
import time
from typing import Callable

import pytest
from needle_cli.launcher import graph_spec
from std_msgs.msg import String

from rig_harness import TARGET_XY_M, Rig, Tap, peer_spec, planner_param, wait_for, with_remaps

DROP = 0.10
LEAD_S = 0.1


@pytest.mark.timeout(150)
def test_closed_loop_under_ten_percent_loss(make_rig: Callable[..., Rig]) -> None:
    relay = peer_spec(
        "fault_lossy_relay", "lossy_relay.py",
        "--topic", "/needle/tip_pose=geometry_msgs/msg/PoseStamped",
        "--topic", "/needle/joint_states=sensor_msgs/msg/JointState",
        "--drop", str(DROP), "--seed", "7",
    )
    specs = [relay]
    for spec in graph_spec(profile="prototype", backend="sim"):
        if spec.name == "hardware_sim":
            spec = with_remaps(spec, [("/needle/joint_states", "/needle/joint_states_raw")])
        elif spec.name == "tissue_sim":
            spec = with_remaps(spec, [("/needle/tip_pose", "/needle/tip_pose_raw")])
        specs.append(spec)
    rig = make_rig(specs=specs)
    stats = Tap(rig.node, String, "/fault/relay_stats", reliable=True)
    rig.start()
    tol_m = float(planner_param(rig, "goal_tolerance_m", 5e-4))

    run = rig.insert(TARGET_XY_M, duration_s=4.0, closed_loop=True)
    assert run.accepted
    res = run.wait(timeout_s=25.0)

    # the fault was really injected: about 10 % of each topic dropped
    counts = json.loads(stats.last().data)
    for topic, c in counts.items():
        assert c["received"] > 200, f"relay saw only {c['received']} messages on {topic}"
        dropped = 1.0 - c["forwarded"] / c["received"]
        assert 0.07 <= dropped <= 0.13, f"relay dropped {dropped:.1%} of {topic}, meant {DROP:.0%}"

    print(f"10 % loss: drops {counts}; outcome success={res.success} {res.message!r}")
    if res.success:
        wait_for(lambda: rig.taps["/needle/tip_pose"].count > 0, timeout_s=2.0, what="a tip pose")
        tip = rig.taps["/needle/tip_pose"].last().pose.position
        err_m = math.hypot(tip.x - TARGET_XY_M[0], tip.y - TARGET_XY_M[1])
        assert err_m <= tol_m, (
            f"planner: reported success ({res.message!r}) but the last measured tip is {err_m * 1000:.3f} mm "
            f"from the target (goal_tolerance_m {tol_m * 1000:.3f} mm)"
        )
        assert res.error <= tol_m
    else:
        assert res.message.strip(), "planner: the goal failed without a reason under 10 % loss"
        wait_for(lambda: time.time() > run.t_result + LEAD_S + 0.3, timeout_s=5.0, what="the queue to drain")
        late_s = rig.ledger.last_step_s() - run.t_result
        assert late_s <= LEAD_S + 0.05, (
            f"planner: gave up ({res.message!r}) but steps are still due {late_s:.3f} s later: not a safe abort"
        )
    assert all(rig.alive().values()), rig.alive()
