"""50 closed-loop insertions in one bring-up of the rig's graph.

After every insertion, and after every return to zero (one trajectory sent
straight to the driver), with the motors at rest:

- no drift: the steps commanded (/needle/motor_states, the driver's books)
  equal the steps executed (/needle/motor_states_executed, the simulated
  hardware), for both motors, and no step was lost (effort);
- every insertion succeeds (its outcome is listed otherwise).

Over the run: the resident memory of each node grows by less than 10 % from
after the warm-up (2 insertions) to the end (psutil), and after shutdown no
process started by the test is left (psutil children of this process).
"""

from __future__ import annotations

from typing import Callable

import psutil
import pytest

from rig_harness import TARGET_XY_M, Rig

N_INSERTIONS = 50
WARMUP = 2
RSS_GROWTH_BOUND = 0.10


def _drift(rig: Rig, when: str) -> str:
    rig.wait_still(quiet_s=0.3, timeout_s=15.0)
    cmd, exe = rig.commanded_positions(), rig.executed_positions()
    msg = rig.taps["/needle/motor_states_executed"].last()
    lost = dict(zip(msg.name, msg.effort)) if msg is not None and len(msg.effort) else {}
    assert cmd is not None and exe is not None
    bad = {m: (cmd[m], exe[m]) for m in ("stage", "swim") if cmd[m] != exe[m]}
    lost_bad = {m: v for m, v in lost.items() if v}
    if bad or lost_bad:
        return f"{when}: commanded vs executed {bad or 'equal'}, lost {lost_bad or 0}"
    return ""


@pytest.mark.timeout(1500)
def test_fifty_insertions_no_drift_no_leak(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig().start()
    pids = {n.spec.name: n.proc.pid for n in rig.launcher.nodes}
    failures: list[str] = []
    drifts: list[str] = []
    rss0: dict[str, float] = {}
    for k in range(N_INSERTIONS):
        run = rig.insert(TARGET_XY_M, duration_s=3.0, closed_loop=True)
        if not run.accepted:
            failures.append(f"#{k}: not accepted")
        else:
            res = run.wait(timeout_s=25.0)
            if not res.success:
                failures.append(f"#{k}: {res.message}")
        d = _drift(rig, f"#{k} after insertion")
        if d:
            drifts.append(d)
        rig.retract()
        d = _drift(rig, f"#{k} after return")
        if d:
            drifts.append(d)
        if k + 1 == WARMUP:
            rss0 = rig.rss()
    rss1 = rig.rss()
    growth = {n: (rss1[n] - rss0[n]) / rss0[n] for n in rss0 if n in rss1}
    print(f"soak: {N_INSERTIONS} insertions, {len(failures)} failed, {len(drifts)} drift reports; "
          f"RSS MB {({n: (round(rss0[n], 1), round(rss1[n], 1)) for n in rss0})}")
    alive = rig.alive()
    rig.close()

    me = psutil.Process()
    left = [p for p in me.children(recursive=True) if p.pid in pids.values()]
    _, still = psutil.wait_procs(left, timeout=5.0)
    problems = []
    if not all(alive.values()):
        problems.append(f"processes died during the soak: {[n for n, a in alive.items() if not a]}")
    if drifts:
        problems.append(f"drift x{len(drifts)}: {drifts[:3]}")
    big = {n: f"+{g:.1%}" for n, g in growth.items() if g >= RSS_GROWTH_BOUND}
    if big:
        problems.append(f"resident memory grew by 10 % or more: {big}")
    if still:
        problems.append(f"processes left after shutdown: {[p.pid for p in still]}")
    if failures:
        problems.append(f"insertions failed x{len(failures)}: {failures[:3]}")
    assert not problems, " | ".join(problems)
