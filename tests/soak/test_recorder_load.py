"""The recorder (``needle record BAG``) under 1 kHz of messages for 60 s.

A load generator (tests/faults/peers/rate_publisher.py) publishes 60 000
numbered std_msgs/Header messages at 1 kHz, reliable, once the recorder has
subscribed. Right after the last one the recorder gets SIGTERM (what a
service manager or ``needle up``'s shutdown sends). It must exit 0, leave a
complete bag (metadata.yaml), report received == written == sent, and the bag
itself, read independently with rosbags, must hold every message number
0..59 999 exactly once.
"""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest
from std_msgs.msg import String

from rig_harness import PEERS, VENV, Tap, ros_env, wait_for

RATE_HZ = 1000.0
DURATION_S = 60.0
TOPIC = "/needle/soak_load"


@pytest.mark.timeout(400)
def test_recorder_loses_nothing_at_1khz_and_survives_sigterm(ros_graph: Any, tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "soak_bag"
    env = ros_env(ros_graph.domain_id)
    rec_out = open(tmp_path / "record.out", "wb")
    rec_err = open(tmp_path / "record.err", "wb")
    recorder = subprocess.Popen([str(VENV / "bin" / "needle"), "record", str(bag), "--topics", TOPIC, "--json"],
                                env=env, stdout=rec_out, stderr=rec_err, start_new_session=True)
    stats = Tap(ros_graph.node, String, "/fault/load_stats", reliable=True)
    load = ros_graph.spawn_python(PEERS / "rate_publisher.py", "--topic", TOPIC, "--rate-hz", str(RATE_HZ),
                                  "--duration", str(DURATION_S), "--subscribers", "1", name="rate_publisher")
    try:
        wait_for(lambda: stats.count > 0 or recorder.poll() is not None, timeout_s=DURATION_S + 60.0,
                 what="the load generator's last message", interval_s=0.2)
        assert recorder.poll() is None, f"the recorder exited early: {(tmp_path / 'record.err').read_text()}"
        sent = json.loads(stats.last().data)
        recorder.send_signal(signal.SIGTERM)
        code = recorder.wait(timeout=30.0)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
        rec_out.close()
        rec_err.close()
        load.stop()
    out = (tmp_path / "record.out").read_text()
    assert code == 0, f"needle record exited {code}: {out}\n{(tmp_path / 'record.err').read_text()[-2000:]}"
    assert (bag / "metadata.yaml").is_file(), "no metadata.yaml: the bag was not closed"
    report = json.loads(out)
    n = int(sent["sent"])
    assert n == int(RATE_HZ * DURATION_S)
    print(f"recorder: sent {n} in {sent['elapsed_s']:.1f} s ({sent['late']} late), "
          f"received {report['received']}, written {report['written']}")
    assert report["received"] == report["written"] == n, report

    seen: list[int] = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == TOPIC]
        for conn, _, raw in reader.messages(connections=conns):
            seen.append(int(reader.deserialize(raw, conn.msgtype).frame_id))
    assert len(seen) == n, f"the bag holds {len(seen)} messages on {TOPIC}, {n} were sent"
    assert sorted(seen) == list(range(n)), "the bag's message numbers are not exactly 0..n-1"
