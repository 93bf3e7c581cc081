"""Fuzzing the live nodes of one bring-up with hypothesis (derandomized, bounded).

Four phases, each a stream of generated inputs sent to the running graph:

1. JointTrajectory messages on /needle/joint_trajectory (the driver): ragged
   rows, NaN/inf/huge values, unknown or missing joint names, times going
   backwards, nanosec overflow, plus small rest-to-rest moves from where the
   needle is (so acceptance is exercised too). Every message must get an
   answer on /needle/driver_events; a rejection must say why and name a field.
2. PlanInsertion requests (the planner's /needle/plan): any target, duration,
   strategy text. A failure must name the field.
3. Insert goals (/needle/insert): any target, duration, loop. A goal the planner
   refuses ("rejected: ...") must name the field; one it runs is cancelled
   after 0.3 s and must end with a message.
4. Parameter changes (rcl_interfaces/srv/SetParameters on /<node>/set_parameters)
   to every node: declared and unknown names, every value type. A refused
   change must name the parameter (except rclpy's own answer to an undeclared
   name, which no node code sees). ``use_sim_time`` is left out: setting it
   true without a /clock legitimately freezes a node's timers.

Afterwards: zero crashes (every node process alive), and each node's resident
memory grew by at most ``RSS_BOUND_MB`` from after the warm-up to the end.
Problems are collected, not raised inside hypothesis, so that one weak
message does not hide a crash or a leak; the test fails listing each kind
with its first examples.
"""

from __future__ import annotations

import re
import time
from collections import defaultdict
from typing import Any, Callable

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from rig_harness import JOINTS, TARGET_XY_M, Rig, wait_for

RSS_BOUND_MB = 20.0
NODES = ("hardware_sim", "tissue_sim", "driver", "planner")
SETTINGS = dict(deadline=None, database=None, derandomize=True, phases=[Phase.generate],
                suppress_health_check=list(HealthCheck))

DRIVER_FIELDS = re.compile(r"joint_names|points|positions|velocities|accelerations|time_from_start|header|stamp|"
                           r"insertion|theta2|theta3|stage|swim|joint", re.IGNORECASE)
PLANNER_FIELDS = re.compile(r"\b(target|duration|strategy|x|y|z|closed_loop|insertion|theta2|theta3)\b")

# ----------------------------------------------------------------------------- strategies
wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-0.1, max_value=0.1),
    st.sampled_from([0.0, -0.0, 1e-3, -1e-3, 1e300, -1e300, 5e-324]),
)
names = st.one_of(
    st.just(list(JOINTS)),
    st.permutations(list(JOINTS)).map(list),
    st.lists(st.sampled_from(["insertion", "theta2", "theta3", "bogus", "", "Insertion"]), max_size=4),
)
point = st.fixed_dictionaries({
    "positions": st.lists(wild, max_size=4),
    "velocities": st.lists(wild, max_size=4),
    "accelerations": st.lists(wild, max_size=3),
    "sec": st.integers(min_value=-3, max_value=30),
    "nanosec": st.one_of(st.integers(min_value=0, max_value=999_999_999), st.just(4_294_967_295)),
})
raw_trajectory = st.fixed_dictionaries({
    "kind": st.just("raw"),
    "names": names,
    "points": st.lists(point, max_size=6),
    "stamp_sec": st.sampled_from([0, 0, 0, 1, 2_000_000_000]),
})
small_move = st.fixed_dictionaries({
    "kind": st.just("move"),
    "delta": st.tuples(st.floats(-0.002, 0.004), st.floats(-0.05, 0.05), st.floats(-0.1, 0.1)),
    "duration_s": st.floats(0.05, 1.5),
})
trajectories = st.one_of(raw_trajectory, raw_trajectory, small_move)

text = st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12)
targets = st.tuples(
    st.one_of(wild, st.floats(0.18, 0.27)),
    st.one_of(wild, st.floats(-0.004, 0.004)),
    st.one_of(st.just(0.0), wild),
)
durations = st.one_of(st.just(0.0), wild, st.floats(0.0, 30.0))
strategies = st.one_of(st.sampled_from(["", "cubic", "spline", "wave", "min_energy"]), text)

param_values = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    text,
    st.lists(st.integers(min_value=-1000, max_value=1000), min_size=1, max_size=3),
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=32), min_size=1, max_size=3),
    st.lists(text, min_size=1, max_size=3),
    st.lists(st.booleans(), min_size=1, max_size=3),
)


def _duration(sec: int, nanosec: int) -> Any:
    from builtin_interfaces.msg import Duration

    return Duration(sec=sec, nanosec=nanosec)


