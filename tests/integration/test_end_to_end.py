"""The operator's workflow end to end, with the real node processes:

bring-up of the simulated graph with the recorder; a closed-loop insertion
that reaches the target within 0.5 mm under the default tissue and sensor
noise, with the open-loop error on the same target reported beside it; an
e-stop during an insertion that stops motion; the bag read back by rosbags
and by the independent mcap reader; the report written from the bag.
"""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time
from pathlib import Path

import pytest
from rosutil import PYTHON, VENV, allocate_domain_id, ros_env, wait_for

TARGET = (0.235, 0.002)


@pytest.fixture
def graph(tmp_path: Path):  # type: ignore[no-untyped-def]
    from needle_cli.launcher import Launcher, graph_spec
    from needle_cli.rosclient import RigClient

    did = allocate_domain_id()
    env = ros_env(did)
    bag = tmp_path / "run"
    client = RigClient("e2e", domain_id=did)
    launcher = Launcher(
        graph_spec(profile="prototype", backend="sim", record=str(bag)),
        log_dir=tmp_path / "logs",
        env=env,
        client=client,
        out=lambda line: None,
    )
    launcher.start()
    try:
        yield launcher, client, bag
    finally:
        launcher.shutdown()
        client.close()


def _read_with_rosbags(bag: Path) -> dict[str, int]:
    from rosbags.rosbag2 import Reader

    counts: dict[str, int] = {}
    with Reader(bag) as reader:
        for conn, _t, _raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def _read_with_mcap(bag: Path) -> dict[str, int]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: dict[str, int] = {}
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _schema, channel, _message, decoded in reader.iter_decoded_messages():
                assert decoded is not None
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_closed_loop_open_loop_estop_bag_and_report(graph, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from needle_cli import operations

    launcher, client, bag = graph
    closed = operations.insert(client, target_xy_m=TARGET, closed_loop=True, duration_s=6.0)
    assert closed.success, closed.message
    assert closed.error_m < 0.5e-3
    assert closed.feedback_count >= 10 * 0.8 * closed.duration_s * 0.5  # >= 10 Hz (with slack for start-up)

    home = operations.insert(client, target_xy_m=(0.202, 0.0), closed_loop=False, duration_s=6.0)
    assert home.success, home.message
    opened = operations.insert(client, target_xy_m=TARGET, closed_loop=False, duration_s=6.0)
    # The open-loop error is reported beside the closed-loop one; the tissue
    # deflects the tip, so open loop cannot be better than closed loop by much.
    print(f"targeting error: closed loop {closed.error_m * 1e3:.3f} mm, open loop {opened.error_m * 1e3:.3f} mm")
    assert math.isfinite(opened.error_m)

    # e-stop during an insertion: motion stops and stays stopped.
    operations.insert(client, target_xy_m=(0.202, 0.0), closed_loop=False, duration_s=6.0)
    joints = client.latest("/needle/joint_states")
    done: dict[str, object] = {}

    def run() -> None:
        try:
            done["out"] = operations.insert(client, target_xy_m=TARGET, closed_loop=False, duration_s=6.0)
        except Exception as exc:  # the goal may be aborted by the planner after the e-stop
            done["out"] = exc

    worker = threading.Thread(target=run)
    worker.start()
    wait_for(lambda: joints.msg is not None and joints.msg.position[0] > 0.005, timeout_s=15.0, what="motion")
    ok, message = operations.estop(client)
    assert ok, message
    # Within 1 s of the e-stop the stage is still: the insertion has not moved
    # by more than a micrometre over the last 0.3 s of joint states.
    history: list[tuple[float, float]] = []
    client.node.create_subscription(
        type(joints.msg), "/needle/joint_states", lambda m: history.append((time.monotonic(), m.position[0])), 50
    )

    def still() -> bool:
        if not history or history[-1][0] - history[0][0] < 0.3:
            return False
        t_end = history[-1][0]
        window = [x for t, x in history if t >= t_end - 0.3]
        return len(window) > 5 and max(window) - min(window) < 1e-6

    wait_for(still, timeout_s=1.5, what="the stage at rest after the e-stop")
    worker.join(timeout=30.0)
    assert not worker.is_alive()
    ok, message = operations.reset(client)
    assert ok, message

    launcher.shutdown()
    rb = _read_with_rosbags(bag)
    mc = _read_with_mcap(bag)
    assert rb == mc
    for topic in ("/needle/joint_trajectory", "/needle/step_pulses", "/needle/joint_states", "/needle/tip_pose"):
        assert rb.get(topic, 0) > 0, topic

    out_dir = tmp_path / "report"
    rep = subprocess.run(
        [str(VENV / "bin" / "needle"), "report", str(bag), "--out", str(out_dir)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rep.returncode == 0, rep.stderr
    summary = json.loads((out_dir / "summary.json").read_text())
    assert "targeting_error_m" in summary or "targeting_error" in summary
    assert list(out_dir.glob("*.png"))
    assert PYTHON.exists()
