"""The clock jumping backwards or stalling, on a graph run with ``use_sim_time:=true``.

Every node of the rig is started with ``use_sim_time:=true`` and a test
/clock publisher (tests/faults/peers/sim_clock.py, 1 kHz, sim time = wall
rate) drives them. During a closed-loop insertion the clock is made to

- jump 0.5 s backwards: the driver and the planner must report it (a driver
  event, a /diagnostics status at WARN or worse, or a log line, mentioning the
  clock / the jump, within 1 s wall) and the motion must be held (no executed
  step from 0.3 s to 2.5 s wall after the jump). A node that follows the clock
  blindly waits out the 0.5 s and carries on, which fails this.
- stall (no /clock for 1.5 s wall): the driver and the planner must report it
  within 1 s wall. A node whose only sense of time is the stalled clock
  cannot, which fails this.

The failure message says, for each node, what it reported (or that it said
nothing) and what the motors did.
"""

from __future__ import annotations

import json
import re
import time
from typing import Any, Callable

import pytest
from needle_cli.launcher import graph_spec
from std_msgs.msg import String

from rig_harness import TARGET_XY_M, Rig, Tap, peer_spec, wait_for, with_params

CLOCK_WORDS = re.compile(r"\bclock\b|/clock|time jump|jumped|backwards|went back|sim time", re.IGNORECASE)
_LOG_LINE = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[([^\]]+)\]: (.*)$")
REPORT_WITHIN_S = 1.0


def _sim_rig(make_rig: Callable[..., Rig]) -> Rig:
    specs = [peer_spec("fault_sim_clock", "sim_clock.py", "--start", "1000", "--rate-hz", "1000")]
    specs += [with_params(s, use_sim_time=True) for s in graph_spec(profile="prototype", backend="sim")]
    rig = make_rig(specs=specs)
    rig.clock_events = Tap(rig.node, String, "/fault/clock_events", reliable=True)  # type: ignore[attr-defined]
    rig.clock_cmd = rig.node.create_publisher(String, "/fault/clock_command", 10)  # type: ignore[attr-defined]
    return rig.start()


def _command(rig: Rig, text: str) -> float:
    """Send a clock command; the wall time at which the clock obeyed."""
    events = rig.clock_events  # type: ignore[attr-defined]
    n = events.count
    wait_for(lambda: rig.clock_cmd.get_subscription_count() > 0, timeout_s=5.0, what="the clock peer")  # type: ignore[attr-defined]
    rig.clock_cmd.publish(String(data=text))  # type: ignore[attr-defined]
    wait_for(lambda: events.count > n, timeout_s=5.0, what=f"the clock to obey {text!r}")
    return float(json.loads(events.last().data)["wall"])


def _level(st: Any) -> int:
    return st.level if isinstance(st.level, int) else int.from_bytes(bytes(st.level), "little")


def reports(rig: Rig, node: str, since_wall: float, run: Any) -> list[tuple[float, str]]:
    """(wall time, text) of everything ``node`` said about the clock after ``since_wall``."""
    found: list[tuple[float, str]] = []
    if node == "driver":
        found += [(t, f"driver_events: {m.data}") for t, m in rig.taps["/needle/driver_events"].since(since_wall)
                  if CLOCK_WORDS.search(m.data)]
    if node == "planner":
        for t, fb in run.feedback:
            if t >= since_wall and fb.phase == "holding":
                found.append((t, "feedback phase holding"))
        if run.done() and run.t_result >= since_wall and CLOCK_WORDS.search(run.result().message):
            found.append((run.t_result, f"result: {run.result().message}"))
    for t, arr in rig.taps["/diagnostics"].since(since_wall):
        for st in arr.status:
            if node in st.name and _level(st) >= 1 and CLOCK_WORDS.search(st.message + " " + " ".join(
                    f"{kv.key}={kv.value}" for kv in st.values)):
                found.append((t, f"/diagnostics [{st.name}] {st.message}"))
    for line in rig.log(node).splitlines():
        m = _LOG_LINE.match(line)
        if m and float(m.group(2)) >= since_wall and CLOCK_WORDS.search(m.group(4)):
            found.append((float(m.group(2)), f"log [{m.group(1)}] {m.group(4)}"))
    return sorted(found)


def _verdicts(rig: Rig, t0: float, run: Any) -> dict[str, str]:
    out = {}
    for node in ("driver", "planner", "hardware_sim", "tissue_sim"):
        said = [(t, text) for t, text in reports(rig, node, t0, run) if t <= t0 + REPORT_WITHIN_S]
        out[node] = f"reported after {said[0][0] - t0:.2f} s: {said[0][1][:160]}" if said else "said nothing"
    return out


@pytest.mark.timeout(150)
def test_clock_jumps_backwards_is_reported_and_motion_held(make_rig: Callable[..., Rig]) -> None:
    rig = _sim_rig(make_rig)
    run = rig.insert(TARGET_XY_M, duration_s=4.0, closed_loop=True)
    assert run.accepted
    rig.wait_moving(run)
    t_jump = _command(rig, "jump -0.5")
    wait_for(lambda: time.time() > t_jump + 2.5, timeout_s=4.0, what="the observation window")
    window = [(t, tuple(m.position)) for t, m in rig.taps["/needle/motor_states_executed"].since(t_jump + 0.3)
              if t <= t_jump + 2.5]
    moved = len({p for _, p in window}) > 1
    steps = f"executed steps {window[0][1]} -> {window[-1][1]}" if window else "no executed state published"
    verdict = _verdicts(rig, t_jump, run)
    print(f"clock jumped back 0.5 s: {verdict}; motion {'went on' if moved else 'held'} ({steps})")
    failures = [f"{n}: {v}" for n, v in verdict.items() if n in ("driver", "planner") and v == "said nothing"]
    if moved:
        failures.append(f"motion not held after the jump: {steps} between 0.3 s and 2.5 s after it")
    assert not failures, "clock 0.5 s backwards: " + "; ".join(failures) + f" | all nodes: {verdict}"


@pytest.mark.timeout(150)
def test_clock_stall_is_reported(make_rig: Callable[..., Rig]) -> None:
    rig = _sim_rig(make_rig)
    run = rig.insert(TARGET_XY_M, duration_s=4.0, closed_loop=True)
    assert run.accepted
    rig.wait_moving(run)
    t_stall = _command(rig, "stall 1.5")
    wait_for(lambda: time.time() > t_stall + 2.0, timeout_s=4.0, what="the stall and a little after")
    verdict = _verdicts(rig, t_stall, run)
    print(f"clock stalled 1.5 s: {verdict}")
    failures = [f"{n}: {v}" for n, v in verdict.items() if n in ("driver", "planner") and v == "said nothing"]
    assert not failures, ("clock stalled 1.5 s: " + "; ".join(failures)
                          + f" within {REPORT_WITHIN_S} s | all nodes: {verdict}")
    assert all(rig.alive().values()), rig.alive()
