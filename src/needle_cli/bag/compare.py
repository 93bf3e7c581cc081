"""Field-by-field comparison of decoded messages, with stated tolerances.

Pure functions over the objects rosbags deserialises (dataclasses whose numeric
arrays are numpy arrays): no ROS graph, no I/O. A message is flattened into
``path -> leaf`` pairs (``header.stamp``, ``points[3].positions[1]``, ...) and
two flattened messages are compared leaf by leaf:

* integers, booleans and strings must be equal;
* floats must satisfy ``|a - b| <= abs_tol + rel_tol * |b|`` (NaN equals NaN);
* a ``builtin_interfaces/Time`` or ``Duration`` leaf (``header.stamp``,
  ``start_time``, ``clock``, ``time_from_start``) is compared as seconds with
  ``stamp_tol_s``;
* a per-field tolerance (matched by the path with indices removed, e.g.
  ``pose.position.x``) overrides the float tolerance for that field.

A topic listed as exact must be the same bit for bit: every field's bits
equal, which is tested on the *canonical* CDR (the message re-serialised with
zeroed alignment padding), because the padding bytes a DDS writer sends are
not initialised and differ from one run to the next (seen with the driver's
StepPulseTrain: three bytes after ``directions``). When they differ, the
fields are compared with zero tolerance to say where; equal values in
different bits (``-0.0`` vs ``0.0``, NaN payloads) still fail.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import numpy as np

__all__ = [
    "Tolerances",
    "FieldDiff",
    "StreamComparison",
    "flatten",
    "compare_messages",
    "compare_streams",
    "format_comparisons",
    "parse_tolerances",
]

_TIME_TYPES = frozenset({"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"})
_INDEX = re.compile(r"\[\d+\]")


@dataclass(frozen=True)
class Tolerances:
    """How close two messages must be.

    Attributes
    ----------
    abs_tol : float
        Absolute tolerance on float fields (in the field's unit).
    rel_tol : float
        Relative tolerance on float fields.
    stamp_tol_s : float
        Tolerance on time fields (s).
    per_field : mapping of str to float
        Absolute tolerance for one field, keyed by its index-free path.
    exact_topics : frozenset of str
        Topics that must be identical bit for bit (see the module docstring).
    """

    abs_tol: float = 1e-9
    rel_tol: float = 1e-9
    stamp_tol_s: float = 0.0
    per_field: Mapping[str, float] = field(default_factory=dict)
    exact_topics: frozenset[str] = frozenset()

    def float_tol(self, path: str, reference: float) -> float:
        key = _INDEX.sub("", path)
        if key in self.per_field:
            return self.per_field[key]
        return self.abs_tol + self.rel_tol * abs(reference)


class FieldDiff(NamedTuple):
    """One field that differs: its path, both values and the tolerance applied."""

    path: str
    recorded: Any
    replayed: Any
    tolerance: float | None

    def describe(self) -> str:
        if self.tolerance is None:
            return f"{self.path}: recorded {self.recorded!r}, replayed {self.replayed!r}"
        delta = abs(float(self.replayed) - float(self.recorded))
        return (
            f"{self.path}: recorded {self.recorded!r}, replayed {self.replayed!r} "
            f"(|diff| {delta:.3g} > tolerance {self.tolerance:.3g})"
        )


@dataclass(frozen=True)
class StreamComparison:
    """The comparison of one topic's recorded and replayed messages, in order."""

    topic: str
    n_recorded: int
    n_replayed: int
    n_compared: int
    n_identical_bytes: int
    mismatches: tuple[tuple[int, tuple[FieldDiff, ...]], ...]

    @property
    def ok(self) -> bool:
        return self.n_recorded == self.n_replayed and not self.mismatches

    @property
    def n_field_diffs(self) -> int:
        return sum(len(d) for _, d in self.mismatches)


def _is_time(obj: Any) -> bool:
    return getattr(obj, "__msgtype__", "") in _TIME_TYPES


def flatten(msg: Any, prefix: str = "") -> dict[str, Any]:
    """Flatten a decoded message into ``path -> leaf``.

    Leaves are Python ints, floats, bools and strings; a Time or Duration is one leaf,
    a ``(sec, nanosec)`` tuple, so that it is compared as a time. Sequences
    contribute ``path[len]`` (their length) and one entry per element.
    """
    out: dict[str, Any] = {}
    _flatten_into(msg, prefix, out)
    return out


def _flatten_into(obj: Any, path: str, out: dict[str, Any]) -> None:
    if _is_time(obj):
        out[path] = (int(obj.sec), int(obj.nanosec))
    elif is_dataclass(obj):
        for f in fields(obj):
            # Constants are not data (ROS spells them in upper case, fields in lower).
            if f.name.startswith("__") or f.name.isupper() or f.name == "structure_needs_at_least_one_member":
                continue
            _flatten_into(getattr(obj, f.name), f"{path}.{f.name}" if path else f.name, out)
    elif isinstance(obj, np.ndarray):
        out[f"{path}[len]"] = int(obj.shape[0])
        for i, v in enumerate(obj.tolist()):
            out[f"{path}[{i}]"] = v
    elif isinstance(obj, (list, tuple)):
        out[f"{path}[len]"] = len(obj)
        for i, v in enumerate(obj):
            _flatten_into(v, f"{path}[{i}]", out)
    elif isinstance(obj, np.generic):
        out[path] = obj.item()
    else:
        out[path] = obj


def _leaf_diff(path: str, a: Any, b: Any, tol: Tolerances, *, exact: bool) -> FieldDiff | None:
    if isinstance(a, tuple) and isinstance(b, tuple):  # a Time
        ta, tb = a[0] + a[1] * 1e-9, b[0] + b[1] * 1e-9
        if a == b:
            return None
        limit = 0.0 if exact else tol.stamp_tol_s
        return None if abs(ta - tb) <= limit else FieldDiff(path, ta, tb, limit)
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return None
        if a == b:
            return None
        limit = 0.0 if exact else tol.float_tol(path, a)
        if math.isfinite(a) and math.isfinite(b) and abs(a - b) <= limit:
            return None
        return FieldDiff(path, a, b, limit)
    return None if a == b and type(a) is type(b) else FieldDiff(path, a, b, None)


def compare_messages(recorded: Any, replayed: Any, *, tolerances: Tolerances, exact: bool = False) -> list[FieldDiff]:
    """Every field of ``replayed`` that differs from ``recorded`` beyond tolerance.

    A field present in only one of them (sequences of different length) is a
    difference with the missing side shown as None.
    """
    fa, fb = flatten(recorded), flatten(replayed)
    diffs: list[FieldDiff] = []
    for path in fa.keys() | fb.keys():
        if path not in fa or path not in fb:
            diffs.append(FieldDiff(path, fa.get(path), fb.get(path), None))
            continue
        d = _leaf_diff(path, fa[path], fb[path], tolerances, exact=exact)
        if d is not None:
            diffs.append(d)
    return sorted(diffs, key=lambda d: _natural_key(d.path))


def _natural_key(path: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path)]


