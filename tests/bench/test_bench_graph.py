"""bench/bench_graph.py's count of the closed loop's periods, on decision instants built by hand."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_PATH = Path(__file__).resolve().parents[2] / "bench" / "bench_graph.py"
_spec = importlib.util.spec_from_file_location("bench_graph_under_test", _PATH)
assert _spec and _spec.loader
bench_graph = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_graph)

P = 0.005  # the 200 Hz loop's period
POSE_S = 0.004  # tip poses at 250 Hz


def _decisions(n: int, *, first_late_s: float = 0.0, lost_at: tuple[int, ...] = ()) -> list[float]:
    """n corrections, each decided at the first 4 ms tip pose at or after it fell due (a 5 ms grid),
    the grid skipping one period before each index in ``lost_at``."""
    out, skipped = [], 0
    for k in range(n):
        skipped += k in lost_at
        due = 10.0 + (k + skipped) * P
        pose = 10.0 - POSE_S + first_late_s
        while pose < due - 1e-12:
            pose += POSE_S
        out.append(pose)
    return out


def test_no_period_lost_whatever_the_first_and_last_corrections_lateness() -> None:
    # 869 corrections on a 5 ms grid, decided on 4 ms poses: the lateness cycles through
    # 0, 3, 2, 1, 0 ms; the first correction on time or 3.9 ms late. The span from the first
    # decision to the last, in periods and rounded, reads a period lost or one too many.
    for first_late_s in (0.0, 0.0039):
        for n in range(860, 870):
            t = _decisions(n, first_late_s=first_late_s)
            assert bench_graph._periods_lost(t, P) == 0
    spans = {round((t[-1] - t[0]) / P) + 1 - len(t)
             for n in range(860, 870) for t in [_decisions(n, first_late_s=0.0039)]}
    assert spans != {0}  # the old count's error, on the same instants


def test_each_period_no_correction_served_is_counted() -> None:
    for lost in [(300,), (300, 301), (100, 500, 501), (12, 300, 848)]:
        t = _decisions(869, lost_at=lost)
        assert bench_graph._periods_lost(t, P) == len(lost)


def test_a_correction_late_by_less_than_two_periods_and_made_up_is_not_a_period_lost() -> None:
    t = _decisions(869)
    t[400] += 0.007  # decided 7 ms late; the next two poses catch the grid up
    t[401] = max(t[401], t[400])
    assert bench_graph._periods_lost(t, P) == 0


def test_the_largest_gap_counts_the_window_edges_and_ignores_times_outside() -> None:
    # Poses every 4 ms from 10.000 s, one missing at 10.020 (a 8 ms silence), one outside the window.
    poses = [10.0 + 0.004 * k for k in range(11) if k != 5] + [9.0]
    assert abs(bench_graph._largest_gap(poses, 10.0, 10.040) - 0.008) < 1e-12
    # A silence at the window's end counts up to the end; no times at all: the whole window.
    assert abs(bench_graph._largest_gap([10.0, 10.004], 10.0, 10.020) - 0.016) < 1e-12
    assert abs(bench_graph._largest_gap([], 10.0, 10.5) - 0.5) < 1e-12
    assert bench_graph._largest_gap([10.0], 10.0, 10.0) != bench_graph._largest_gap([10.0], 10.0, 10.0)  # NaN


def test_every_silence_over_the_threshold_is_listed_in_order_with_the_windows_edges() -> None:
    # Poses every 4 ms from 10.000 s; three missing after 10.020 (a 16 ms silence), and the
    # last 12 ms of the window without any.
    poses = [10.0 + 0.004 * k for k in range(16) if k not in (6, 7, 8)]
    got = bench_graph._silences(poses, 10.0, 10.072, over_s=0.010)
    assert [(round(a, 6), round(b, 6)) for a, b in got] == [(10.020, 10.036), (10.060, 10.072)]
    assert bench_graph._silences(poses, 10.0, 10.072, over_s=0.020) == []
    assert bench_graph._silences(poses, 10.0, 10.0, over_s=0.0) == []


def test_each_silence_is_set_against_the_longest_machine_stall_that_overlaps_it() -> None:
    # The probe: a deadline at 10.030 missed by 25 ms covers [10.030, 10.055]; one at 10.200 by 3 ms.
    probe = {"period_ms": 4.0, "priority": 90, "late_max_ms": 25.0, "stalls": [(10.030, 25.0), (10.200, 3.0)],
             "per_cpu": [{"late_p99_ms": 0.4}, {"late_p99_ms": 0.6}]}
    silences = [(10.020, 10.036), (10.050, 10.070), (10.100, 10.115), (10.195, 10.205)]
    got = bench_graph._machine_figures(probe, silences, origin_s=10.0)
    assert got["tip_pose_silences"] == [[0.02, 16.0, 25.0], [0.05, 20.0, 25.0], [0.1, 15.0, 0.0], [0.195, 10.0, 3.0]]
    assert got["machine_probe"] == {"period_ms": 4.0, "priority": 90, "wake_late_max_ms": 25.0,
                                    "wake_late_p99_ms": 0.6, "stalls_over_5ms": 1}
    # A probe the machine refused is reported as it is, with no silences set against it.
    assert bench_graph._machine_figures({"skipped": "cpu0: PermissionError"}, silences, 10.0) == {
        "machine_probe": {"skipped": "cpu0: PermissionError"}}


def test_rt_throttling_is_off_for_the_block_and_the_machines_value_restored_after(tmp_path: Path) -> None:
    setting = tmp_path / "sched_rt_runtime_us"
    setting.write_text("950000\n")
    with bench_graph._rt_throttling_off(setting) as done:
        assert setting.read_text() == "-1"
        assert done == {"machine": 950000, "during_run": -1, "note": "off for the run, 950000 restored after"}
    assert setting.read_text() == "950000"
    # restored when the block fails too
    try:
        with bench_graph._rt_throttling_off(setting):
            raise RuntimeError("the run failed")
    except RuntimeError:
        pass
    assert setting.read_text() == "950000"
    # a setting that cannot be read is reported, and nothing is written
    with bench_graph._rt_throttling_off(tmp_path / "missing") as done:
        assert done["machine"] is None and done["note"].startswith("unreadable")
    assert not (tmp_path / "missing").exists()
