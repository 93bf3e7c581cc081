"""``/needle/joint_trajectory`` read from its serialised bytes (the driver's subscription is raw).

rclpy turns every received point into a Python ``JointTrajectoryPoint`` with its
``Duration``: 0.7 ms for the 81 points of a closed-loop correction, as much as a
third of what the correction costs the driver. The points of a trajectory the
planner sends all have the same shape (positions and velocities for every joint;
accelerations for every joint or none), so from the second point on they lie at
one stride in the CDR stream: their fields are gathered with numpy at once.

Anything else (another shape, another encapsulation, a short or inconsistent
buffer) is deserialised by rclpy and converted as a message
(:func:`~needle_driver.conversions.trajectory_from_msg`): the same data, and
the same messages for what is wrong with it, either way.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

from needle_core.actuation import JointTrajectoryData

__all__ = ["trajectory_from_cdr", "WireError"]

_CDR_LE = b"\x00\x01"  # encapsulation: plain CDR, little endian (what Fast DDS sends on this host)
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


class WireError(ValueError):
    """The bytes are no JointTrajectory (a short or inconsistent buffer)."""


class _Irregular(Exception):
    """Not of the shape read here: left to rclpy."""


class _Reader:
    """Sequential reads of a CDR payload (offsets from its start, as CDR aligns them)."""

    def __init__(self, payload: memoryview) -> None:
        self.buf, self.off = payload, 0

    def align(self, n: int) -> None:
        self.off += (-self.off) % n

    def u32(self, what: str) -> int:
        self.align(4)
        if self.off + 4 > len(self.buf):
            raise WireError(f"{what}: the message ends at byte {len(self.buf)}")
        (v,) = _U32.unpack_from(self.buf, self.off)
        self.off += 4
        return int(v)

    def string(self, what: str) -> str:
        n = self.u32(what)
        if n == 0:
            raise _Irregular(what)  # CDR counts the terminating NUL: rclpy decides what this is
        if self.off + n > len(self.buf):
            raise WireError(f"{what}: a string of {n} bytes at byte {self.off} does not fit")
        raw = bytes(self.buf[self.off:self.off + n - 1])
        self.off += n
        return raw.decode("utf-8")

    def point_layout(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """Skip one JointTrajectoryPoint: its four sequence lengths and its field offsets."""
        start = self.off
        counts, offsets = [], []
        for field in ("positions", "velocities", "accelerations", "effort"):
            offsets.append(self.off - start + (-self.off) % 4)  # where the length is
            n = self.u32(field)
            if n:
                self.align(8)
            offsets.append(self.off - start)  # where the values are
            counts.append(n)
            self.off += 8 * n
            if self.off > len(self.buf):
                raise WireError(f"{field}: {n} values run past the message's end")
        self.align(4)
        offsets.append(self.off - start)  # time_from_start
        self.off += 8
        if self.off > len(self.buf):
            raise WireError("time_from_start: past the message's end")
        return tuple(counts), tuple(offsets)


def trajectory_from_cdr(raw: bytes) -> tuple[JointTrajectoryData, float | None] | None:
    """``(trajectory, start)`` as ``trajectory_from_msg`` and ``start_from_msg`` give them,
    or None when the bytes are not of the regular shape read here (then deserialise them).

    Raises
    ------
    WireError, UnicodeDecodeError
        Bytes that cannot be a JointTrajectory (cut short, a string that does not fit).
    """
    if len(raw) < 12 or raw[:2] != _CDR_LE:
        return None
    try:
        return _read(_Reader(memoryview(raw)[4:]))
    except _Irregular:
        return None


def _read(r: _Reader) -> tuple[JointTrajectoryData, float | None] | None:
    sec, nsec = _TIME.unpack_from(r.buf, 0)
    r.off = 8
    r.string("header.frame_id")
    n_names = r.u32("joint_names")
    if n_names == 0 or n_names > 64:
        return None
    names = tuple(r.string(f"joint_names[{i}]") for i in range(n_names))
    k = r.u32("points")
    if k < 2:
        return None
    r.align(4)
    s0 = r.off
    counts0, rel0 = r.point_layout()
    s1 = r.off
    counts1, rel1 = r.point_layout()
    size = r.off - s1
    n_pos, n_vel, n_acc, _ = counts1  # efforts: not read (trajectory_from_msg ignores them too)
    # Point 0 may sit at another phase of the 8-byte alignment; from point 1 on, a size that is
    # a multiple of 8 puts every point at the same phase, so at one stride.
    if not (counts0 == counts1 and n_pos == n_vel == n_names and n_acc in (0, n_names)
            and size % 8 == 0 and s1 + size * (k - 1) <= len(r.buf)):
        return None
    payload = np.zeros(-(-len(r.buf) // 8) * 8, dtype=np.uint8)
    payload[:len(r.buf)] = np.frombuffer(r.buf, dtype=np.uint8)
    u32, i32, f64 = payload.view("<u4"), payload.view("<i4"), payload.view("<f8")
    starts = s1 + size * np.arange(k - 1, dtype=np.int64)

    def at(field: int) -> NDArray[np.int64]:
        """Offsets of field ``field`` of every point (see ``_Reader.point_layout``)."""
        return np.concatenate(([s0 + rel0[field]], starts + rel1[field]))

    lengths = np.stack([u32[at(2 * j) // 4] for j in range(4)], axis=1)
    if np.any(lengths != np.asarray(counts1)):
        return None  # a point of another shape further on
    cols = np.arange(n_names)

    def values(field: int) -> NDArray[np.float64]:
        return np.array(f64[(at(field) // 8)[:, None] + cols])

    t_at = at(8) // 4
    t_s = i32[t_at].astype(np.float64) + 1e-9 * u32[t_at + 1].astype(np.float64)
    start = sec + 1e-9 * nsec
    traj = JointTrajectoryData(joint_names=names, t_s=t_s, positions=values(1), velocities=values(3),
                               accelerations=values(5) if n_acc else None)
    return traj, (start if start > 0.0 else None)