def compare_streams(
    topic: str,
    recorded: Sequence[tuple[bytes, Any]],
    replayed: Sequence[tuple[bytes, Any]],
    *,
    tolerances: Tolerances,
    canonical: Callable[[Any], bytes] | None = None,
) -> StreamComparison:
    """Compare the k-th recorded message of ``topic`` with the k-th replayed one.

    Parameters
    ----------
    recorded, replayed : sequence of (raw CDR bytes, decoded message)
    canonical : callable, optional
        Decoded message -> canonical CDR (zeroed padding); two messages whose
        canonical bytes are equal are identical bit for bit. Without it the raw
        bytes are compared.

    ``n_identical_bytes`` counts the pairs identical bit for bit.
    """
    exact = topic in tolerances.exact_topics
    n = min(len(recorded), len(replayed))
    mismatches: list[tuple[int, tuple[FieldDiff, ...]]] = []
    identical = 0
    for k in range(n):
        (ra, ma), (rb, mb) = recorded[k], replayed[k]
        if bytes(ra) == bytes(rb) or (canonical is not None and bytes(canonical(ma)) == bytes(canonical(mb))):
            identical += 1
            continue
        diffs = compare_messages(ma, mb, tolerances=tolerances, exact=exact)
        if exact and not diffs:
            # Equal as numbers, different bits (-0.0 and 0.0, NaN payloads; or
            # raw padding when no canonical form was given).
            diffs = [FieldDiff("<bits>", bytes(ra).hex(), bytes(rb).hex(), None)]
        if diffs:
            mismatches.append((k, tuple(diffs)))
    return StreamComparison(
        topic=topic,
        n_recorded=len(recorded),
        n_replayed=len(replayed),
        n_compared=n,
        n_identical_bytes=identical,
        mismatches=tuple(mismatches),
    )


def format_comparisons(comparisons: Iterable[StreamComparison], *, max_diffs: int = 10) -> str:
    """A summary of differences for a person: one block per topic."""
    lines: list[str] = []
    for c in comparisons:
        status = "OK" if c.ok else "MISMATCH"
        lines.append(
            f"{c.topic}: {status}  recorded {c.n_recorded}, replayed {c.n_replayed}, "
            f"bit-identical {c.n_identical_bytes}/{c.n_compared}, messages differing {len(c.mismatches)}"
        )
        shown = 0
        for k, diffs in c.mismatches:
            for d in diffs:
                if shown >= max_diffs:
                    break
                lines.append(f"  message {k}: {d.describe()}")
                shown += 1
        if c.n_field_diffs > shown:
            lines.append(f"  ... {c.n_field_diffs - shown} more field differences")
        if c.n_recorded != c.n_replayed:
            lines.append(f"  count differs: {c.n_replayed - c.n_recorded:+d} messages")
    return "\n".join(lines)


def parse_tolerances(items: Sequence[str], *, base: Tolerances) -> Tolerances:
    """Apply ``--tolerance`` items to ``base``.

    Each item is ``abs=V``, ``rel=V``, ``stamp=V`` (s) or ``FIELD=V`` for one
    field's absolute tolerance (index-free path such as ``pose.position.x``).

    Raises
    ------
    ValueError
        An item that is not ``NAME=VALUE`` with a finite, non-negative value.
    """
    abs_tol, rel_tol, stamp = base.abs_tol, base.rel_tol, base.stamp_tol_s
    per_field = dict(base.per_field)
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ValueError(f"tolerance {item!r}: expected NAME=VALUE (abs=, rel=, stamp= or a field path)")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"tolerance {name}: {text!r} is not a number") from None
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f"tolerance {name}: {text!r} must be finite and >= 0")
        if name == "abs":
            abs_tol = value
        elif name == "rel":
            rel_tol = value
        elif name == "stamp":
            stamp = value
        else:
            per_field[name] = value
    return Tolerances(abs_tol=abs_tol, rel_tol=rel_tol, stamp_tol_s=stamp, per_field=per_field, exact_topics=base.exact_topics)
