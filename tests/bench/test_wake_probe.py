"""bench/wake_probe.py: the machine's wake-up probe, its figures on lateness built by hand and one live run."""

from __future__ import annotations

import importlib.util
import math
import time
from pathlib import Path

_PATH = Path(__file__).resolve().parents[2] / "bench" / "wake_probe.py"
_spec = importlib.util.spec_from_file_location("wake_probe_under_test", _PATH)
assert _spec and _spec.loader
wake_probe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wake_probe)


def test_the_figures_of_one_cpu_are_the_max_and_the_99th_percentile_of_its_lateness() -> None:
    # 200 wakes: 197 at 0.1 ms late, then 1, 2 and 30 ms. The 99th percentile of 200 is the 198th.
    late = [0.0001] * 197 + [0.001, 0.002, 0.030]
    got = wake_probe.summarise(1, late, [(5.0, 0.030)])
    assert got["wakes"] == 200 and got["cpu"] == 1
    assert math.isclose(got["late_max_ms"], 30.0) and math.isclose(got["late_p99_ms"], 1.0)
    assert got["stalls"] == [(5.0, 30.0)]
    empty = wake_probe.summarise(0, [], [])
    assert empty["wakes"] == 0 and math.isnan(empty["late_max_ms"])


def test_a_stall_overlaps_a_stretch_from_its_missed_deadline_to_its_wake() -> None:
    stalls = [(10.000, 5.0), (10.100, 20.0)]  # [10.000, 10.005] and [10.100, 10.120]
    assert wake_probe.longest_stall_in(stalls, 10.004, 10.050) == 5.0
    assert wake_probe.longest_stall_in(stalls, 10.006, 10.099) == 0.0
    assert wake_probe.longest_stall_in(stalls, 10.110, 10.111) == 20.0  # inside the long one
    assert wake_probe.longest_stall_in(stalls, 9.0, 11.0) == 20.0


def test_a_live_probe_wakes_once_a_period_on_each_cpu_or_says_why_not() -> None:
    period_s, run_s = 0.004, 0.4
    t0 = time.monotonic()
    with wake_probe.WakeProbe(period_s=period_s) as probe:
        time.sleep(run_s)
    whole_s = time.monotonic() - t0  # the probes' own start and stop included
    got = probe.result
    if "skipped" in got:  # no SCHED_FIFO here: the reason names the CPU and the error
        assert got["skipped"].startswith("cpu")
        return
    assert [c["cpu"] for c in got["per_cpu"]] == probe.cpus
    for cpu in got["per_cpu"]:
        # a wake every period_s while the probe runs (at least run_s, at most whole_s), less
        # those a stall swallowed (the grid restarts after one)
        assert 0.5 * run_s / period_s <= cpu["wakes"] <= whole_s / period_s + 1
        assert cpu["late_max_ms"] >= 0.0 and cpu["late_p99_ms"] <= cpu["late_max_ms"]
    assert got["late_max_ms"] == max(c["late_max_ms"] for c in got["per_cpu"])


def test_a_probe_with_arguments_out_of_range_is_refused_naming_the_argument_and_the_limit() -> None:
    import pytest

    for kwargs, said in (({"period_s": 0.0}, r"period_s: got 0\.0, expected 0\.0005\.\.1 s"),
                         ({"priority": 100}, r"priority: got 100, expected an integer 1\.\.99"),
                         ({"priority": True}, r"priority: got True"),
                         ({"stall_s": -1.0}, r"stall_s: got -1\.0, expected 0\.\.10 s, above 0")):
        with pytest.raises(ValueError, match=said):
            wake_probe.WakeProbe(**kwargs)
