"""`needle record` as its own process over DDS: what is published is in the bag,
byte for byte, after SIGTERM or SIGINT, read back by rosbags and by the
independent mcap + mcap-ros2-support reader; and nothing is lost at 1 kHz.

The 1 kHz run lasts NEEDLE_RECORDER_1KHZ_S seconds (5 by default; the
reliability suite sets 60, or calls :func:`record_at_1khz` itself).
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from needle_interfaces.msg import StepPulseTrain
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from rosutil import PYTHON, NodeProcess, RosGraph, wait_for
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from needle_cli.bag.reading import bag_info, read_decoded, read_mcap

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def start_recorder(graph: RosGraph, bag: Path, *extra: str) -> NodeProcess:
    proc = NodeProcess(
        name="recorder",
        argv=[str(PYTHON), "-m", "needle_cli.main", "record", str(bag), "--json", *extra],
        env=graph.env,
        log_path=graph.tmp_dir / f"recorder.{len(graph.procs)}.log",
    )
    graph.procs.append(proc.start())
    return proc


def subscribed(rec: NodeProcess, *pubs: Any) -> bool:
    """Every publisher has a subscriber (the recorder); fails at once if the recorder died."""
    if not rec.alive():
        raise AssertionError(f"the recorder exited:\n{rec.output()}")
    return all(p.get_subscription_count() >= 1 for p in pubs)


def recording(rec: NodeProcess, node: Any, topics: Any) -> bool:
    """The recorder has subscribed to each of ``topics`` and the graph sees its subscription."""
    if not rec.alive():
        raise AssertionError(f"the recorder exited:\n{rec.output()}")
    out = rec.output()
    return all(f"recording {t} (" in out and any(i.node_name.startswith("needle_recorder")
               for i in node.get_subscriptions_info_by_topic(t)) for t in topics)


def stop_recorder(proc: NodeProcess, sig: int) -> dict[str, Any]:
    proc.signal(sig)
    assert proc.proc is not None
    rc = proc.proc.wait(timeout=20)
    out = proc.output()
    assert rc == 0, out
    return json.loads([line for line in out.splitlines() if line.startswith("{")][-1])


def _messages(n: int) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {"/needle/step_pulses": [], "/needle/joint_states": [], "/clock": [],
                                 "/diagnostics": [], "/needle/driver_events": []}
    for k in range(n):
        sp = StepPulseTrain(motor="stage" if k % 2 else "swim", trajectory_id=7, sequence=k, last=k == n - 1,
                            step_offsets=[1e-3 * (j + 1) + k * 1e-6 for j in range(k % 5)],
                            directions=[1 if j % 2 else -1 for j in range(k % 5)],
                            position_before=10 * k, position_after=10 * k + 3, pulse_width=5e-6)
        sp.header.stamp.sec, sp.header.stamp.nanosec = k, 1000 * k
        out["/needle/step_pulses"].append(sp)
        js = JointState(name=["insertion", "theta2", "theta3"], position=[0.001 * k, 0.01 * k, -0.02 * k])
        out["/needle/joint_states"].append(js)
        c = Clock()
        c.clock.sec, c.clock.nanosec = 100 + k, 5
        out["/clock"].append(c)
        out["/diagnostics"].append(DiagnosticArray(status=[DiagnosticStatus(level=b"\x01", name=f"d{k}", message="warn")]))
        out["/needle/driver_events"].append(String(data=f"event {k}"))
    return out


TYPES = {"/needle/step_pulses": StepPulseTrain, "/needle/joint_states": JointState, "/clock": Clock,
         "/diagnostics": DiagnosticArray, "/needle/driver_events": String}


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "sigint"])
def test_recorded_bag_holds_every_message_as_published(ros_graph: RosGraph, tmp_path: Path, sig: int) -> None:
    n = 40
    node = ros_graph.node
    pubs = {t: node.create_publisher(cls, t, RELIABLE) for t, cls in TYPES.items()}
    ignored = node.create_publisher(String, "/elsewhere/chatter", RELIABLE)
    # A raw subscriber in the test sees the same wire bytes the recorder does.
    wire = {t: ros_graph.collect(cls, t, qos=RELIABLE, raw=True) for t, cls in TYPES.items()}
    bag = tmp_path / "run"
    rec = start_recorder(ros_graph, bag)
    wait_for(lambda: subscribed(rec, *pubs.values()) and all(p.get_subscription_count() >= 2 for p in pubs.values()),
             timeout_s=30, what="the recorder subscribing to every topic")
    msgs = _messages(n)
    for k in range(n):
        for topic, pub in pubs.items():
            pub.publish(msgs[topic][k])
        ignored.publish(String(data="not recorded"))
    for topic, pub in pubs.items():
        assert pub.wait_for_all_acked(), topic
    report = stop_recorder(rec, sig)

    assert report["complete"] and report["received"] == report["written"] == n * len(TYPES)
    info = bag_info(bag)
    assert info.storage == "mcap" and info.version == 9 and info.consistent
    assert {t.topic: (t.count_rosbags, t.count_mcap) for t in info.topics} == {t: (n, n) for t in TYPES}
    assert (bag / "metadata.yaml").is_file()

    # rosbags: the stored bytes are the CDR the publisher sent, in publish order.
    stored: dict[str, list[bytes]] = {t: [] for t in TYPES}
    for raw, decoded in read_decoded(bag):
        stored[raw.topic].append(raw.data)
        if raw.topic == "/needle/step_pulses":
            k = int(decoded.sequence)
            assert decoded.position_after == 10 * k + 3 and len(decoded.step_offsets) == k % 5
    for topic, cls in TYPES.items():
        wait_for(lambda: len(wire[topic]) == n, timeout_s=10, what=f"the test's own copy of {topic}")
        # Byte for byte, up to the CDR's trailing alignment padding, which depends
        # on the delivery path (another process vs this one), not on the content.
        for got, seen in zip(stored[topic], wire[topic], strict=True):
            seen = bytes(seen)
            head, tail = (got, seen) if len(got) <= len(seen) else (seen, got)
            assert tail[: len(head)] == head and len(tail) - len(head) < 8, (topic, got, seen)
            assert set(tail[len(head):]) <= {0}, (topic, got, seen)
        # ... and they decode (with rclpy) to exactly what was published.
        assert [deserialize_message(b, cls) for b in stored[topic]] == msgs[topic], topic

    # mcap + mcap-ros2-support, from the schemas in the file alone.
    by_topic: dict[str, list[Any]] = {t: [] for t in TYPES}
    for topic, _t, _data, decoded in read_mcap(bag):
        by_topic[topic].append(decoded)
    assert [m.clock.sec for m in by_topic["/clock"]] == [100 + k for k in range(n)]
    assert [m.data for m in by_topic["/needle/driver_events"]] == [f"event {k}" for k in range(n)]
    assert [list(m.position) for m in by_topic["/needle/joint_states"]] == [[0.001 * k, 0.01 * k, -0.02 * k] for k in range(n)]
    assert [m.status[0].name for m in by_topic["/diagnostics"]] == [f"d{k}" for k in range(n)]


def record_at_1khz(graph: RosGraph, bag: Path, *, duration_s: float) -> tuple[int, dict[str, Any]]:
    """Publish JointState at 1 kHz for ``duration_s`` into a recorder; return the
    number published and the recorder's report."""
    pub = graph.node.create_publisher(JointState, "/needle/motor_states", RELIABLE)
    rec = start_recorder(graph, bag)
    wait_for(lambda: subscribed(rec, pub), timeout_s=30, what="the recorder subscribing to /needle/motor_states")
    msg = JointState(name=["stage", "swim"], position=[0.0, 0.0])
    period = 1e-3
    t0 = time.monotonic()
    sent = 0
    total = int(round(duration_s / period))
    gate = threading.Event()
    while sent < total:
        # Pace to the 1 kHz schedule (not a wait for delivery: that is the ack below).
        lag = t0 + sent * period - time.monotonic()
        if lag > 0:
            gate.wait(lag)
        msg.position = [float(sent), -float(sent)]
        pub.publish(msg)
        sent += 1
    assert pub.wait_for_all_acked()
    return sent, stop_recorder(rec, signal.SIGTERM)


