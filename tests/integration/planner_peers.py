"""Shared set-up of the planner's process-level tests: spawning and reading its output."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from rosutil import ROOT, NodeProcess, RosGraph

FIXTURE = Path(__file__).resolve().parent / "peers" / "fk_tip_fixture.py"
# The installed console script finds the package through its egg-link only when
# the build directory is on the path (no easy-install.pth in the venv yet).
PLANNER_ENV = {"PYTHONPATH": os.pathsep.join([str(ROOT / "build" / "needle_planner"), os.environ.get("PYTHONPATH", "")])}


def spawn_planner(graph: RosGraph, **params: Any) -> NodeProcess:
    return graph.spawn("needle_planner", "planner", params=params, env=PLANNER_ENV, name="planner")


def spawn_fixture(graph: RosGraph, **params: Any) -> NodeProcess:
    args: list[str] = []
    if params:
        args = ["--ros-args"] + [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
    return graph.spawn_python(FIXTURE, *args, name="fk_tip_fixture")


def rebuild(msg: Any, names: tuple[str, ...]) -> Any:
    """The consumer's view of a JointTrajectory: cubic Hermite through every point."""
    import sys

    sys.path.insert(0, str(ROOT / "needle_planner"))
    from needle_planner.conversions import msg_to_hermite

    return msg_to_hermite(msg, names=names)


def dist(a: Any, b: Any) -> float:
    return float(np.hypot(a[0] - b[0], a[1] - b[1]))
