"""Chunks cut on demand: the same steps as the schedule, in order, within the chunk limits."""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.chunking import ChunkCursor, chunk_schedule
from needle_core.errors import TrajectoryError
from needle_core.steps import StepSchedule


def _schedule(n: int = 1000, start: int = 40) -> StepSchedule:
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(1e-4, 3e-3, n))
    d = np.where(rng.random(n) < 0.8, 1, -1).astype(np.int8)
    return StepSchedule(t, d, start, start + int(d.astype(np.int64).sum()))


def test_chunks_rebuild_the_schedule_within_their_limits() -> None:
    s = _schedule()
    chunks = chunk_schedule(s, max_steps_per_chunk=37, max_chunk_duration_s=0.02)
    times = np.concatenate([c.start_time_s + c.step_offsets_s for c in chunks])
    dirs = np.concatenate([c.directions for c in chunks])
    np.testing.assert_allclose(times, s.times_s, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(dirs, s.directions)
    assert [c.sequence for c in chunks] == list(range(len(chunks)))
    assert [c.last for c in chunks] == [False] * (len(chunks) - 1) + [True]
    assert chunks[0].position_before == s.start_position_steps
    assert chunks[-1].position_after == s.end_position_steps
    for a, b in zip(chunks, chunks[1:]):
        assert a.position_after == b.position_before
    for c in chunks:
        assert c.step_offsets_s.size <= 37
        assert c.step_offsets_s[-1] < 0.02 or c.step_offsets_s.size == 1
        assert c.position_after - c.position_before == int(c.directions.astype(np.int64).sum())


def test_untaken_steps_before_a_time_are_those_not_yet_handed_out() -> None:
    s = _schedule()
    cursor = ChunkCursor(s, max_steps_per_chunk=50, max_chunk_duration_s=1.0)
    taken = sum(cursor.take().step_offsets_s.size for _ in range(4))
    assert taken == 200
    cut = float(s.times_s[500])
    t, d = cursor.untaken_before(cut)
    np.testing.assert_array_equal(t, s.times_s[200:500])
    np.testing.assert_array_equal(d, s.directions[200:500])
    assert cursor.untaken_before(float(s.times_s[100]))[0].size == 0  # before what was taken: nothing
    assert cursor.next_start_s == s.times_s[200]
    cursor.clear()
    assert not cursor
    assert cursor.untaken_before(1e9)[0].size == 0


def test_an_empty_schedule_is_one_empty_last_chunk() -> None:
    cursor = ChunkCursor(StepSchedule(np.zeros(0), np.zeros(0, dtype=np.int8), 5, 5), max_steps_per_chunk=10,
                         max_chunk_duration_s=1.0)
    assert cursor and cursor.next_start_s == 0.0
    c = cursor.take()
    assert c.last and c.step_offsets_s.size == 0 and (c.position_before, c.position_after) == (5, 5)
    assert not cursor
    with pytest.raises(TrajectoryError, match="every chunk has been taken"):
        cursor.take()


@pytest.mark.parametrize(("kwargs", "field"), [({"max_steps_per_chunk": 0, "max_chunk_duration_s": 1.0}, "max_steps_per_chunk"),
                                               ({"max_steps_per_chunk": 5, "max_chunk_duration_s": 0.0}, "max_chunk_duration_s")])
def test_chunk_limits_out_of_range_are_named(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(TrajectoryError, match=field):
        ChunkCursor(_schedule(10), **kwargs)  # type: ignore[arg-type]
