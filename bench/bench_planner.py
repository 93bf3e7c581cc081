"""Benchmark of the planner (issue 3): ``run() -> dict``.

Figures (milliseconds), each with a baseline measured in the same run:

* ``inproc.<strategy>.p50_ms / p99_ms``: ``Planner.plan`` on the prototype, a
  target in its workspace, default duration. Baselines: ``inproc.floor_*``, the
  same call rejected at validation (the API's fixed cost), and
  ``inproc.full_ik_*``, the library's bracketing ``solve_ik_coupled`` alone
  (which the warm Newton IK of a plan replaces).
* ``service.<strategy>.p50_ms / p99_ms``: the round trip of /needle/plan to a
  planner process over DDS. Baselines: ``service.empty_*``, the raw rclpy round
  trip of an empty PlanInsertion request to a trivial server
  (tests/integration/peers/echo_peer.py), and ``service.rejected_*``, the
  planner's own service answering a request it rejects at validation.

* ``correction.p50_ms / p99_ms``: one closed-loop correction in-process, as
  the planner node computes it: ``InsertionController.step`` (5 ms replan
  period, a tip wandering 0.1 mm, as bench/bench_splice.py drives it) plus
  the bytes the node publishes for it (``hermite_to_cdr``; no publishing). ``step_p50_ms`` and
  ``msg_p50_ms`` split it. Baseline: ``correction.first_plan_*``, the
  controller's ``start`` (the first plan of the same 8 s insertion) plus its
  message; ``correction_over_first_plan`` is the ratio of the p50s.

* ``edge_search.warm_*``: the search for the workspace's edge of a correction aimed past it
  (``closed_loop.nearest_reachable``, seeded as the controller solves), given the fraction
  the previous correction's search found, for four aims 0.01-1.5 mm beyond the edge.
  Baseline: ``edge_search.cold_*``, the same search without it; ``warm_over_cold`` is the
  ratio of the p50s; ``same_edge`` whether both found the edge to within 2**-10 of the way.

Each entry also gives ``cpu_p50_ms`` (process CPU time per call; for the service
the client's share only), which a loaded machine distorts less than wall time.

Run: ``.venv/bin/python bench/run_all.py planner`` or
``.venv/bin/python bench/bench_planner.py``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT / "src", ROOT / "tests", ROOT / "tests" / "integration", ROOT / "needle_planner"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from needle_core.ik import solve_ik_coupled  # noqa: E402
from needle_planner.trajectory_wire import hermite_to_cdr  # noqa: E402
from needle_core.planning import STRATEGIES, Planner, PlannerConfig, PlanRequest  # noqa: E402

__all__ = ["run"]

TARGET = (0.21, 0.0015)
COUNTS = {"cubic": 400, "spline": 60, "wave": 60, "min_energy": 20}


def _percentiles(samples: tuple[list[float], list[float]]) -> dict[str, float]:
    wall, cpu = (np.asarray(x) * 1e3 for x in samples)
    return {"p50_ms": float(np.percentile(wall, 50)), "p99_ms": float(np.percentile(wall, 99)),
            "cpu_p50_ms": float(np.percentile(cpu, 50)), "n": int(wall.size)}


def _time(fn: Callable[[], Any], n: int, warm: int = 3) -> tuple[list[float], list[float]]:
    """Wall and process-CPU time of each call (CPU time is less sensitive to a loaded machine)."""
    for _ in range(warm):
        fn()
    wall, cpu = [], []
    for _ in range(n):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def _inproc() -> dict[str, Any]:
    planner = Planner(config=PlannerConfig(profile="prototype"))
    res: dict[str, Any] = {}
    for s in STRATEGIES:
        req = PlanRequest(target_x_m=TARGET[0], target_y_m=TARGET[1], strategy=s)
        assert planner.plan(req).success
        res[s] = _percentiles(_time(lambda: planner.plan(req), COUNTS[s]))
    bad = PlanRequest(target_x_m=TARGET[0], target_y_m=TARGET[1], strategy="none")
    res["floor"] = _percentiles(_time(lambda: planner.plan(bad), 400))
    mech = planner.actuation.mechanism  # type: ignore[attr-defined]
    res["full_ik"] = _percentiles(_time(
        lambda: solve_ik_coupled(profile=planner.profile, target_xy_m=TARGET, mechanism=mech), 40))
    res["cubic_under_1ms"] = res["cubic"]["p50_ms"] < 1.0
    res["cubic_cpu_under_1ms"] = res["cubic"]["cpu_p50_ms"] < 1.0
    res["cubic_over_floor"] = res["cubic"]["p50_ms"] / res["floor"]["p50_ms"]
    res["cubic_speedup_vs_full_ik"] = res["full_ik"]["p50_ms"] / res["cubic"]["p50_ms"]
    return res


def _correction(corrections: int = 300) -> dict[str, Any]:
    from needle_core.planning.closed_loop import ControllerConfig, InsertionController, Observation
    from needle_planner import conversions as cv

    planner = Planner(config=PlannerConfig(profile="prototype", insertion_speed_mps=0.003, default_strategy="cubic"))
    names = planner.profile.joint_names
    q0 = planner.home_q()

    def controller() -> InsertionController:
        return InsertionController(planner=planner, target_xy_m=np.array([0.235, 0.002]), duration_s=8.0, strategy="",
                                   config=ControllerConfig(closed_loop=True, replan_period_s=0.005, splice_lead_s=0.35))

    def message(out: Any) -> Any:
        assert out.publish is not None
        return hermite_to_cdr(names, out.publish.joints, stamp_ns=int(round(out.publish.t0_s * 1e9)),
                              frame_id=cv.FRAME_ID)

    def first_plan() -> None:
        message(controller().start(Observation(0.0, q0, 0.0, planner.tip_xy(q0), 0.0)))

    def one_run() -> tuple[list[float], list[float], list[float], list[float]]:
        ctrl = controller()
        ctrl.start(Observation(0.0, q0, 0.0, planner.tip_xy(q0), 0.0))
        wall, cpu, step, msg = [], [], [], []
        for k in range(1, corrections + 1):
            now = 0.35 + 0.005 * k
            q = ctrl._planned_q(now)
            obs = Observation(now, q, now, planner.tip_xy(q) + np.array([0.0, 1e-4 * np.sin(k / 10.0)]), now)
            c0, t0 = time.process_time(), time.perf_counter()
            out = ctrl.step(obs)
            t1 = time.perf_counter()
            if out.publish is None:
                continue
            message(out)
            t2 = time.perf_counter()
            wall.append(t2 - t0)
            cpu.append(time.process_time() - c0)
            step.append(t1 - t0)
            msg.append(t2 - t1)
        return wall, cpu, step, msg

    one_run()  # warm-up (imports, caches)
    wall, cpu, step, msg = one_run()
    res: dict[str, Any] = {"correction": _percentiles((wall, cpu)),
                           "step_p50_ms": float(np.percentile(np.asarray(step) * 1e3, 50)),
                           "msg_p50_ms": float(np.percentile(np.asarray(msg) * 1e3, 50)),
                           "first_plan": _percentiles(_time(first_plan, 40))}
    res["correction_over_first_plan"] = res["correction"]["p50_ms"] / res["first_plan"]["p50_ms"]
    res["correction_fits_5ms"] = res["correction"]["p50_ms"] < 5.0
    return res


def _service() -> dict[str, Any]:
    import rclpy
    from geometry_msgs.msg import Point
    from needle_interfaces.srv import PlanInsertion
    from planner_peers import spawn_planner
    from rclpy.executors import SingleThreadedExecutor
    from rosutil import RosGraph, wait_for

    res: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, RosGraph(tmp_dir=Path(tmp)) as graph:
        spawn_planner(graph)
        graph.spawn_python(ROOT / "tests" / "integration" / "peers" / "echo_peer.py", name="echo_peer")
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=graph.domain_id)
        node = rclpy.create_node("bench_planner_client", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        try:
            plan = node.create_client(PlanInsertion, "/needle/plan")
            empty = node.create_client(PlanInsertion, "/smoke/plan")
            for c in (plan, empty):
                wait_for(lambda c=c: c.service_is_ready(), timeout_s=30.0, what=f"service {c.srv_name}")

            def call(client: Any, req: Any) -> Any:
                fut = client.call_async(req)
                ex.spin_until_future_complete(fut, timeout_sec=10.0)
                if not fut.done():
                    raise TimeoutError(f"no response from {client.srv_name}")
                return fut.result()

            res["empty"] = _percentiles(_time(lambda: call(empty, PlanInsertion.Request()), 400, warm=20))
            bad = PlanInsertion.Request(target=Point(x=TARGET[0], y=TARGET[1]), strategy="none")
            res["rejected"] = _percentiles(_time(lambda: call(plan, bad), 400, warm=20))
            for s in STRATEGIES:
                req = PlanInsertion.Request(target=Point(x=TARGET[0], y=TARGET[1]), strategy=s)
                assert call(plan, req).success
                res[s] = _percentiles(_time(lambda req=req: call(plan, req), COUNTS[s], warm=5))
        finally:
            ex.shutdown()
            node.destroy_node()
            ctx.shutdown()
    res["cubic_under_5ms"] = res["cubic"]["p50_ms"] < 5.0
    res["cubic_over_empty"] = res["cubic"]["p50_ms"] / res["empty"]["p50_ms"]
    return res


def _edge_search() -> dict[str, Any]:
    from needle_core.planning.closed_loop import nearest_reachable

    act = Planner(config=PlannerConfig(profile="prototype")).actuation
    bounds = act.height_bounds_m()
    cases = []
    for aim in ((0.235, 0.0035), (0.21, -0.004), (0.24, 0.0031), (0.235, 0.00291)):
        a = np.asarray(aim)
        start = np.array([0.235, 0.002 * np.sign(a[1])])
        seed = act.ik(start)
        cases.append((start, a, seed))
    fractions = []
    same = True
    for start, a, seed in cases:
        cold = nearest_reachable(lambda xy: act.ik(xy, seed=seed), start, a, height_bounds_m=bounds)
        assert cold is not None
        f = float(np.hypot(*(cold[0] - start)) / np.hypot(*(a - start)))
        warm = nearest_reachable(lambda xy: act.ik(xy, seed=seed), start, a, height_bounds_m=bounds, hint=f)
        assert warm is not None
        fw = float(np.hypot(*(warm[0] - start)) / np.hypot(*(a - start)))
        same = same and abs(fw - f) <= 2.0 ** -10
        fractions.append(f)

    def search(hinted: bool) -> Callable[[], Any]:
        def go() -> None:
            for (start, a, seed), f in zip(cases, fractions):
                nearest_reachable(lambda xy: act.ik(xy, seed=seed), start, a, height_bounds_m=bounds,
                                  hint=f if hinted else None)
        return go

    cold_t, warm_t = _time(search(False), 40), _time(search(True), 40)
    per = lambda ts: ([x / len(cases) for x in ts[0]], [x / len(cases) for x in ts[1]])  # noqa: E731
    res: dict[str, Any] = {"cold": _percentiles(per(cold_t)), "warm": _percentiles(per(warm_t))}
    res["warm_over_cold"] = res["warm"]["p50_ms"] / res["cold"]["p50_ms"]
    res["same_edge"] = same
    return res


def run() -> dict[str, Any]:
    return {"inproc": _inproc(), "correction": _correction(), "edge_search": _edge_search(), "service": _service()}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
