"""Field-by-field comparison: tolerances as stated, differences named by path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_cli.bag.compare import (
    Tolerances,
    compare_messages,
    compare_streams,
    flatten,
    format_comparisons,
    parse_tolerances,
)
from needle_cli.bag.types import typestore

STORE = typestore()
T = STORE.types


def pose(x: float, y: float, *, sec: int = 1, nanosec: int = 0) -> object:
    return T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="w"),
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))


def joints(pos: list[float]) -> object:
    return T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
        name=["a", "b", "c"][: len(pos)], position=np.array(pos), velocity=np.zeros(0), effort=np.zeros(0))


def raw(msg: object) -> tuple[bytes, object]:
    return bytes(STORE.serialize_cdr(msg, msg.__msgtype__)), msg  # type: ignore[attr-defined]


def test_flatten_names_every_leaf_and_keeps_times_whole() -> None:
    flat = flatten(pose(0.25, -0.5, sec=3, nanosec=9))
    assert flat["header.stamp"] == (3, 9)
    assert flat["pose.position.x"] == 0.25 and flat["pose.orientation.w"] == 1.0
    assert flat["header.frame_id"] == "w"
    flat = flatten(joints([1.0, 2.0]))
    assert flat["position[len]"] == 2 and flat["position[1]"] == 2.0 and flat["name[0]"] == "a"


def test_float_tolerance_is_abs_plus_rel_times_recorded() -> None:
    tol = Tolerances(abs_tol=1e-6, rel_tol=1e-3)
    # limit at x = 2: 1e-6 + 2e-3
    assert compare_messages(pose(2.0, 0.0), pose(2.0 + 2.0e-3, 0.0), tolerances=tol) == []
    (d,) = compare_messages(pose(2.0, 0.0), pose(2.0 + 2.1e-3, 0.0), tolerances=tol)
    assert d.path == "pose.position.x" and d.tolerance == pytest.approx(2.001e-3)
    assert "> tolerance" in d.describe()


def test_per_field_tolerance_overrides_and_ignores_indices() -> None:
    tol = Tolerances(abs_tol=0.0, rel_tol=0.0, per_field={"position": 0.1})
    assert compare_messages(joints([1.0, 2.0]), joints([1.05, 1.95]), tolerances=tol) == []
    diffs = compare_messages(joints([1.0, 2.0]), joints([1.05, 2.2]), tolerances=tol)
    assert [d.path for d in diffs] == ["position[1]"]


def test_stamp_tolerance_in_seconds() -> None:
    tol = Tolerances(stamp_tol_s=1e-3)
    assert compare_messages(pose(0, 0, sec=1, nanosec=0), pose(0, 0, sec=1, nanosec=999_999), tolerances=tol) == []
    (d,) = compare_messages(pose(0, 0, sec=1), pose(0, 0, sec=1, nanosec=1_000_001), tolerances=tol)
    assert d.path == "header.stamp" and d.recorded == 1.0 and d.replayed == pytest.approx(1.001000001)


def test_nan_equals_nan_but_not_a_number() -> None:
    tol = Tolerances(abs_tol=1.0)
    assert compare_messages(joints([math.nan]), joints([math.nan]), tolerances=tol) == []
    (d,) = compare_messages(joints([math.nan]), joints([0.0]), tolerances=tol)
    assert d.path == "position[0]"


def test_length_and_string_differences_are_reported() -> None:
    diffs = compare_messages(joints([1.0, 2.0]), joints([1.0, 2.0, 3.0]), tolerances=Tolerances())
    paths = [d.path for d in diffs]
    assert "position[len]" in paths and "position[2]" in paths and "name[2]" in paths
    assert next(d for d in diffs if d.path == "position[2]").recorded is None


def canonical(msg: object) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msg.__msgtype__))  # type: ignore[attr-defined]


def test_exact_topic_ignores_padding_bytes_but_not_bits() -> None:
    # A StepPulseTrain with one direction has 3 padding bytes before position_before
    # (offset 73..75 of the CDR with its 4-byte header); a DDS writer leaves them uninitialised.
    msg = T["needle_interfaces/msg/StepPulseTrain"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=""),
        motor="swim", trajectory_id=1, sequence=0, last=False, start_time=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
        step_offsets=np.array([1e-3]), directions=np.array([1], dtype=np.int8), position_before=9, position_after=10,
        pulse_width=2e-5, min_pulse_width=1e-5, min_step_spacing=1e-4, dir_setup=1e-6, dir_hold=1e-6)
    clean = canonical(msg)
    dirty = bytearray(clean)
    # 4 (encapsulation) + 8 (stamp) + 5 (frame_id "") + 3 pad + 9 (motor) + 3 pad + 4 + 4 + 1 (last)
    # + 3 pad + 8 (start_time) + 4 (length) + 4 pad + 8 (step_offsets) + 4 (length) + 1 (directions) = 73
    pad = 73
    assert clean[pad:pad + 3] == b"\x00\x00\x00"
    dirty[pad:pad + 3] = b"\xd3\x6a\x3f"
    assert STORE.deserialize_cdr(bytes(dirty), msg.__msgtype__).position_before == 9
    tol = Tolerances(abs_tol=0.0, rel_tol=0.0, exact_topics=frozenset({"/p"}))
    c = compare_streams("/p", [(clean, msg)], [(bytes(dirty), STORE.deserialize_cdr(bytes(dirty), msg.__msgtype__))],
                        tolerances=tol, canonical=canonical)
    assert c.ok and c.n_identical_bytes == 1
    # without the canonical form the raw bytes decide, and equal values do not save them
    raw_only = compare_streams("/p", [(clean, msg)], [(bytes(dirty), msg)], tolerances=tol)
    assert not raw_only.ok and raw_only.mismatches[0][1][0].path == "<bits>"
    # -0.0 equals 0.0 as a number but not bit for bit
    neg = T["needle_interfaces/msg/StageLoad"](header=msg.header, force=-0.0, velocity=0.0)
    pos = T["needle_interfaces/msg/StageLoad"](header=msg.header, force=0.0, velocity=0.0)
    c = compare_streams("/p", [(canonical(neg), neg)], [(canonical(pos), pos)], tolerances=tol, canonical=canonical)
    assert not c.ok and c.mismatches[0][1][0].path == "<bits>"


def test_exact_topic_demands_identical_bits() -> None:
    tol = Tolerances(abs_tol=1.0, exact_topics=frozenset({"/t"}))
    a, b = raw(pose(1.0, 0.0)), raw(pose(1.0 + 1e-12, 0.0))
    exact = compare_streams("/t", [a], [b], tolerances=tol)
    assert not exact.ok and exact.mismatches[0][1][0].tolerance == 0.0
    loose = compare_streams("/u", [a], [b], tolerances=tol)
    assert loose.ok and loose.n_identical_bytes == 0
    same = compare_streams("/t", [a, a], [a, a], tolerances=tol)
    assert same.ok and same.n_identical_bytes == 2


def test_count_mismatch_fails_and_is_printed() -> None:
    a = raw(pose(1.0, 0.0))
    c = compare_streams("/t", [a, a], [a], tolerances=Tolerances())
    assert not c.ok and c.n_compared == 1
    text = format_comparisons([c])
    assert "MISMATCH" in text and "count differs: -1 messages" in text


def test_parse_tolerances() -> None:
    base = Tolerances(exact_topics=frozenset({"/x"}))
    tol = parse_tolerances(["abs=1e-3", "rel=0", "stamp=0.01", "pose.position.x=0.5"], base=base)
    assert (tol.abs_tol, tol.rel_tol, tol.stamp_tol_s) == (1e-3, 0.0, 0.01)
    assert tol.per_field == {"pose.position.x": 0.5} and tol.exact_topics == {"/x"}
    for bad in ("abs", "abs=x", "rel=-1", "=3", "stamp=nan"):
        with pytest.raises(ValueError):
            parse_tolerances([bad], base=base)