def test_recorder_loses_nothing_at_1khz(ros_graph: RosGraph, tmp_path: Path) -> None:
    duration_s = float(os.environ.get("NEEDLE_RECORDER_1KHZ_S", "5"))
    bag = tmp_path / "fast"
    sent, report = record_at_1khz(ros_graph, bag, duration_s=duration_s)
    assert report["received"] == report["written"] == sent
    info = bag_info(bag)
    assert [(t.topic, t.count_rosbags, t.count_mcap) for t in info.topics] == [("/needle/motor_states", sent, sent)]
    positions = [m.position[0] for _r, m in read_decoded(bag)]
    assert positions == [float(k) for k in range(sent)]


def test_duration_and_topic_filter(ros_graph: RosGraph, tmp_path: Path) -> None:
    node = ros_graph.node
    wanted = node.create_publisher(String, "/needle/driver_events", RELIABLE)
    other = node.create_publisher(String, "/needle/other", RELIABLE)
    bag = tmp_path / "filtered"
    rec = start_recorder(ros_graph, bag, "--topics", "/needle/driver_events", "--duration", "4")
    wait_for(lambda: subscribed(rec, wanted), timeout_s=30, what="the recorder subscribing")
    for k in range(5):
        wanted.publish(String(data=f"w{k}"))
        other.publish(String(data=f"o{k}"))
    assert wanted.wait_for_all_acked()
    assert other.get_subscription_count() == 0
    assert rec.proc is not None and rec.proc.wait(timeout=30) == 0  # stops by itself
    report = json.loads([line for line in rec.output().splitlines() if line.startswith("{")][-1])
    assert report["received"] == report["written"] == 5
    assert [(t.topic, t.count_rosbags, t.count_mcap) for t in bag_info(bag).topics] == [("/needle/driver_events", 5, 5)]
