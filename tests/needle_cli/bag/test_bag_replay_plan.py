"""What a replay feeds, and how many outputs it waits for after each input."""

from __future__ import annotations

import numpy as np

from needle_cli.bag.reading import RawMessage
from needle_cli.bag.replay_plan import CLOCK_TOPIC, NODE_SPECS, NodeSpec, clock_message, plan_replay
from needle_cli.bag.types import typestore

SPEC = NodeSpec(name="n", package="p", executable="e", inputs=("/in",), outputs=("/out",))


def m(topic: str, t: int) -> RawMessage:
    return RawMessage(topic, "std_msgs/msg/String", t, bytes([t % 256]))


def test_outputs_are_counted_up_to_the_next_input() -> None:
    msgs = [m("/out", 5), m(CLOCK_TOPIC, 10), m("/in", 20), m("/out", 25), m("/out", 28), m(CLOCK_TOPIC, 30),
            m("/other", 31), m("/out", 40), m("/in", 50), m("/out", 60)]
    plan = plan_replay(msgs, spec=SPEC)
    assert [(e.topic, e.timestamp_ns) for e in plan.events] == [(CLOCK_TOPIC, 10), ("/in", 20), (CLOCK_TOPIC, 30), ("/in", 50)]
    # the output at 5 precedes every input: the fresh node is not expected to repeat it
    assert plan.skipped_before_first_input == 1
    assert [o.timestamp_ns for o in plan.expected["/out"]] == [25, 28, 40, 60]
    assert plan.expected_after == (0, 2, 3, 4) and plan.n_expected == 4


def test_a_bag_without_clock_gets_ticks_from_its_log_times() -> None:
    msgs = [m("/in", 1_000_000_000), m("/out", 1_015_000_000), m("/in", 1_030_000_000), m("/out", 1_050_000_000)]
    plan = plan_replay(msgs, spec=SPEC, clock_hz=100.0)
    ticks = [e.timestamp_ns for e in plan.events if e.topic == CLOCK_TOPIC]
    # one period before the first input, every 10 ms, plus one at each input's own time, to the bag's end
    assert ticks == [990_000_000, 1_000_000_000, 1_000_000_000, 1_010_000_000, 1_020_000_000, 1_030_000_000,
                     1_030_000_000, 1_040_000_000, 1_050_000_000]
    store = typestore()
    first = store.deserialize_cdr(plan.events[0].data, "rosgraph_msgs/msg/Clock")
    assert (first.clock.sec, first.clock.nanosec) == (0, 990_000_000)
    # each input directly follows the tick at its own time
    i = [e.topic for e in plan.events].index("/in")
    assert plan.events[i - 1].timestamp_ns == plan.events[i].timestamp_ns == 1_000_000_000
    assert plan.expected_after[-1] == 2


def test_clock_message_round_trip() -> None:
    c = clock_message(12_345_678_901)
    decoded = typestore().deserialize_cdr(c.data, "rosgraph_msgs/msg/Clock")
    assert (decoded.clock.sec, decoded.clock.nanosec) == (12, 345_678_901)


def test_no_inputs_means_nothing_to_feed() -> None:
    plan = plan_replay([m("/out", 1)], spec=SPEC)
    assert plan.events == () and plan.skipped_before_first_input == 1


def test_node_specs_of_the_rig() -> None:
    assert NODE_SPECS["driver"].outputs == ("/needle/step_pulses",)
    assert NODE_SPECS["driver"].tolerances.exact_topics == {"/needle/step_pulses"} and NODE_SPECS["driver"].lifecycle
    assert NODE_SPECS["tissue_sim"].inputs == ("/needle/joint_states",)
    assert set(NODE_SPECS["tissue_sim"].outputs) == {"/needle/tip_pose", "/needle/tissue_state"}
    assert set(NODE_SPECS["planner"].inputs) == {"/needle/tip_pose", "/needle/joint_states"}


def test_parameters_are_written_so_that_rcl_reads_their_types_back() -> None:
    import yaml

    from needle_cli.bag.replay import NODE_SPECS as SPECS, node_command

    params = {"device": "", "profile": "prototype", "pulse_width_s": 2e-5, "lead_s": 0.1, "n": 3,
              "flag": False, "names": ["a", "b"], "quote": "it's", "looks_like_bool": "true"}
    argv = node_command(SPECS["driver"], params)
    pairs = dict(argv[i + 1].split(":=", 1) for i, a in enumerate(argv) if a == "-p")
    back = {k: yaml.safe_load(v) for k, v in pairs.items()}
    assert back == {**params, "use_sim_time": True}
    assert argv[argv.index("-r") + 1] == "__node:=driver"


def test_the_drivers_link_probes_are_not_expected_outputs() -> None:
    # A probe (no motor, no steps, trajectory id 0) is the driver asking hardware_sim for an
    # answer: how many there are depends on when the readers matched, not on the inputs.
    store = typestore()
    T = store.types["needle_interfaces/msg/StepPulseTrain"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    def pulses(t: int, *, motor: str, tid: int, n: int) -> RawMessage:
        msg = T(header=Header(stamp=Time(sec=0, nanosec=t), frame_id=""), motor=motor, trajectory_id=tid, sequence=0,
                last=False, start_time=Time(sec=0, nanosec=0), step_offsets=np.arange(n, dtype=np.float64) * 1e-3,
                directions=np.ones(n, dtype=np.int8), position_before=0, position_after=n, pulse_width=2e-5,
                min_pulse_width=2e-5, min_step_spacing=2e-5, dir_setup=2e-5, dir_hold=2e-5)
        return RawMessage("/needle/step_pulses", "needle_interfaces/msg/StepPulseTrain", t,
                          bytes(store.serialize_cdr(msg, "needle_interfaces/msg/StepPulseTrain")))

    spec = NODE_SPECS["driver"]
    msgs = [m("/needle/joint_trajectory", 10), pulses(20, motor="", tid=0, n=0), pulses(21, motor="", tid=0, n=0),
            pulses(30, motor="stage", tid=1, n=3), pulses(31, motor="stage", tid=1, n=0)]
    plan = plan_replay(msgs, spec=spec)
    assert [o.timestamp_ns for o in plan.expected["/needle/step_pulses"]] == [30, 31] and plan.n_expected == 2
    assert spec.answers_link