def _trajectory_msg(spec: dict[str, Any], q_now: list[float]) -> Any:
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    if spec["kind"] == "move":
        q1 = [a + b for a, b in zip(q_now, spec["delta"])]
        t = spec["duration_s"]
        msg.joint_names = list(JOINTS)
        msg.points = [
            JointTrajectoryPoint(positions=list(q_now), velocities=[0.0] * 3, time_from_start=_duration(0, 0)),
            JointTrajectoryPoint(positions=q1, velocities=[0.0] * 3,
                                 time_from_start=_duration(int(t), int((t - int(t)) * 1e9))),
        ]
        return msg
    msg.header.stamp.sec = spec["stamp_sec"]
    msg.joint_names = spec["names"]
    for p in spec["points"]:
        msg.points.append(JointTrajectoryPoint(positions=p["positions"], velocities=p["velocities"],
                                               accelerations=p["accelerations"],
                                               time_from_start=_duration(p["sec"], p["nanosec"])))
    return msg


# ----------------------------------------------------------------------------- the test
@pytest.mark.timeout(280)
def test_fuzz_live_nodes(make_rig: Callable[..., Rig]) -> None:
    from geometry_msgs.msg import Point
    from needle_interfaces.action import Insert
    from needle_interfaces.srv import PlanInsertion
    from rcl_interfaces.srv import ListParameters, SetParameters
    from rclpy.parameter import Parameter

    rig = make_rig().start()
    g = rig.graph
    problems: dict[str, list[str]] = defaultdict(list)
    dead: list[str] = []

    def note(kind: str, text: str) -> None:
        problems[kind].append(text)

    def all_alive() -> bool:
        gone = [n for n, ok in rig.alive().items() if not ok]
        for n in gone:
            if n not in dead:
                dead.append(n)
                note("crash", f"{n} died; last log lines: {rig.log(n)[-600:]}")
        return not gone

    plan_client = g.wait_for_service(PlanInsertion, "/needle/plan")
    ac = rig.action_client()
    set_clients = {n: g.wait_for_service(SetParameters, f"/{n}/set_parameters") for n in NODES}
    declared: dict[str, list[str]] = {}
    for n in NODES:
        lc = g.wait_for_service(ListParameters, f"/{n}/list_parameters")
        declared[n] = [p for p in g.call(lc, ListParameters.Request()).result.names if p != "use_sim_time"]

    # warm-up: one input of each kind, then the memory baseline
    g.call(plan_client, PlanInsertion.Request(target=Point(x=TARGET_XY_M[0], y=TARGET_XY_M[1]), duration=3.0,
                                              strategy="cubic"), timeout_s=20.0)
    t_warm = time.time()

    def warmed_up() -> bool:
        # sent again until the driver answers: the first one can go out before DDS has matched
        rig.publish_trajectory([([0.0, 0.0, 0.0], 0.0), ([0.0, 0.0, 0.0], 0.1)])
        return bool(rig.events(t_warm))

    wait_for(warmed_up, timeout_s=10.0, what="a driver event for a trajectory", interval_s=0.5)
    rss0 = rig.rss()
    t_start = time.monotonic()
    counts: dict[str, int] = defaultdict(int)

    # ---- 1: trajectories to the driver
    @settings(max_examples=300, **SETTINGS)
    @given(spec=trajectories)
    def fuzz_trajectory(spec: dict[str, Any]) -> None:
        if dead:
            return
        counts["trajectory"] += 1
        q_now = rig.commanded_q()
        t = time.time()
        rig.publish_trajectory_msg(_trajectory_msg(spec, q_now))

        def answer() -> str:
            for e in rig.events(t):
                if e.startswith("accepted") or e.startswith("rejected"):
                    return e
            return ""

        try:
            got = wait_for(answer, timeout_s=3.0, what="the driver's answer")
        except TimeoutError:
            if all_alive():
                note("driver: no answer", repr(spec)[:300])
            return
        if got.startswith("rejected"):
            reason = got[len("rejected"):].strip(" :")
            if not reason or not DRIVER_FIELDS.search(reason):
                note("driver: rejection names no field", f"{got!r} for {repr(spec)[:200]}")
        all_alive()

    fuzz_trajectory()
    rig.wait_still(quiet_s=0.2, timeout_s=40.0)

    # ---- 2: plan requests
    @settings(max_examples=60, **SETTINGS)
    @given(target=targets, duration=durations, strategy=strategies)
    def fuzz_plan(target: tuple[float, float, float], duration: float, strategy: str) -> None:
        if dead:
            return
        counts["plan"] += 1
        req = PlanInsertion.Request(target=Point(x=target[0], y=target[1], z=target[2]), duration=duration,
                                    strategy=strategy)
        try:
            resp = g.call(plan_client, req, timeout_s=20.0)
        except TimeoutError:
            if all_alive():
                note("planner: /needle/plan no answer in 20 s", f"{target}, {duration}, {strategy!r}")
            return
        if not resp.success and not PLANNER_FIELDS.search(resp.message):
            note("planner: plan failure names no field", f"{resp.message!r} for {target}, {duration}, {strategy!r}")
        all_alive()

    fuzz_plan()

    # ---- 3: insert goals
    @settings(max_examples=30, **SETTINGS)
    @given(target=targets, duration=durations, closed=st.booleans())
    def fuzz_insert(target: tuple[float, float, float], duration: float, closed: bool) -> None:
        if dead:
            return
        counts["insert"] += 1
        goal = Insert.Goal(target=Point(x=target[0], y=target[1], z=target[2]), duration=duration, closed_loop=closed)
        send = ac.send_goal_async(goal)
        try:
            wait_for(send.done, timeout_s=5.0, what="goal response")
        except TimeoutError:
            if all_alive():
                note("planner: no goal response", f"{target}, {duration}")
            return
        handle = send.result()
        if not handle.accepted:
            note("planner: goal refused without a reason (a goal response carries none)", f"{target}, {duration}")
            return
        fut = handle.get_result_async()
        t_end = time.monotonic() + 0.3
        wait_for(lambda: fut.done() or time.monotonic() > t_end, timeout_s=2.0, what="0.3 s or the result")
        if not fut.done():
            handle.cancel_goal_async()
        try:
            wait_for(fut.done, timeout_s=15.0, what="the goal's end after cancel")
        except TimeoutError:
            if all_alive():
                note("planner: cancelled goal did not end in 15 s", f"{target}, {duration}")
            return
        res = fut.result().result
        if not res.message.strip():
            note("planner: goal ended without a message", f"{target}, {duration}")
        elif res.message.startswith("rejected") and not PLANNER_FIELDS.search(res.message):
            if "another insertion" not in res.message and "e-stop" not in res.message:
                note("planner: goal rejection names no field", f"{res.message!r} for {target}, {duration}")
        all_alive()

    fuzz_insert()
    rig.wait_still(quiet_s=0.2, timeout_s=40.0)

    # ---- 4: parameters
    @settings(max_examples=300, **SETTINGS)
    @given(node=st.sampled_from(NODES), pick=st.integers(0, 1000), unknown=st.sampled_from(["", "bogus_param"]),
           use_unknown=st.integers(0, 9), value=param_values)
    def fuzz_params(node: str, pick: int, unknown: str, use_unknown: int, value: Any) -> None:
        if dead:
            return
        counts["param"] += 1
        names_ = declared[node]
        name = unknown if use_unknown == 0 or not names_ else names_[pick % len(names_)]
        try:
            msg = Parameter(name, value=value).to_parameter_msg()
        except (TypeError, ValueError):
            return  # not representable as a parameter: nothing to send
        try:
            resp = g.call(set_clients[node], SetParameters.Request(parameters=[msg]), timeout_s=5.0)
        except TimeoutError:
            if all_alive():
                note(f"{node}: set_parameters no answer", f"{name}={value!r}")
            return
        for r in resp.results:
            # rclpy answers an undeclared name itself, before any node code runs (and prints an
            # empty name list: an rclpy weakness no node can change); that reason is accepted.
            undeclared = name not in declared[node] and "undeclared parameter" in r.reason
            if not r.successful and not undeclared and (not r.reason.strip() or (name and name not in r.reason)):
                note(f"{node}: refused parameter change does not name the parameter",
                     f"{name}={repr(value)[:40]}: {r.reason!r}")
        all_alive()

    fuzz_params()

    elapsed = time.monotonic() - t_start
    all_alive()
    rss1 = rig.rss()
    growth = {n: rss1[n] - rss0[n] for n in rss0 if n in rss1}
    print(f"fuzz: {dict(counts)} inputs in {elapsed:.0f} s; RSS growth MB {({k: round(v, 1) for k, v in growth.items()})}")
    for n, d in growth.items():
        if d > RSS_BOUND_MB:
            note("memory", f"{n}: RSS {rss0[n]:.0f} -> {rss1[n]:.0f} MB (+{d:.1f} MB, bound {RSS_BOUND_MB} MB)")
    summary = "; ".join(f"{kind} x{len(v)}: {v[:2]}" for kind, v in problems.items())
    assert not problems, summary
