"""Shared pytest set-up: import paths for tests/rosutil.py and the reliability harness
(tests/faults/rig_harness.py), a private ROS graph fixture and the rig fixture built on it."""

from __future__ import annotations

import os
import re
import shutil
import sys
import time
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


_SHM_CLEAN: list[str] = []


def pytest_sessionstart(session: pytest.Session) -> None:
    """Fast DDS shared memory that killed or crashed processes left in /dev/shm is removed first
    (needle_cli.shm_clean): a port left behind costs the next participant that opens it up to
    a second of Fast DDS's health check, and earlier runs' kills leave hundreds."""
    from needle_cli.shm_clean import clean_stale

    _SHM_CLEAN.append(clean_stale().summary())


def pytest_report_header(config: pytest.Config) -> str:
    return "fastdds shm: " + (_SHM_CLEAN[0] if _SHM_CLEAN else "not cleaned")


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


KEPT_LOGS = Path(__file__).resolve().parents[1] / "out" / "test-logs"
_KEEP_INTO = pytest.StashKey[Path]()


def kept_logs_dir(nodeid: str, *, into: Path = KEPT_LOGS) -> Path:
    """Where a failed test's logs go: ``into``/<time>-<test name>."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", nodeid.split("::", 1)[-1])[:80]
    return into / f"{time.strftime('%Y%m%d-%H%M%S')}-{name}"


def keep_logs(tmp: Path, dest: Path) -> int:
    """Copy every ``*.log`` under ``tmp`` (the node logs of a rig or graph) to ``dest``, keeping
    their folders; how many. pytest keeps only its last three base temp folders, so a failed
    soak's logs would be gone two runs later."""
    logs = sorted(tmp.rglob("*.log"))
    for log in logs:
        target = dest / log.relative_to(tmp)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(log, target)
    return len(logs)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """A failed test's node logs are kept in out/test-logs/ once it has torn down (its nodes
    stopped and flushed); the failure's report names the folder."""
    outcome = yield
    report = outcome.get_result()
    tmp = getattr(item, "funcargs", {}).get("tmp_path")
    if report.when == "call" and report.failed and isinstance(tmp, Path):
        dest = item.stash[_KEEP_INTO] = kept_logs_dir(item.nodeid)
        report.sections.append(("kept logs", f"the node logs (*.log under {tmp}) are copied to {dest} after teardown"))
    if report.when == "teardown" and _KEEP_INTO in item.stash and isinstance(tmp, Path):
        keep_logs(tmp, item.stash[_KEEP_INTO])


HANG_MARGIN_S = float(os.environ.get("NEEDLE_HANG_MARGIN_S", "60"))


def _timeout_s(item: pytest.Item) -> float:
    mark = item.get_closest_marker("timeout")
    if mark is not None and mark.args:
        return float(mark.args[0])
    return float(item.config.getini("timeout") or 300)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    """A backstop for a run that hangs with the GIL held.

    Fast DDS 3.2 can deadlock inside a writer's destruction while rclpy holds the GIL
    (eProsima/Fast-DDS#6502): no Python thread runs again, pytest-timeout's thread
    included, and the run would hang for good (it did once in ``make soak``).
    faulthandler's watchdog is a C thread: HANG_MARGIN_S after the test's own timeout
    (setup, call and teardown together) it writes every thread's stack to
    out/test-logs/hang-<time>-<test>.txt and ends the run with an error.
    """
    import faulthandler

    dest = kept_logs_dir(item.nodeid, into=KEPT_LOGS / "hangs")
    dest.parent.mkdir(parents=True, exist_ok=True)
    with open(dest.with_suffix(".txt"), "w") as stacks:
        stacks.write(f"{item.nodeid}: still running {_timeout_s(item) + HANG_MARGIN_S:g} s after it started\n")
        stacks.flush()
        faulthandler.dump_traceback_later(_timeout_s(item) + HANG_MARGIN_S, exit=True, file=stacks)
        try:
            yield
        finally:
            faulthandler.cancel_dump_traceback_later()
    if not _hung(dest.with_suffix(".txt")):
        dest.with_suffix(".txt").unlink()


def _hung(path: Path) -> bool:
    """Whether faulthandler wrote stacks into ``path`` (more than its first line)."""
    return len(path.read_text(errors="replace").splitlines()) > 1
