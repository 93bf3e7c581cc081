"""The core stays clean under ``mypy --strict`` (configured in pyproject.toml's [tool.mypy])."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# mypy and the numpy stubs it checks against live in the workspace venv, whichever
# interpreter runs pytest (the pure-core suite is also run with /tmp/v1, which has no mypy).
VENV_PYTHON = REPO / ".venv" / "bin" / "python"
# planning/ is still being edited by its owner; drop this once it is finished and clean.
EXCLUDED: tuple[str, ...] = ()


def test_core_passes_mypy_strict() -> None:
    assert VENV_PYTHON.is_file(), f"{VENV_PYTHON}: missing; mypy runs from the workspace venv"
    excludes = [arg for pattern in EXCLUDED for arg in ("--exclude", pattern)]
    # --no-incremental with the cache sent to the null device: a full check every run
    # (about 6-10 s here), and no .mypy_cache left in the tree.
    cmd = [
        str(VENV_PYTHON),
        "-m",
        "mypy",
        "--config-file",
        str(REPO / "pyproject.toml"),
        "--strict",
        "--no-incremental",
        "--cache-dir",
        os.devnull,
        *excludes,
        "src/needle_core",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert res.returncode == 0, f"mypy --strict failed (exit {res.returncode}):\n{res.stdout}{res.stderr}"
