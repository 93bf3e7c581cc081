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
