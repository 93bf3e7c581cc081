"""graph_spec's realtime_priority and `needle up --realtime-priority`."""

from __future__ import annotations

import pytest

from needle_cli.launcher import graph_spec
from needle_cli.main import build_parser


def test_a_priority_goes_to_every_node_but_the_recorder() -> None:
    specs = graph_spec(profile="prototype", backend="sim", record="/tmp/bag", realtime_priority=30)
    assert [s.name for s in specs] == ["recorder", "hardware_sim", "tissue_sim", "driver", "planner"]
    for s in specs:
        assert s.params.get("realtime_priority") == (None if s.name == "recorder" else 30), s


def test_the_default_leaves_every_node_on_the_scheduling_it_was_started_with() -> None:
    assert all("realtime_priority" not in s.params for s in graph_spec(profile="prototype", backend="sim"))


def test_a_priority_out_of_range_is_refused_naming_it() -> None:
    with pytest.raises(ValueError, match=r"realtime_priority: got 100, expected an integer 0\.\.99"):
        graph_spec(profile="prototype", backend="sim", realtime_priority=100)


@pytest.mark.parametrize(("text", "shown"), [("100", "100"), ("-1", "-1"), ("fifty", "'fifty'")])
def test_needle_up_refuses_a_bad_priority_on_its_command_line(text: str, shown: str,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["up", "--realtime-priority", text])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --realtime-priority: got {shown}, expected an integer 0..99" in err, err


def test_needle_up_takes_a_priority() -> None:
    assert build_parser().parse_args(["up", "--realtime-priority", "50"]).realtime_priority == 50
