"""record -> replay -> compare, with a deterministic sim-time peer shaped like
the driver (tests/integration/peers/replay_peer.py, a fixture): the replayed
pulse trains are the recorded ones bit for bit, and a changed parameter is
caught field by field with a non-zero exit status."""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from needle_interfaces.msg import StepPulseTrain
from rosgraph_msgs.msg import Clock
from rosutil import RosGraph, wait_for
from test_recorder import RELIABLE, recording, start_recorder, stop_recorder
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from needle_cli.bag.compare import Tolerances, format_comparisons
from needle_cli.bag.idle import wait_idle
from needle_cli.bag.reading import read_decoded
from needle_cli.bag.replay import NODE_SPECS, replay
from needle_cli.main import main as needle

PEER = Path(__file__).resolve().parent / "peers" / "replay_peer.py"
N_TRAJECTORIES = 3
TICKS = 80
# Replay slower than recorded: the node's clock ticks are paced, not acknowledged.
RATE = 0.5


def _trajectory(k: int) -> JointTrajectory:
    msg = JointTrajectory(joint_names=["insertion", "theta2"])
    for i in range(4 + k):
        pt = JointTrajectoryPoint(positions=[0.001 * i * (k + 1), 0.01 * ((-1) ** i) * i])
        pt.time_from_start.sec, pt.time_from_start.nanosec = i // 2, 250_000_000 * (i % 2)
        msg.points.append(pt)
    return msg


def record_peer_run(graph: RosGraph, bag: Path) -> None:
    """Run the peer on sim time as 'driver', feed it clock and trajectories, record."""
    peer = graph.spawn_python(PEER, "--ros-args", "-r", "__node:=driver", "-p", "use_sim_time:=true",
                              "-p", "gain:=1.0", name="peer")
    node = graph.node
    client = graph.wait_for_service(ChangeState, "/driver/change_state")
    for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        req = ChangeState.Request()
        req.transition.id = tid
        assert graph.call(client, req).success
    clock_pub = node.create_publisher(Clock, "/clock", RELIABLE)
    traj_pub = node.create_publisher(JointTrajectory, "/needle/joint_trajectory", RELIABLE)
    pulses = graph.collect(StepPulseTrain, "/needle/step_pulses", qos=RELIABLE)
    rec = start_recorder(graph, bag)
    wait_for(lambda: recording(rec, node, ("/clock", "/needle/joint_trajectory", "/needle/step_pulses"))
             and traj_pub.get_subscription_count() >= 2 and clock_pub.get_subscription_count() >= 2,
             timeout_s=30, what="peer and recorder subscribed")
    gate = threading.Event()
    # Sim time from 1 s in 10 ms ticks; after each one (and after each trajectory)
    # wait until the peer is idle: like every rclpy node it keeps one /clock tick,
    # so a tick sent while it is busy would merge with the previous one.
    for tick in range(TICKS):
        t_ns = 1_000_000_000 + tick * 10_000_000
        c = Clock()
        c.clock.sec, c.clock.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        clock_pub.publish(c)
        wait_idle(peer.pid)  # the tick is taken before anything else is sent
        if tick % 25 == 10 and tick // 25 < N_TRAJECTORIES:
            traj_pub.publish(_trajectory(tick // 25))
            wait_idle(peer.pid)
        gate.wait(0.02)
    wait_for(lambda: len(pulses) == 2 * N_TRAJECTORIES, timeout_s=10, what="every chunk from the peer")
    assert clock_pub.wait_for_all_acked() and traj_pub.wait_for_all_acked()
    report = stop_recorder(rec, signal.SIGTERM)
    assert report["complete"]
    assert peer.alive()


@pytest.fixture(scope="module")
def peer_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One recording of the peer on sim time, shared by the tests of this module (read only)."""
    tmp = tmp_path_factory.mktemp("peer_run")
    with RosGraph(tmp_dir=tmp) as graph:
        record_peer_run(graph, tmp / "bag")
    return tmp / "bag"


def test_replayed_pulse_trains_are_the_recorded_ones_bit_for_bit(peer_bag: Path) -> None:
    recorded = [m for _r, m in read_decoded(peer_bag, topics=["/needle/step_pulses"])]
    assert len(recorded) == 2 * N_TRAJECTORIES
    result = replay(peer_bag, spec=NODE_SPECS["driver"], executable=PEER, rate=RATE)
    assert result.params["gain"] == 1.0 and result.params["chunk_period_s"] == 0.05  # from the bag
    # compared per motor: the two streams of /needle/step_pulses
    assert [c.topic for c in result.comparisons] == ["/needle/step_pulses[motor=stage]", "/needle/step_pulses[motor=swim]"]
    for cmp in result.comparisons:
        assert cmp.n_recorded == cmp.n_replayed == cmp.n_identical_bytes == N_TRAJECTORIES
    assert result.ok, result.summary()
    assert not result.waits_timed_out


def test_changed_parameter_is_reported_field_by_field(peer_bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = needle(["replay", str(peer_bag), "--node", "driver", "--executable", str(PEER), "--param", "gain=1.5", "--rate", str(RATE), "--json"])
    assert rc == 1
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert not out["ok"] and out["params"]["gain"] == 1.5
    assert [t["topic"] for t in out["topics"]] == ["/needle/step_pulses[motor=stage]", "/needle/step_pulses[motor=swim]"]
    for topic in out["topics"]:
        assert topic["recorded"] == topic["replayed"] == N_TRAJECTORIES and topic["bit_identical"] == 0
    topic = out["topics"][0]
    fields = {d["field"] for d in topic["differences"]}
    # gain scales the offsets of points at t > 0 only; offset 0 is 1e-4 * 0 = 0 in both.
    assert "step_offsets[1]" in fields and "step_offsets[0]" not in fields
    d = next(d for d in topic["differences"] if d["message"] == 0 and d["field"] == "step_offsets[1]")
    assert d["recorded"] == pytest.approx(0.25 + 1e-4) and d["replayed"] == pytest.approx(1.5 * 0.25 + 1e-4)
    assert d["tolerance"] == 0.0


def test_two_replays_are_identical_bit_for_bit(peer_bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = needle(["replay", str(peer_bag), "--node", "driver", "--executable", str(PEER), "--rate", str(RATE),
                 "--determinism", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0, out
    assert out["determinism"] == {"ok": True, "topics": {"/needle/step_pulses": {
        "identical": 2 * N_TRAJECTORIES, "first": 2 * N_TRAJECTORIES, "second": 2 * N_TRAJECTORIES}}}


def test_loose_tolerance_accepts_what_exact_replay_rejects(peer_bag: Path) -> None:
    spec = NODE_SPECS["driver"]
    loose = Tolerances(abs_tol=0.3, rel_tol=0.0)
    result = replay(peer_bag, spec=spec, tolerances=loose, params={"gain": 1.1}, executable=PEER, rate=RATE)
    # The last point of the longest trajectory (3 + 2 points) is at t = 2.5 s:
    # 1.1 t - t is at most 0.25 s < 0.3 s, so every field is within tolerance.
    assert result.ok, format_comparisons(result.comparisons)
    assert all(c.n_identical_bytes == 0 for c in result.comparisons)
