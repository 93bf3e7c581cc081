"""Shared pytest set-up: import paths for tests/rosutil.py and the reliability harness
(tests/faults/rig_harness.py), a private ROS graph fixture and the rig fixture built on it."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / "faults"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parents[1] / ".venv"))
os.environ.setdefault("MPLBACKEND", "Agg")

from rosutil import RosGraph  # noqa: E402


@pytest.fixture
def ros_graph(tmp_path: Path) -> Iterator[RosGraph]:
    """A private ROS graph (own domain id, LOCALHOST discovery) torn down after the test."""
    with RosGraph(tmp_dir=tmp_path) as graph:
        yield graph


@pytest.fixture
def make_rig(ros_graph: RosGraph) -> Iterator[Callable[..., Any]]:
    """``make_rig(**kwargs)`` builds a ``rig_harness.Rig`` on ``ros_graph``; every rig is shut down at the end."""
    from rig_harness import Rig

    rigs: list[Rig] = []

    def make(**kwargs: Any) -> Rig:
        rig = Rig(ros_graph, **kwargs)
        rigs.append(rig)
        return rig

    yield make
    for rig in reversed(rigs):
        rig.close()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Process-level tests (real node processes over DDS) get up to two reruns.

    They run real-time graphs of five Python processes on two cores; a stall of
    a few hundred ms in one process can miss a deadline that the test asserts.
    A rerun is listed in pytest's summary ("R"), so it is never silent; unit
    tests get none.
    """
    for item in items:
        path = str(item.fspath)
        if "/tests/integration/" in path or "/tests/needle_sim/test_hardware_node" in path \
                or "/tests/needle_sim/test_tissue_node" in path:
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))
