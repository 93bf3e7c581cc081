"""What a replay feeds and what it expects back: the ROS-free half of replay.

For one node under test, the bag's messages are split into the node's inputs
(its input topics and ``/clock``), fed in recorded order, and the node's
recorded outputs, compared afterwards. After input event ``i`` the replayer
waits until the node has produced as many outputs as the recording holds
before input ``i + 1``: the node's outputs are its acknowledgement that an
input was handled (a node cannot acknowledge a ``/clock`` tick, so the clock
is paced at the recorded intervals instead).

Outputs recorded before the first input (clock or topic) are not expected: the node under test
is started fresh, and what it published before its first recorded input
belongs to a start-up the replay does not reproduce.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, NamedTuple

from needle_core.chunking import is_link_probe_msg

from .compare import Tolerances
from .reading import RawMessage
from .types import typestore

__all__ = ["CLOCK_TOPIC", "NodeSpec", "NODE_SPECS", "ReplayPlan", "plan_replay", "synthesize_clock", "clock_message"]

CLOCK_TOPIC = "/clock"


@dataclass(frozen=True)
class NodeSpec:
    """One replayable node: how to start it, what it reads and what it writes.

    Attributes
    ----------
    name : str
        Its node name on the graph; its parameters are stored in the bag under
        ``needle.params./<name>``.
    package, executable : str
        Started from ``<prefix>/lib/<package>/<executable>``.
    inputs : tuple of str
        Topics replayed into it (``/clock`` is always added).
    outputs : tuple of str
        Topics collected from it and compared with the recording.
    tolerances : Tolerances
        Default comparison tolerances (``--tolerance`` adjusts them).
    lifecycle : bool
        Configure and activate it before feeding (a lifecycle node).
    stream_keys : mapping of topic to field name
        A topic that carries several independent streams is compared stream by
        stream, split by this field (the driver's chunks of the two motors
        interleave in an order that depends on timer phase, not on content).
    not_outputs : mapping of topic to predicate
        Messages on an output topic that are not answers to the inputs, by a test of
        the decoded message: neither expected nor compared (the driver's link probes,
        whose number depends on when the readers matched).
    answers_link : bool
        The replay answers the node's link probes on ``/needle/step_link``, as
        hardware_sim does (``needle_driver.link``): without an answer the driver
        starts no motion.
    """

    name: str
    package: str
    executable: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    tolerances: Tolerances = field(default_factory=Tolerances)
    lifecycle: bool = False
    stream_keys: Mapping[str, str] = field(default_factory=dict)
    not_outputs: Mapping[str, Callable[[Any], bool]] = field(default_factory=dict)
    answers_link: bool = False


NODE_SPECS: Mapping[str, NodeSpec] = {
    # The driver's pulse trains must be the same bit for bit: replay determinism.
    "driver": NodeSpec(
        name="driver",
        package="needle_driver",
        executable="driver",
        inputs=("/needle/joint_trajectory",),
        outputs=("/needle/step_pulses",),
        tolerances=Tolerances(abs_tol=0.0, rel_tol=0.0, stamp_tol_s=0.0, exact_topics=frozenset({"/needle/step_pulses"})),
        lifecycle=True,
        stream_keys={"/needle/step_pulses": "motor"},
        not_outputs={"/needle/step_pulses": is_link_probe_msg},
        answers_link=True,
    ),
    # The tissue model is deterministic for a given seed; 1e-9 m / N absolute
    # covers a different summation order, nothing physical.
    "tissue_sim": NodeSpec(
        name="tissue_sim",
        package="needle_sim",
        executable="tissue_sim",
        inputs=("/needle/joint_states",),
        outputs=("/needle/tip_pose", "/needle/tissue_state"),
        tolerances=Tolerances(abs_tol=1e-9, rel_tol=1e-9, stamp_tol_s=0.0),
    ),
    # Only the planner's topic-driven behaviour replays (re-planning from the
    # tip pose); an Insert goal is a service exchange, not a recorded topic.
    "planner": NodeSpec(
        name="planner",
        package="needle_planner",
        executable="planner",
        inputs=("/needle/tip_pose", "/needle/joint_states"),
        outputs=("/needle/joint_trajectory",),
        tolerances=Tolerances(abs_tol=1e-9, rel_tol=1e-9, stamp_tol_s=0.0),
    ),
}


class ReplayPlan(NamedTuple):
    """Inputs in feed order, the outputs expected, and the acknowledgement counts.

    ``expected_after[i]`` is the number of outputs (all output topics together)
    recorded before input ``i + 1``; the last entry is the total.
    """

    events: tuple[RawMessage, ...]
    expected: Mapping[str, tuple[RawMessage, ...]]
    expected_after: tuple[int, ...]
    skipped_before_first_input: int

    @property
    def n_expected(self) -> int:
        return sum(len(v) for v in self.expected.values())


def clock_message(t_ns: int) -> RawMessage:
    """A ``/clock`` message for sim time ``t_ns``, logged at ``t_ns``."""
    store = typestore()
    time_t = store.types["builtin_interfaces/msg/Time"]
    clock_t = store.types["rosgraph_msgs/msg/Clock"]
    msg = clock_t(clock=time_t(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000))
    return RawMessage(CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", t_ns, bytes(store.serialize_cdr(msg, clock_t.__msgtype__)))


def synthesize_clock(events: list[RawMessage], *, end_ns: int, clock_hz: float) -> list[RawMessage]:
    """Interleave ``/clock`` ticks with ``events`` for a bag recorded without one.

    Sim time is the bag's log time (as ``ros2 bag play --clock`` does): a tick
    every ``1 / clock_hz`` from one period before the first input to ``end_ns``,
    plus a tick at each input's own log time, published just before it, so the
    node's clock reads the recorded receive time when the input arrives.
    """
    period = int(round(1e9 / clock_hz))
    out: list[RawMessage] = []
    t = events[0].timestamp_ns - period
    for e in events:
        while t < e.timestamp_ns:
            out.append(clock_message(t))
            t += period
        out.append(clock_message(e.timestamp_ns))
        out.append(e)
    while t <= end_ns:
        out.append(clock_message(t))
        t += period
    return out


def _exempt(m: RawMessage, spec: NodeSpec) -> bool:
    test = spec.not_outputs.get(m.topic)
    return test is not None and bool(test(typestore().deserialize_cdr(m.data, m.msgtype)))


def plan_replay(messages: Iterable[RawMessage], *, spec: NodeSpec, clock_hz: float = 100.0) -> ReplayPlan:
    """Split a bag's messages (in log-time order) into a replay plan for ``spec``.

    When the bag holds no ``/clock`` (a graph run on wall time), ticks are
    synthesised from the log times at ``clock_hz`` (:func:`synthesize_clock`).
    """
    inputs = set(spec.inputs) | {CLOCK_TOPIC}
    events: list[RawMessage] = []
    outs: list[RawMessage] = []
    end_ns = 0
    for m in messages:
        end_ns = max(end_ns, m.timestamp_ns)
        if m.topic in inputs:
            events.append(m)
        elif m.topic in spec.outputs and not _exempt(m, spec):
            outs.append(m)
    if events and not any(e.topic == CLOCK_TOPIC for e in events):
        events = synthesize_clock(events, end_ns=end_ns, clock_hz=clock_hz)
    if not events:
        return ReplayPlan((), {t: () for t in spec.outputs}, (), len(outs))
    # Only outputs after the first input are the node's answers to what is fed.
    first = events[0].timestamp_ns
    kept = [o for o in outs if o.timestamp_ns > first]
    out_times = [o.timestamp_ns for o in kept]
    after: list[int] = []
    for i in range(len(events)):
        if i + 1 < len(events):
            after.append(bisect.bisect_left(out_times, events[i + 1].timestamp_ns))
        else:
            after.append(len(kept))
    expected = {t: tuple(o for o in kept if o.topic == t) for t in spec.outputs}
    return ReplayPlan(tuple(events), expected, tuple(after), len(outs) - len(kept))
