"""A node started again under the same launcher keeps its earlier runs' logs."""

from __future__ import annotations

import sys
from pathlib import Path

from needle_cli.launcher import Launcher, NodeSpec


def _run_once(launcher: Launcher, spec: NodeSpec) -> None:
    node = launcher._spawn(spec)
    assert node.proc.wait(timeout=10.0) == 0


def test_each_restart_keeps_the_previous_log_under_a_number(tmp_path: Path) -> None:
    spec = NodeSpec(name="echo", package="-", executable="-",
                    argv=(sys.executable, "-c", "import os; print('run', os.getpid())"))
    launcher = Launcher([spec], log_dir=tmp_path, env={}, out=lambda _: None)
    pids = []
    for _ in range(3):
        _run_once(launcher, spec)
        pids.append(launcher.nodes[-1].proc.pid)
    assert (tmp_path / "echo.log").read_text().split() == ["run", str(pids[2])]
    assert (tmp_path / "echo.1.log").read_text().split() == ["run", str(pids[0])]
    assert (tmp_path / "echo.2.log").read_text().split() == ["run", str(pids[1])]


def test_a_new_launcher_starts_the_log_afresh(tmp_path: Path) -> None:
    (tmp_path / "echo.log").write_text("from an earlier bring-up\n")
    spec = NodeSpec(name="echo", package="-", executable="-", argv=(sys.executable, "-c", "print('now')"))
    _run_once(Launcher([spec], log_dir=tmp_path, env={}, out=lambda _: None), spec)
    assert (tmp_path / "echo.log").read_text() == "now\n"
    assert not (tmp_path / "echo.1.log").exists()
