"""Fixtures of the fault tests: the rig's graph on the test's private domain."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rig_harness import Rig  # noqa: E402


@pytest.fixture
def make_rig(ros_graph: Any) -> Iterator[Callable[..., Rig]]:
    """``make_rig(**kwargs)`` builds a :class:`Rig` on ``ros_graph``; every rig is shut down at the end."""
    rigs: list[Rig] = []

    def make(**kwargs: Any) -> Rig:
        rig = Rig(ros_graph, **kwargs)
        rigs.append(rig)
        return rig

    yield make
    for rig in reversed(rigs):
        rig.close()
