"""E-stop under load: while an insertion runs and a flooder publishes 150
invalid trajectories per second on /needle/joint_trajectory (out-of-limit and
malformed, seeded; tests/faults/peers/trajectory_flooder.py; started before
the insertion, at a rate that still lets the planner's trajectory through),
/needle/estop stops the pulses within one chunk (the driver's
``chunk_duration_s``, 50 ms) of the call. Then a second flooder adds 100 plausible trajectories per second
(rest-to-rest moves from where the needle is, which an unlatched driver
accepts): the latch holds, for 1.5 s nothing is accepted or emitted and the
refusals name the latch; after /needle/reset a trajectory is accepted and
moves the needle again. The first flood is invalid-only so that the insertion
is still moving when the e-stop comes (checked: steps are queued past the
moment of the call).
"""

from __future__ import annotations

import json
import os
import time
from typing import Callable

import pytest

from needle_cli.launcher import DRIVER_REALTIME_PRIORITY
from needle_core.realtime import middleware_priority, thread_policies
from rig_harness import TARGET_XY_M, Rig, peer_spec, wait_for

CHUNK_S = 0.05   # the driver's default chunk_duration_s
HOLD_S = 1.5


def _flood_counts(rig: Rig) -> dict[str, int]:
    """Messages sent so far by each flooder (its latest report)."""
    latest: dict[str, int] = {}
    for _, m in rig.flood_stats.snapshot():  # type: ignore[attr-defined]
        d = json.loads(m.data)
        name = d.pop("node")
        latest[name] = sum(d.values())
    return latest


@pytest.mark.timeout(150)
def test_estop_under_flood_stops_within_one_chunk_and_latches(make_rig: Callable[..., Rig]) -> None:
    from std_msgs.msg import String

    from rig_harness import Tap

    rig = make_rig().start()
    # The driver as the launcher starts it: on SCHED_FIFO above the rest (needle_cli.launcher's
    # DRIVER_REALTIME_PRIORITY). On normal scheduling this bound failed in 4 of 20 runs
    # (docs/reliability.md); where the machine refuses SCHED_FIFO the driver says so in its log.
    policies = set(thread_policies(rig.pid("driver")).values())
    assert policies == {(os.SCHED_FIFO, DRIVER_REALTIME_PRIORITY),
                        (os.SCHED_FIFO, middleware_priority(DRIVER_REALTIME_PRIORITY))} or (
        policies == {(os.SCHED_OTHER, 0)} and "not applied" in rig.log("driver")), policies
    # The e-stop is a client already connected when it is needed (an operator's console), so
    # its discovery is not part of the time measured; see Rig.trigger_client.
    rig.trigger_client("/needle/estop")
    rig.flood_stats = Tap(rig.node, String, "/fault/flood_stats", reliable=True)  # type: ignore[attr-defined]
    rig.add(peer_spec("fault_trajectory_flooder", "trajectory_flooder.py", "--rate-hz", "150", "--seed", "11",
                      "--plausible", "0"))
    wait_for(lambda: sum(_flood_counts(rig).values()) >= 50, timeout_s=10.0, what="the flood under way")
    run = rig.insert(TARGET_XY_M, duration_s=4.0, closed_loop=True)
    assert run.accepted
    rig.wait_moving(run, min_steps=300)

    queued = rig.ledger.steps_after(time.time())
    ok, message, t_estop = rig.trigger("/needle/estop")
    assert ok, f"/needle/estop refused: {message}"
    assert queued > 0, "precondition: the needle was not moving when the e-stop was called (no step queued)"
    rig.add(peer_spec("fault_trajectory_flooder_b", "trajectory_flooder.py", "--rate-hz", "100", "--seed", "12",
                      "--plausible", "1", "--name", "fault_trajectory_flooder_b"))
    wait_for(lambda: _flood_counts(rig).get("fault_trajectory_flooder_b", 0) >= 20, timeout_s=10.0,
             what="the plausible flood under way")

    # the latch holds through HOLD_S of both floods (and whatever the planner does meanwhile)
    sent_at_hold = _flood_counts(rig)
    t_hold_end = time.time() + HOLD_S
    wait_for(lambda: time.time() > t_hold_end, timeout_s=HOLD_S + 1.0, what="the hold window")
    sent_after = _flood_counts(rig)
    late_s = rig.ledger.last_step_s() - t_estop
    aborts = [at - t_estop for at, _, t_wall in rig.ledger.abort_list() if t_wall >= t_estop]
    print(f"e-stop under flood: last step {late_s * 1000:.1f} ms after the call; abort stamped "
          f"{[round(a * 1000, 1) for a in aborts]} ms after it")
    assert late_s <= CHUNK_S, (
        f"driver: a step is due {late_s * 1000:.1f} ms after /needle/estop was called under a "
        f"{sum(sent_after.values()) - sum(sent_at_hold.values())}-message flood (bound one chunk, {CHUNK_S * 1000:.0f} ms); "
        f"the abort took effect {[round(a * 1000, 1) for a in aborts]} ms after the call"
    )
    flooded = sum(sent_after.values()) - sum(sent_at_hold.values())
    plausible = sent_after.get("fault_trajectory_flooder_b", 0) - sent_at_hold.get("fault_trajectory_flooder_b", 0)
    # 250 msg/s nominal; a flooder on a busy 2-core host sends fewer, and 200 in the window is still a flood.
    assert flooded >= 200 and plausible >= 80, (
        f"the flooders sent only {flooded} trajectories ({plausible} plausible) during the hold window")
    events = rig.events(t_estop + 0.01)
    refused = [e for e in events if "e-stop latched" in e]
    accepted = [e for e in events if e.startswith("accepted")]
    assert not accepted, f"driver: accepted a trajectory while latched: {accepted[:3]}"
    assert refused, f"driver: no trajectory refused with the latch named during the flood; events: {events[:5]}"

    # reset: the latch clears, the next trajectory moves the needle
    rig.stop_node("fault_trajectory_flooder")
    rig.stop_node("fault_trajectory_flooder_b")
    run.wait(timeout_s=15.0)  # the goal has ended one way or another; its outcome is the planner's concern
    rig.wait_still(quiet_s=0.3, timeout_s=5.0)
    ok, message, t_reset = rig.trigger("/needle/reset")
    assert ok, f"/needle/reset refused: {message}"
    q = rig.commanded_q()
    rig.publish_trajectory([(q, 0.0), ([q[0] + 0.002, q[1], q[2]], 0.5)])
    wait_for(lambda: any(e.startswith("accepted") for e in rig.events(t_reset)), timeout_s=5.0,
             what="a trajectory accepted after reset")
    wait_for(lambda: rig.ledger.steps_after(t_reset) > 0, timeout_s=5.0, what="steps after reset")
