"""Assemble docs/thesis-errata.md from the per-area notes in docs/errata/.

Each area keeps its errata next to the work (docs/errata/<area>.md); this
writes the single document users read. tests/test_docs.py checks that every
test it names exists.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = [
    "foundation",
    "kinematics-dynamics",
    "trajectory-wave-energy",
    "planner",
    "mechanism-motors",
    "driver",
    "tissue",
]
INTRO = """# Thesis errata

The rig follows the thesis in ../shared/seed (equation numbers refer to it). Where an equation
or a number is wrong, the code implements the physics correctly and keeps the thesis's own
value available (a `thesis_literal` option, a `*_literal` function or a printed column) where
users compare against it. Each entry says what the thesis prints, what the code does instead,
and the test that shows it (run any of them with `.venv/bin/python -m pytest <path>::<name>`).

This file is assembled by `tools/merge_errata.py` from `docs/errata/*.md`.
"""


def main() -> None:
    parts = [INTRO]
    files = {p.stem: p for p in sorted((ROOT / "docs" / "errata").glob("*.md"))}
    for name in ORDER + sorted(set(files) - set(ORDER)):
        if name in files:
            text = files[name].read_text(encoding="utf-8").strip()
            # one document: each area's top heading becomes a section
            lines = ["#" + ln if ln.startswith("#") else ln for ln in text.splitlines()]
            parts.append("\n".join(lines))
    (ROOT / "docs" / "thesis-errata.md").write_text("\n\n".join(parts) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
