"""What one closed-loop correction costs the driver, in-process (no ROS).

The planner's ``InsertionController`` runs a closed-loop 8 s insertion at a
5 ms correction period against a tip that wanders 0.1 mm; every correction is
written as the bytes the planner publishes, read back as the driver reads
them (``trajectory_from_cdr``, timed with the submit) and submitted to a
``DriverCore`` (sim backend, chunks dropped) that is streaming the running
trajectory. Baseline, same process: the driver's submit of the first plan
(at rest, the same length of trajectory). ``max_rate_hz`` = 1 / splice p50 is
the correction rate one core could sustain on the driver alone.

    .venv/bin/python bench/bench_splice.py
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT / "src", ROOT / "needle_driver", ROOT / "needle_planner"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

__all__ = ["run"]


def run(corrections: int = 300) -> dict[str, Any]:
    import numpy as np
    from needle_core.planning import Planner, PlannerConfig
    from needle_core.planning.closed_loop import ControllerConfig, InsertionController, Observation
    from needle_core.profiles import load_profile
    from needle_driver.backends import BackendOptions, make_backend
    from needle_driver.trajectory_wire import trajectory_from_cdr
    from needle_planner.trajectory_wire import hermite_to_cdr
    from needle_driver.core import DriverConfig, DriverCore
    from needle_planner import conversions as cv

    profile = load_profile("prototype")
    cfg = DriverConfig(lead_s=0.3)
    options = BackendOptions(rules={"stage": profile.stage.timing, "swim": profile.swim.timing},
                             pulse_width_s=cfg.pulse_width_s, publish_chunk=lambda c: None,
                             publish_abort=lambda at, tid: None)
    planner = Planner(config=PlannerConfig(profile="prototype", insertion_speed_mps=0.003, default_strategy="cubic"))

    def one_run() -> tuple[float, list[float], int]:
        core = DriverCore(config=cfg, backend=make_backend("sim", options), profile=profile)
        core.open()
        core.start(0.0)
        ctrl = InsertionController(planner=planner, target_xy_m=np.array([0.235, 0.002]), duration_s=8.0,
                                   strategy="", config=ControllerConfig(closed_loop=True, replan_period_s=0.005,
                                                                        splice_lead_s=0.35))
        q0 = planner.home_q()
        out = ctrl.start(Observation(0.0, q0, 0.0, planner.tip_xy(q0), 0.0))

        def submit(o: Any, now: float) -> tuple[float, bool]:
            assert o.publish is not None
            raw = hermite_to_cdr(profile.joint_names, o.publish.joints, stamp_ns=int(round(o.publish.t0_s * 1e9)),
                                 frame_id=cv.FRAME_ID)
            t = time.perf_counter()
            got = trajectory_from_cdr(raw)
            assert got is not None  # the planner's trajectories are of the regular shape
            r = core.submit(got[0], now_s=now, start_s=got[1])
            return time.perf_counter() - t, r.accepted

        first, ok = submit(out, 0.0)
        assert ok
        times: list[float] = []
        accepted = 0
        for k in range(1, corrections + 1):
            now = 0.35 + 0.005 * k
            core.tick(now)
            q = ctrl._planned_q(now)
            tip = planner.tip_xy(q) + np.array([0.0, 1e-4 * np.sin(k / 10.0)])
            o = ctrl.step(Observation(now, q, now, tip, now))
            if o.publish is not None:
                dt, ok = submit(o, now)
                times.append(dt)
                accepted += ok
        return first, times, accepted

    one_run()  # warm-up (imports, caches)
    first, times, accepted = one_run()
    p50 = statistics.median(times)
    return {
        "corrections": len(times),
        "accepted": accepted,
        "at_rest_submit_ms": 1000 * first,
        "splice_p50_ms": 1000 * p50,
        "splice_p99_ms": 1000 * sorted(times)[int(0.99 * (len(times) - 1))],
        "ratio_splice_to_at_rest_submit": p50 / first,
        "max_rate_hz": 1.0 / p50,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
