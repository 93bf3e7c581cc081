"""The recorder core: raw bytes in, a complete rosbag2/MCAP bag out, with counts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import WriterError

from needle_cli.bag.reading import bag_info, metadata, read_mcap, read_raw
from needle_cli.bag.recorder import Recorder
from needle_cli.bag.types import typestore

STORE = typestore()
T = STORE.types


def chunk(k: int) -> bytes:
    msg = T["needle_interfaces/msg/StepPulseTrain"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=0), frame_id=""),
        motor="stage", trajectory_id=1, sequence=k, last=False,
        start_time=T["builtin_interfaces/msg/Time"](sec=k, nanosec=5), step_offsets=np.arange(k, dtype=np.float64) * 1e-3,
        directions=np.ones(k, dtype=np.int8), position_before=0, position_after=k, pulse_width=2e-5,
        min_pulse_width=1e-5, min_step_spacing=1e-4, dir_setup=1e-6, dir_hold=1e-6)
    return bytes(STORE.serialize_cdr(msg, msg.__msgtype__))


def test_bytes_are_stored_as_given_and_counted(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    # Trailing alignment padding as a DDS writer may send it: kept, not re-encoded.
    payloads = [chunk(k) + b"\x00" * (k % 4) for k in range(6)]
    with Recorder(bag, custom_data={"needle.target": "0.2,0.001"}) as rec:
        assert rec.add_topic("/needle/step_pulses", "needle_interfaces/msg/StepPulseTrain")
        for k, p in enumerate(payloads):
            assert rec.write("/needle/step_pulses", p, 1_000 + k)
    stats = rec.close()  # idempotent
    assert stats.received == stats.written == 6 and stats.complete
    assert [m.data for m in read_raw(bag)] == payloads
    assert [m[2] for m in read_mcap(bag)] == payloads
    assert [m[3].sequence for m in read_mcap(bag)] == list(range(6))
    meta = metadata(bag)
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    assert meta["custom_data"]["needle.target"] == "0.2,0.001"
    assert json.loads(meta["custom_data"]["needle.recorder"])["written"] == 6
    assert meta["topics_with_message_count"][0]["topic_metadata"]["type_description_hash"] == STORE.hash_rihs01(
        "needle_interfaces/msg/StepPulseTrain")


def test_undeclared_unknown_and_late_messages_are_received_not_written(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "b").open()
    assert not rec.add_topic("/x", "no_such_pkg/msg/Nothing")
    rec.add_topic("/needle/step_pulses", "needle_interfaces/msg/StepPulseTrain")
    assert not rec.write("/x", b"\x00\x01\x00\x00", 1)
    assert not rec.write("/never_declared", b"\x00\x01\x00\x00", 2)
    assert rec.write("/needle/step_pulses", chunk(1), 3)
    stats = rec.close()
    assert not rec.write("/needle/step_pulses", chunk(2), 4)
    by = {t.topic: t for t in stats.topics}
    assert (by["/x"].received, by["/x"].written) == (1, 0) and "unknown" in by["/x"].note
    assert (by["/never_declared"].received, by["/never_declared"].written) == (1, 0)
    assert not stats.complete and stats.received == 3 and stats.written == 1
    info = bag_info(tmp_path / "b")
    assert info.consistent and [(t.topic, t.count_rosbags) for t in info.topics] == [("/needle/step_pulses", 1)]


def test_never_overwrites_a_bag(tmp_path: Path) -> None:
    (tmp_path / "b").mkdir()
    with pytest.raises(WriterError):
        Recorder(tmp_path / "b")
