"""Replay of the real nodes: a sim-time graph (hardware_sim, tissue_sim, driver)
is driven by a clock and one trajectory from the test and recorded; then the
driver is replayed from the bag (its pulse trains must be the recorded ones bit
for bit) and so is tissue_sim (tip pose and tissue state within 1e-9).

The nodes are started from their installed executables (``.venv/lib/<pkg>/<exe>``).
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from lifecycle_msgs.msg import Transition
from geometry_msgs.msg import PoseStamped
from lifecycle_msgs.srv import ChangeState
from needle_interfaces.msg import StepPulseTrain
from rosgraph_msgs.msg import Clock
from rosutil import RosGraph, wait_for
from test_recorder import RELIABLE, recording, start_recorder, stop_recorder
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from needle_cli.bag.compare import Tolerances, format_comparisons
from needle_cli.bag.idle import wait_idle
from needle_cli.bag.reading import read_decoded
from needle_cli.link_peer import LinkPeer
from needle_core.chunking import is_link_probe_msg
from needle_cli.bag.replay import NODE_SPECS, compare_replays, replay

PROFILE = "prototype"
RATE = 0.5
TICK_NS = 10_000_000
T_START_NS = 1_000_000_000


def _clock(t_ns: int) -> Clock:
    c = Clock()
    c.clock.sec, c.clock.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    return c


def _trajectory(start_ns: int) -> JointTrajectory:
    # 3 mm of insertion and theta2 = theta3 / 2 = 0.004 rad (the prototype couples them 1:2; reach 0.0109 rad) along a smoothstep in 0.6 s, from rest
    # (the driver wants a velocity for every joint at every point).
    msg = JointTrajectory(joint_names=["insertion", "theta2", "theta3"])
    msg.header.stamp.sec, msg.header.stamp.nanosec = start_ns // 1_000_000_000, start_ns % 1_000_000_000
    duration_s = 0.6
    for i in range(7):
        u = i / 6
        s, ds = u * u * (3 - 2 * u), 6 * u * (1 - u) / duration_s
        pt = JointTrajectoryPoint(positions=[0.003 * s, 0.004 * s, 0.008 * s], velocities=[0.003 * ds, 0.004 * ds, 0.008 * ds])
        pt.time_from_start.sec, pt.time_from_start.nanosec = 0, int(100_000_000 * i)
        msg.points.append(pt)
    return msg


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _within(predicate: Any, *, timeout_s: float) -> bool:
    """Poll ``predicate`` for at most ``timeout_s``; whether it became true (pacing, not a check)."""
    gate = threading.Event()
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        gate.wait(0.002)
    return True


def _activate(graph: RosGraph, name: str) -> None:
    client = graph.wait_for_service(ChangeState, f"/{name}/change_state", timeout_s=30)
    for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        req = ChangeState.Request()
        req.transition.id = tid
        assert graph.call(client, req, timeout_s=20).success


def record_graph_run(graph: RosGraph, bag: Path) -> None:
    params: dict[str, Any] = {"profile": PROFILE, "use_sim_time": True}
    # The recorder first: each node then matches its readers as it creates its writers. Started
    # after them, a writer could match the recorder only after its first message (DDS
    # discovery runs on each side apart), and that message, seen by tissue_sim but not
    # recorded, made the replay's outputs one tick late (seen once, in a fresh clone's run).
    rec = start_recorder(graph, bag)
    procs = [
        graph.spawn("needle_sim", "hardware_sim", params=params),
        graph.spawn("needle_sim", "tissue_sim", params=params),
        graph.spawn("needle_driver", "driver", params={**params, "backend": "sim"}),
    ]
    node = graph.node
    clock_pub = node.create_publisher(Clock, "/clock", RELIABLE)
    clock_pub.publish(_clock(T_START_NS - TICK_NS))
    _activate(graph, "driver")
    traj_pub = node.create_publisher(JointTrajectory, "/needle/joint_trajectory", RELIABLE)
    pulses = graph.collect(StepPulseTrain, "/needle/step_pulses", qos=RELIABLE)
    poses = graph.collect(PoseStamped, "/needle/tip_pose")
    compared = ("/clock", "/needle/joint_trajectory", "/needle/step_pulses", "/needle/joint_states",
                "/needle/tip_pose", "/needle/tissue_state")
    wait_for(lambda: recording(rec, node, compared) and traj_pub.get_subscription_count() >= 2,
             timeout_s=60, what="the graph and the recorder")
    gate = threading.Event()
    late = 0
    for tick in range(150):
        t_ns = T_START_NS + tick * TICK_NS
        clock_pub.publish(_clock(t_ns))
        if tick == 10:
            traj_pub.publish(_trajectory(t_ns + 200_000_000))
        # Every node subscribes to /clock keeping one tick: give the graph the
        # time to take this one (tissue_sim's tip pose stamped with it is the
        # sign: it follows hardware_sim's joint state of this tick) before the next.
        if not _within(lambda: bool(poses) and _ns(poses[-1].header.stamp) >= t_ns, timeout_s=0.5):
            late += 1
        for p in procs:
            wait_idle(p.pid)
        gate.wait(0.005)
    assert late < 10, f"{late} ticks not answered within 0.5 s"
    wait_for(lambda: any(p.last for p in pulses), timeout_s=10, what="the last chunk of the trajectory")
    assert clock_pub.wait_for_all_acked() and traj_pub.wait_for_all_acked()
    report = stop_recorder(rec, signal.SIGTERM)
    assert report["complete"]
    assert all(p.alive() for p in procs), [p.output()[-2000:] for p in procs if not p.alive()]


def _inputs_recorded(bag: Path) -> bool:
    """Every tip pose in the bag has its joint state there too (the first included)."""
    first: dict[str, int] = {}
    count: dict[str, int] = {}
    for rec, msg in read_decoded(bag, topics=["/needle/joint_states", "/needle/tip_pose"]):
        first.setdefault(rec.topic, _ns(msg.header.stamp))
        count[rec.topic] = count.get(rec.topic, 0) + 1
    js, tp = "/needle/joint_states", "/needle/tip_pose"
    return js in first and tp in first and first[js] <= first[tp] and count[js] >= count[tp]


@pytest.fixture(scope="module")
def graph_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # A recording whose first joint state did not reach the recorder (a writer matches a new
    # reader on its own time) is recorded again: the replays compare against the bag, so it
    # must hold every input the node saw.
    for attempt in range(3):
        tmp = tmp_path_factory.mktemp("graph_run")
        with RosGraph(tmp_dir=tmp) as graph:
            record_graph_run(graph, tmp / "bag")
        if _inputs_recorded(tmp / "bag"):
            return tmp / "bag"
    raise AssertionError(f"3 recordings each missed a joint state that tissue_sim answered (last: {tmp / 'bag'})")


def test_driver_replay_is_bit_for_bit(graph_bag: Path) -> None:
    everything = [m for _r, m in read_decoded(graph_bag, topics=["/needle/step_pulses"])]
    # The driver's link probes (answered by hardware_sim) are in the bag but are not compared.
    chunks = [m for m in everything if not is_link_probe_msg(m)]
    assert len(everything) > len(chunks) and chunks and chunks[-1].last and sum(len(c.step_offsets) for c in chunks) > 10
    first = replay(graph_bag, spec=NODE_SPECS["driver"], rate=RATE)
    assert first.params["profile"] == PROFILE and first.params["backend"] == "sim"
    assert first.ok, format_comparisons(first.comparisons)
    assert sum(c.n_identical_bytes for c in first.comparisons) == sum(c.n_recorded for c in first.comparisons) == len(chunks)
    second = replay(graph_bag, spec=NODE_SPECS["driver"], rate=RATE)
    assert all(c.ok for c in compare_replays(first, second))


def test_tissue_sim_replay_matches_within_tolerance(graph_bag: Path) -> None:
    result = replay(graph_bag, spec=NODE_SPECS["tissue_sim"], rate=RATE)
    assert result.ok, format_comparisons(result.comparisons)
    assert all(c.n_recorded > 10 for c in result.comparisons)


def record_wall_time_run(graph: RosGraph, bag: Path) -> None:
    """The driver on wall time, as `needle up` runs it: the bag has no /clock."""
    graph.spawn("needle_driver", "driver", params={"profile": PROFILE, "backend": "sim"})
    _activate(graph, "driver")
    node = graph.node
    LinkPeer(node)  # no hardware_sim: this test answers the driver's link probes in its place
    traj_pub = node.create_publisher(JointTrajectory, "/needle/joint_trajectory", RELIABLE)
    pulses = graph.collect(StepPulseTrain, "/needle/step_pulses", qos=RELIABLE)
    rec = start_recorder(graph, bag)
    wait_for(lambda: recording(rec, node, ("/needle/joint_trajectory", "/needle/step_pulses"))
             and traj_pub.get_subscription_count() >= 2, timeout_s=60, what="the driver and the recorder")
    traj_pub.publish(_trajectory(0))  # stamp 0: start now
    wait_for(lambda: any(p.last for p in pulses), timeout_s=20, what="the last chunk of the trajectory")
    assert traj_pub.wait_for_all_acked()
    assert stop_recorder(rec, signal.SIGTERM)["complete"]


def test_wall_time_bag_replays_on_a_synthesised_clock(tmp_path: Path, ros_graph: RosGraph) -> None:
    bag = tmp_path / "wall"
    record_wall_time_run(ros_graph, bag)
    topics = {raw.topic for raw, _m in read_decoded(bag)}
    assert "/clock" not in topics and "/needle/step_pulses" in topics
    spec = NODE_SPECS["driver"]
    # The replayed driver reads the synthesised clock, which puts each input at
    # its recorded receive time: its stamps and start times then differ from
    # the recorded wall-clock ones by the delivery latency, the 10 ms stream
    # period and the link probe's round trip before the motion from rest (the
    # recording's probe was answered by this busy test process, the replay's by
    # the replay's own peer: one run saw every chunk 33.5 ms
    # later in the recording), and nothing else may differ.
    loose = Tolerances(abs_tol=0.0, rel_tol=0.0, stamp_tol_s=0.06)
    first = replay(bag, spec=spec, tolerances=loose, rate=RATE)
    assert first.ok, format_comparisons(first.comparisons)
    second = replay(bag, spec=spec, tolerances=loose, rate=RATE)
    assert all(c.ok for c in compare_replays(first, second)), format_comparisons(compare_replays(first, second))
