"""needle_cli.shm_clean: only Fast DDS file groups that no process holds are removed."""

from __future__ import annotations

import mmap
import os
import time
from pathlib import Path

from needle_cli.shm_clean import clean_stale, group_key
from rosutil import RosGraph, wait_for

PORT = ("fastdds_port7411", "fastdds_port7411_el", "sem.fastdds_port7411_mutex")
SEGMENT = ("fastdds_0123456789abcdef", "fastdds_0123456789abcdef_el")
MAPPED = ("fastdds_port7413", "sem.fastdds_port7413_mutex")
OTHER = ("fastdds_port7415_sl", "fastdds_port7415")


def _make(d: Path, names: tuple[str, ...]) -> None:
    for n in names:
        (d / n).write_bytes(b"\0" * 4096)


def test_group_keys_join_a_ports_and_a_segments_files_and_leave_others_alone() -> None:
    assert {group_key(n) for n in PORT} == {"fastdds_port7411"}
    assert {group_key(n) for n in SEGMENT} == {"fastdds_0123456789abcdef"}
    assert group_key("lttng-ust-wait-6") is None
    assert group_key("fastdds_port12_extra") is None


def test_only_groups_no_process_holds_are_removed(tmp_path: Path) -> None:
    for names in (PORT, SEGMENT, MAPPED, OTHER):
        _make(tmp_path, names)
    (tmp_path / "unrelated").write_bytes(b"x")
    opened = open(tmp_path / SEGMENT[1], "rb")  # a lock file held open: the segment is in use
    with open(tmp_path / MAPPED[0], "r+b") as f:
        mapped = mmap.mmap(f.fileno(), 4096)  # a port mapped (its file closed): in use
    try:
        report = clean_stale(tmp_path, now_s=time.time() + 60.0)
    finally:
        opened.close()
        mapped.close()
    left = set(os.listdir(tmp_path))
    assert left == {*SEGMENT, *MAPPED, "unrelated"}
    assert set(report.removed) == {*PORT, *OTHER}
    assert (report.groups_removed, report.groups_in_use) == (2, 2)


def test_files_younger_than_min_age_are_kept(tmp_path: Path) -> None:
    _make(tmp_path, PORT)
    report = clean_stale(tmp_path, min_age_s=30.0)
    assert report.removed == () and set(os.listdir(tmp_path)) == set(PORT)


def test_a_live_graph_keeps_its_files_and_still_talks_after_a_clean(ros_graph: RosGraph) -> None:
    """The files this process and a spawned node map survive, and the node's messages still come."""
    from sensor_msgs.msg import JointState

    shm = Path("/dev/shm")
    got: list[float] = []
    ros_graph.node.create_subscription(JointState, "/needle/joint_states", lambda _m: got.append(time.monotonic()), 10)
    node = ros_graph.spawn("needle_sim", "hardware_sim")
    wait_for(lambda: got, timeout_s=20.0, what="hardware_sim's joint states")

    def held(pid: int | str) -> set[str]:
        with open(f"/proc/{pid}/maps") as maps:
            return {line.rsplit("/", 1)[-1].strip() for line in maps if "/dev/shm/fastdds" in line}

    assert node.proc is not None
    before = held("self") | held(node.proc.pid)
    assert before, "no Fast DDS shared memory mapped (is the transport on?)"
    clean_stale(shm, now_s=time.time() + 3600.0)
    assert sorted(n for n in before if not (shm / n).exists()) == []
    after = time.monotonic()
    wait_for(lambda: got[-1] > after, timeout_s=5.0, what="a joint state after the clean")
