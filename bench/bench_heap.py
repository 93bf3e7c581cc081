"""Garbage-collector pauses in a node process, with and without the start-up heap frozen.

A fresh process loads what the planner node loads (rclpy, numpy, scipy, the
message types, ``needle_core.planning``), builds the node's planner and plans
one insertion, as a node does at start-up. Then, in that process:

baseline
    A full collection (``gc.collect()``, generation 2: the pass Python runs every few
    seconds in a node that builds hundreds of messages a second), timed ``REPEATS`` times.
frozen
    The same after ``needle_core.heap.freeze_startup_heap()``, what every node's ``main``
    calls once built.

``frozen_over_baseline`` is the ratio of the median pauses (below 1: shorter).

    .venv/bin/python bench/bench_heap.py
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

__all__ = ["run"]

REPEATS = 15

_PEER = r"""
import gc, json, statistics, sys, time
sys.path[:0] = [{src!r}, {planner!r}]
import numpy as np
import rclpy
from trajectory_msgs.msg import JointTrajectory
from needle_core.planning import Planner, PlannerConfig
from needle_core.heap import freeze_startup_heap
from needle_planner import conversions as cv
planner = Planner(config=PlannerConfig(profile="prototype", insertion_speed_mps=0.003, default_strategy="cubic"))
q0 = planner.home_q()
_ = planner.tip_xy(q0)

def pauses():
    out = []
    for _ in range({repeats}):
        t = time.perf_counter()
        gc.collect()
        out.append(time.perf_counter() - t)
    return out

tracked = len(gc.get_objects())
base = pauses()
frozen_count = freeze_startup_heap()
after = pauses()
print(json.dumps({{"tracked_objects": tracked, "frozen_objects": frozen_count,
                  "baseline": base, "frozen": after}}))
"""


def run() -> dict[str, Any]:
    code = _PEER.format(src=str(ROOT / "src"), planner=str(ROOT / "needle_planner"), repeats=REPEATS)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    raw = json.loads(out.stdout.strip().splitlines()[-1])
    base = statistics.median(raw["baseline"])
    frozen = statistics.median(raw["frozen"])
    return {
        "tracked_objects": raw["tracked_objects"],
        "frozen_objects": raw["frozen_objects"],
        "full_collection_baseline_ms": base * 1e3,
        "full_collection_baseline_max_ms": max(raw["baseline"]) * 1e3,
        "full_collection_frozen_ms": frozen * 1e3,
        "full_collection_frozen_max_ms": max(raw["frozen"]) * 1e3,
        "frozen_over_baseline": frozen / base,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
