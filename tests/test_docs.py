"""The documents point at real things: every test the errata name exists."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REF = re.compile(r"(tests/[\w/]+\.py)::(\w+)")


def _test_names(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}
    return names


def test_every_test_named_in_the_errata_exists() -> None:
    text = (ROOT / "docs" / "thesis-errata.md").read_text(encoding="utf-8")
    refs = REF.findall(text)
    assert len(refs) >= 20
    missing = [f"{p}::{n}" for p, n in refs if not (ROOT / p).is_file() or n not in _test_names(ROOT / p)]
    assert missing == []


def test_errata_document_is_assembled_from_the_area_notes() -> None:
    text = (ROOT / "docs" / "thesis-errata.md").read_text(encoding="utf-8")
    for note in (ROOT / "docs" / "errata").glob("*.md"):
        first = next(line for line in note.read_text(encoding="utf-8").splitlines() if line.strip())
        assert first.lstrip("#").strip() in text, note.name
