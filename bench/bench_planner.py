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
for p in (ROOT / "src", ROOT / "tests", ROOT / "tests" / "integration"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from needle_core.ik import solve_ik_coupled  # noqa: E402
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


def run() -> dict[str, Any]:
    return {"inproc": _inproc(), "service": _service()}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
