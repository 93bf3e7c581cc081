"""The soak is collected only when named by path (see pytest_ignore_collect); its fixtures are
in tests/conftest.py."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def pytest_ignore_collect(collection_path: Path, config: Any) -> bool | None:
    """The soak runs only when asked for by path (``make soak``: ``pytest tests/soak``), never as
    part of ``make test`` (``pytest tests``), whose budget it would exceed (about 10 min)."""
    here = Path(__file__).resolve().parent
    named = [Path(a.split("::")[0]).resolve() for a in config.args]
    if any(p == here or here in p.parents for p in named):
        return None
    return True if here in collection_path.resolve().parents else None
