"""Shared printing for every ``needle`` verb: a readable table, or one JSON object."""

from __future__ import annotations

import json
import math
import sys
from typing import Any, Iterable, Sequence

__all__ = ["CliError", "emit", "table", "fail", "to_jsonable"]


class CliError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and NamedTuples to plain JSON types."""
    if hasattr(obj, "tolist"):
        return to_jsonable(obj.tolist())
    if hasattr(obj, "_asdict"):
        return {k: to_jsonable(v) for k, v in obj._asdict().items()}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit(payload: dict[str, Any], *, as_json: bool, text: str) -> None:
    """Print ``payload`` as one JSON line, or ``text`` for a person."""
    if as_json:
        sys.stdout.write(json.dumps(to_jsonable(payload)) + "\n")
    else:
        sys.stdout.write(text.rstrip("\n") + "\n")


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]], *, fmt: str = "{:.6g}") -> str:
    """Render rows as an aligned plain-text table."""
    cells = [[str(h) for h in headers]]
    for row in rows:
        cells.append([fmt.format(v) if isinstance(v, float) else str(v) for v in row])
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def fail(message: str, *, as_json: bool, code: int = 1) -> int:
    """Report a failure (exit 1: e.g. unreachable) as text or ``{"error": ...}``."""
    if as_json:
        sys.stdout.write(json.dumps({"error": message}) + "\n")
    else:
        sys.stderr.write(f"needle: {message}\n")
    return code
