"""graph_spec's realtime_priority and `needle up --realtime-priority`."""

from __future__ import annotations

import pytest

from needle_cli.launcher import DRIVER_REALTIME_PRIORITY, LOOP_PRIORITY_OFFSETS, graph_spec
from needle_cli.main import build_parser


def test_a_priority_goes_to_every_node_but_the_recorder_and_the_driver_keeps_its_own() -> None:
    """The loop's planner 5 above it and its simulators 2 above (LOOP_PRIORITY_OFFSETS)."""
    specs = graph_spec(profile="prototype", backend="sim", record="/tmp/bag", realtime_priority=30)
    assert [s.name for s in specs] == ["recorder", "hardware_sim", "tissue_sim", "driver", "planner"]
    assert {s.name: s.params.get("realtime_priority") for s in specs} == {
        "recorder": None, "hardware_sim": 32, "tissue_sim": 32, "driver": DRIVER_REALTIME_PRIORITY, "planner": 35}
    assert LOOP_PRIORITY_OFFSETS == {"planner": 5, "hardware_sim": 2, "tissue_sim": 2}


def test_the_loops_offsets_stop_at_99_and_the_driver_may_share_the_base() -> None:
    specs = graph_spec(profile="prototype", backend="sim", realtime_priority=97, driver_realtime_priority=97)
    assert {s.name: s.params.get("realtime_priority") for s in specs} == {
        "hardware_sim": 99, "tissue_sim": 99, "driver": 97, "planner": 99}


def test_by_default_only_the_driver_runs_on_sched_fifo_above_where_the_rest_may_go() -> None:
    specs = graph_spec(profile="prototype", backend="sim")
    assert {s.name: s.params.get("realtime_priority") for s in specs} == {
        "hardware_sim": None, "tissue_sim": None, "driver": 60, "planner": None}
    assert DRIVER_REALTIME_PRIORITY > 50  # ros2_control's default thread_priority, for the rest


def test_a_driver_priority_of_0_leaves_the_whole_graph_on_normal_scheduling() -> None:
    assert all("realtime_priority" not in s.params
               for s in graph_spec(profile="prototype", backend="sim", driver_realtime_priority=0))


def test_a_priority_out_of_range_is_refused_naming_it() -> None:
    with pytest.raises(ValueError, match=r"^realtime_priority: got 100, expected an integer 0\.\.99"):
        graph_spec(profile="prototype", backend="sim", realtime_priority=100)
    with pytest.raises(ValueError, match=r"^driver_realtime_priority: got -1, expected an integer 0\.\.99"):
        graph_spec(profile="prototype", backend="sim", driver_realtime_priority=-1)


@pytest.mark.parametrize(("text", "shown"), [("100", "100"), ("-1", "-1"), ("fifty", "'fifty'")])
def test_needle_up_refuses_a_bad_priority_on_its_command_line(text: str, shown: str,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["up", "--realtime-priority", text])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --realtime-priority: got {shown}, expected an integer 0..99" in err, err


def test_needle_up_takes_a_priority_and_one_for_the_driver() -> None:
    args = build_parser().parse_args(["up", "--realtime-priority", "50", "--driver-realtime-priority", "0"])
    assert args.realtime_priority == 50 and args.driver_realtime_priority == 0
    assert build_parser().parse_args(["up"]).driver_realtime_priority is None  # graph_spec's default
