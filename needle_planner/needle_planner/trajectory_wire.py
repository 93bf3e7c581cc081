"""``/needle/joint_trajectory`` written as its serialised bytes (published raw).

Building a ``JointTrajectory`` costs a Python ``JointTrajectoryPoint`` and
``Duration`` per knot, and publishing it walks them all again in C: 0.4 ms for the
81 knots of a closed-loop correction. The bytes written here are the plain
little-endian CDR that rclpy would send for :func:`~needle_planner.conversions.hermite_to_msg`'s
message (positions and velocities at every point, no accelerations or efforts),
with the knots' fields placed by numpy at once. Only the plan service's response,
which carries the trajectory inside it, is still built as a message.
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from needle_core.trajectory import HermiteTrajectory

__all__ = ["hermite_to_cdr"]

_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little endian, no options


def _pad(off: int, n: int) -> int:
    return (-off) % n


def _string(head: bytearray, text: str) -> None:
    head += b"\0" * _pad(len(head), 4)
    raw = text.encode("utf-8") + b"\0"
    head += struct.pack("<I", len(raw)) + raw


def hermite_to_cdr(names: Sequence[str], traj: HermiteTrajectory, *, stamp_ns: int, frame_id: str) -> bytes:
    """The serialised JointTrajectory of ``hermite_to_msg(names, traj, stamp_ns=..., frame_id=...)``."""
    q = np.ascontiguousarray(traj.knot_q, dtype=np.float64)
    qd = np.ascontiguousarray(traj.knot_qd, dtype=np.float64)
    k, n = q.shape
    if n == 0 or len(names) != n:
        raise ValueError(f"joint_names: got {len(names)} names for {n} columns")
    head = bytearray(struct.pack("<iI", *divmod(int(stamp_ns), 1_000_000_000)))
    _string(head, frame_id)
    head += b"\0" * _pad(len(head), 4)
    head += struct.pack("<I", len(names))
    for name in names:
        _string(head, name)
    head += b"\0" * _pad(len(head), 4)
    head += struct.pack("<I", k)
    # Per point: positions (length, then 8-aligned doubles), velocities likewise, two empty
    # sequences, time_from_start. Point 0 may start at either 4-byte phase of 8; the size of
    # a point is then a multiple of 8, so from point 1 on the layout repeats at one stride.
    # A HermiteTrajectory has at least two knots: points 0 and 1 are laid out here, the rest
    # repeat point 1's layout.
    off = len(head)
    fields: list[list[int]] = []
    starts: list[int] = []
    for _ in range(2):
        starts.append(off)
        at_point = []
        for _seq in range(2):
            off += _pad(off, 4)
            at_point.append(off - starts[-1])
            off += 4
            off += _pad(off, 8)
            at_point.append(off - starts[-1])
            off += 8 * n
        off += _pad(off, 4)
        off += 8  # accelerations and effort: two zero lengths
        at_point.append(off - starts[-1])
        off += 8  # time_from_start
        fields.append(at_point)
    size = off - starts[1]
    assert size % 8 == 0
    later = starts[1] + size * np.arange(k - 1, dtype=np.int64)
    total = starts[1] + size * (k - 1)
    buf = np.zeros(total + _pad(total, 8), dtype=np.uint8)
    buf[:len(head)] = np.frombuffer(bytes(head), dtype=np.uint8)
    u32, i32, f64 = buf.view("<u4"), buf.view("<i4"), buf.view("<f8")

    def at(field: int) -> np.ndarray:
        return np.concatenate(([starts[0] + fields[0][field]], later + fields[1][field]))

    cols = np.arange(n)
    u32[at(0) // 4] = n
    f64[(at(1) // 8)[:, None] + cols] = q
    u32[at(2) // 4] = n
    f64[(at(3) // 8)[:, None] + cols] = qd
    t_ns = np.rint((traj.knot_t_s - traj.knot_t_s[0]) * 1e9).astype(np.int64)
    sec, nsec = np.divmod(t_ns, 1_000_000_000)
    i32[at(4) // 4] = sec
    u32[at(4) // 4 + 1] = nsec
    return _CDR_LE + buf[:total].tobytes()
