"""Shared pytest set-up: import path for tests/rosutil.py and a private ROS graph fixture."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Iterator

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parents[1] / ".venv"))
os.environ.setdefault("MPLBACKEND", "Agg")

from rosutil import RosGraph  # noqa: E402


@pytest.fixture
def ros_graph(tmp_path: Path) -> Iterator[RosGraph]:
    """A private ROS graph (own domain id, LOCALHOST discovery) torn down after the test."""
    with RosGraph(tmp_dir=tmp_path) as graph:
        yield graph
