"""A node restarted: the graph recovers and the next insertion succeeds.

One bring-up: a baseline closed-loop insertion, then for each node in turn
(planner, tissue_sim, hardware_sim, driver) kill -9 it with the needle back at
zero, start it again exactly as the launcher did (same spec; the driver is
configured and activated again) and run the next insertion, which must
succeed. After every insertion the needle is driven back to zero by one
trajectory sent straight to the driver, and the motors' commanded and executed
steps must agree at rest (a restarted node must not leave the two counts apart).
All nodes are tried even if one fails; the failure lists each.
"""

from __future__ import annotations

from typing import Callable

import pytest

from rig_harness import TARGET_XY_M, Rig, wait_for

ORDER = ("planner", "tissue_sim", "hardware_sim", "driver")


def _steps_agree(rig: Rig) -> str:
    wait_for(lambda: rig.commanded_positions() is not None, timeout_s=5.0, what="/needle/motor_states")
    cmd, exe = rig.commanded_positions(), rig.executed_positions()
    assert cmd is not None and exe is not None
    bad = {m: (cmd[m], exe[m]) for m in ("stage", "swim") if cmd[m] != exe[m]}
    return "" if not bad else f"commanded vs executed steps differ at rest: {bad}"


def _insert_ok(rig: Rig) -> str:
    try:
        run = rig.insert(TARGET_XY_M, duration_s=3.0, closed_loop=True)
        if not run.accepted:
            return "goal not accepted"
        res = run.wait(timeout_s=20.0)
    except TimeoutError as exc:  # the finding for this node: kept, and the other nodes still tried
        return f"insertion: {exc}"
    if not res.success:
        return f"insertion failed: {res.message}"
    return ""


@pytest.mark.timeout(280)
def test_each_node_restarted_then_next_insertion_succeeds(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig().start()
    problems: dict[str, str] = {}
    baseline = _insert_ok(rig)
    rig.retract()
    baseline = "; ".join(t for t in (baseline, _steps_agree(rig)) if t)
    if baseline:
        problems["baseline (no restart)"] = baseline
    for name in ORDER:
        rig.wait_still(quiet_s=0.3)
        rig.kill(name)
        wait_for(lambda: not rig.running(name).alive(), timeout_s=5.0, what=f"{name} dead")
        try:
            rig.restart(name)
        except Exception as exc:  # the restart itself failing is the finding; the graph is incomplete after it
            problems[name] = f"restart failed: {type(exc).__name__}: {exc}"
            break
        outcome = _insert_ok(rig)
        try:
            rig.retract()
            drift = _steps_agree(rig)
        except (AssertionError, TimeoutError) as exc:
            drift = f"return to zero: {exc}"
        text = "; ".join(t for t in (outcome, drift) if t)
        if text:
            problems[name] = text
    dead = [n for n, ok in rig.alive().items() if not ok]
    if dead:
        problems["at the end"] = f"not running: {dead}"
    print(f"restarts: {problems or 'all recovered'}")
    assert not problems, "after a restart: " + " | ".join(f"{k}: {v}" for k, v in problems.items())
