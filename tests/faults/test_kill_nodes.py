"""kill -9 of each node of the rig's graph during a closed-loop insertion.

What each case proves (docs/reliability.md):

- planner killed: the driver's watchdog stops the pulses within 50 ms of
  losing its trajectory source. Measured from the kill to the last step the
  hardware is still told to emit (the ``/needle/step_pulses`` chunks as cut by
  ``/needle/step_abort``), so a watchdog that trips but leaves 100 ms of
  queued steps also fails.
- driver, hardware_sim or tissue_sim killed: the planner aborts the goal with
  a reason within its own staleness budget (its ``stale_pose_timeout_s`` +
  ``max_hold_s`` + 0.25 s, read from the live planner: 2.75 s by default), and
  the motion is held: no step is due later than ``stale_pose_timeout_s`` + 1 s
  after the kill (detection, then a stop within the acceleration limit), nor
  after the abort plus the driver's queue-ahead (lead_s, 0.1 s) and 50 ms.
- every case: ``Launcher.monitor()`` (what ``needle up`` runs) returns 1 and
  names the node that died; ``needle up`` itself exits non-zero naming it.
"""

from __future__ import annotations

import inspect
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Callable

import psutil
import pytest

from rig_harness import TARGET_XY_M, Rig, planner_param, ros_env, wait_for

from needle_cli.launcher import graph_spec

_LAUNCH_LEASE_S = float(inspect.signature(graph_spec).parameters["source_lease_s"].default)

INSERT_S = 4.0
WATCHDOG_BOUND_S = 0.05
LEAD_S = 0.1  # the driver's default lead_s: steps are queued this far ahead


def _start_insertion(rig: Rig) -> Any:
    run = rig.insert(TARGET_XY_M, duration_s=INSERT_S, closed_loop=True)
    assert run.accepted, "the planner refused a reachable target"
    rig.wait_moving(run, min_steps=500)  # 5 mm of a 35 mm insertion: well under way, far from its end
    return run


