"""Fixtures (shared with tests/faults): the rig's graph on the test's private domain."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "faults"))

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


def pytest_ignore_collect(collection_path: Path, config: Any) -> bool | None:
    """The soak runs only when asked for by path (``make soak``: ``pytest tests/soak``), never as
    part of ``make test`` (``pytest tests``), whose budget it would exceed (about 10 min)."""
    here = Path(__file__).resolve().parent
    named = [Path(a.split("::")[0]).resolve() for a in config.args]
    if any(p == here or here in p.parents for p in named):
        return None
    return True if here in collection_path.resolve().parents else None