@pytest.mark.timeout(120)
def test_planner_killed_driver_watchdog_stops_pulses(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig().start()
    rig.start_monitor()
    _start_insertion(rig)
    t_kill = rig.kill("planner")

    # the launcher names the dead node and returns non-zero
    assert rig.wait_monitor(timeout_s=5.0) == 1
    assert any("node planner died" in line for line in rig.lines), rig.lines[-5:]

    # wait until the hardware is at rest (or the trajectory would have ended)
    rig.wait_still(quiet_s=0.5, timeout_s=INSERT_S + 5.0)
    late_s = rig.ledger.last_step_s() - t_kill
    chunk_late_s = rig.ledger.last_chunk_start_s() - t_kill
    events = [e for e in rig.events(t_kill) if "watchdog" in e]
    print(f"planner killed: last step {late_s * 1000:.1f} ms, last chunk start {chunk_late_s * 1000:.1f} ms "
          f"after the kill; watchdog events: {events}")
    assert late_s <= WATCHDOG_BOUND_S, (
        f"driver: pulses went on {late_s * 1000:.0f} ms after its trajectory source (planner) was killed "
        f"(last chunk started {chunk_late_s * 1000:.0f} ms after the kill; bound {WATCHDOG_BOUND_S * 1000:.0f} ms); "
        f"watchdog events after the kill: {events or 'none'}"
    )


def _planner_abort_case(make_rig: Callable[..., Rig], victim: str) -> None:
    rig = make_rig().start()
    stale_s = float(planner_param(rig, "stale_pose_timeout_s", 0.5))
    bound_s = stale_s + float(planner_param(rig, "max_hold_s", 2.0)) + 0.25
    rig.start_monitor()
    run = _start_insertion(rig)
    t_kill = rig.kill(victim)
    assert rig.wait_monitor(timeout_s=5.0) == 1
    assert any(f"node {victim} died" in line for line in rig.lines), rig.lines[-5:]

    res = run.wait(timeout_s=INSERT_S + 10.0)
    took_s = run.t_result - t_kill
    print(f"{victim} killed: goal ended {took_s:.2f} s later (bound {bound_s:.2f} s): {res.message!r}")
    assert not res.success, f"planner: goal reported success after {victim} was killed: {res.message!r}"
    assert res.message.strip(), f"planner: goal ended without a reason after {victim} was killed"
    assert took_s <= bound_s, (
        f"planner: took {took_s:.2f} s after {victim} was killed to end the goal (bound: stale_pose_timeout_s + "
        f"max_hold_s + 0.25 s = {bound_s:.2f} s); message {res.message!r}"
    )
    if victim != "driver":
        # the driver is alive: the planner must have held the motion, then stopped it
        wait_for(lambda: time.time() > run.t_result + LEAD_S + 0.3, timeout_s=5.0, what="the queue to drain")
        held_s = rig.ledger.last_step_s() - t_kill
        print(f"{victim} killed: last step {held_s:.2f} s after the kill")
        assert held_s <= stale_s + 1.0, (
            f"planner: steps still due {held_s:.2f} s after {victim} was killed (bound stale_pose_timeout_s + 1 s "
            f"= {stale_s + 1.0:.2f} s): the motion was not held; driver rejections after the kill: "
            f"{[e for e in rig.events(t_kill) if e.startswith('rejected')][:2]}"
        )
        late_s = rig.ledger.last_step_s() - run.t_result
        assert late_s <= LEAD_S + 0.05, (
            f"planner: aborted the goal ({res.message!r}) but steps are still due {late_s:.3f} s later "
            f"(bound lead_s + 50 ms = {LEAD_S + 0.05:.2f} s): the driver was not stopped"
        )


@pytest.mark.timeout(120)
def test_planner_frozen_the_driver_holds_and_the_insertion_resumes(make_rig: Callable[..., Rig]) -> None:
    """A planner that stops answering for 0.3 s (SIGSTOP: what a starved process looks like to
    DDS) loses its liveliness lease: the driver stops the pulses as for a dead one, and the
    planner, running again, re-plans from rest and still reaches the target."""
    rig = make_rig().start()
    run = _start_insertion(rig)
    t_stop = rig.kill("planner", signal.SIGSTOP)
    try:
        wait_for(lambda: any("watchdog" in e for e in rig.events(t_stop)), timeout_s=1.0,
                 what="the driver's watchdog event for the frozen planner", interval_s=0.005)
        wait_for(lambda: time.time() >= t_stop + 0.3, timeout_s=2.0, what="the end of the 0.3 s freeze",
                 interval_s=0.005)
    finally:
        rig.kill("planner", signal.SIGCONT)
    # the motors hold through the freeze: no step due from the lease the driver requests (the
    # launcher's source_lease_s) + the driver's 20 ms abort margin + 30 ms after it began, to its end
    hold_from_s = _LAUNCH_LEASE_S + 0.02 + 0.03
    during = [t for t, _, _ in rig.ledger.effective_steps() if t_stop + hold_from_s < t < t_stop + 0.3]
    assert not during, (
        f"driver: {len(during)} steps due while the planner was frozen, the last "
        f"{(during[-1] - t_stop) * 1000:.0f} ms after the freeze; watchdog events: "
        f"{[e for e in rig.events(t_stop) if 'watchdog' in e]}")
    try:
        res = run.wait(timeout_s=INSERT_S + 15.0)
    except TimeoutError:
        print("PLANNER LOG", rig.log("planner")[-4000:])
        print("EVENTS", "\n".join(e[:200] for e in rig.events(t_stop)[:12] + rig.events(t_stop)[-12:]))
        raise
    print(f"planner frozen 0.3 s: {res.message!r}")
    assert res.success, f"planner: the insertion did not recover from a 0.3 s freeze: {res.message!r}"
    assert "re-planned from rest after" in res.message, res.message
    assert all(rig.alive().values()), rig.alive()


@pytest.mark.timeout(120)
def test_driver_killed_planner_aborts(make_rig: Callable[..., Rig]) -> None:
    _planner_abort_case(make_rig, "driver")


@pytest.mark.timeout(120)
def test_hardware_sim_killed_planner_aborts(make_rig: Callable[..., Rig]) -> None:
    _planner_abort_case(make_rig, "hardware_sim")


@pytest.mark.timeout(120)
def test_tissue_sim_killed_planner_aborts(make_rig: Callable[..., Rig]) -> None:
    _planner_abort_case(make_rig, "tissue_sim")


@pytest.mark.timeout(120)
def test_needle_up_exits_nonzero_naming_the_dead_node(ros_graph: Any, tmp_path: Path) -> None:
    """``needle up`` (the operator's command) exits non-zero and names the node that was killed,
    and leaves no process behind."""
    from rig_harness import VENV

    log_dir = tmp_path / "up_logs"
    out_path = tmp_path / "needle_up.out"
    with open(out_path, "wb") as out:
        up = subprocess.Popen([str(VENV / "bin" / "needle"), "up", "--log-dir", str(log_dir)],
                              env=ros_env(ros_graph.domain_id), stdout=out, stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        wait_for(lambda: "graph ready" in out_path.read_text(errors="replace") or up.poll() is not None,
                 timeout_s=60.0, what="needle up: graph ready", interval_s=0.1)
        assert up.poll() is None, out_path.read_text(errors="replace")
        children = psutil.Process(up.pid).children(recursive=True)
        victim = [c for c in children if any("tissue_sim" in a for a in c.cmdline())]
        assert victim, f"no tissue_sim among the children of needle up: {[c.cmdline()[:2] for c in children]}"
        os.kill(victim[0].pid, signal.SIGKILL)
        code = up.wait(timeout=20.0)
        text = out_path.read_text(errors="replace")
        assert code != 0, f"needle up exited 0 after tissue_sim was killed:\n{text}"
        assert "tissue_sim died" in text, text
        gone, alive = psutil.wait_procs(children, timeout=10.0)
        assert not alive, f"processes left after needle up exited: {[p.pid for p in alive]}"
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
