"""Benchmark of the step-time solver (issue 4): ``run() -> dict``.

Figures, each against a baseline measured in the same process:

* ``vector_steps_per_s``: throughput of ``solve_step_times`` (numpy, one core) on a
  long fast swim-like track: 16 microsteps per full step, a 50 000-step sinusoid at
  10 Hz for 10 s (20 million steps, 2000 Hermite segments, 200 turnarounds).
* ``scalar_steps_per_s``: the plain-Python reference ``solve_step_times_scalar``
  (bisection per boundary) on the first 1 % of the same track (the same segments).
* ``speedup``: vector over scalar throughput.
* ``max_error_s``: largest difference between the two solvers' step times on the
  common part (the scalar bisection is converged to 1e-12 s), with the step
  counts and directions required to agree exactly.
* ``max_error_vs_closed_form_s``: the vectorised solver on a constant-velocity
  track of a million steps against the exact times.

Run: ``PYTHONPATH=src python -c "import bench.bench_steps as b; print(b.run())"``.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from needle_core.steps import ActuatorTrack, solve_step_times, solve_step_times_scalar

__all__ = ["run", "swim_like_track"]


def _best_of(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def swim_like_track(*, duration_s: float = 10.0, knots_per_s: int = 200, amplitude_steps: float = 50_000.0,
                    freq_hz: float = 10.0) -> ActuatorTrack:
    """A sinusoid in microsteps, knots with exact velocities (a Hermite of a sine)."""
    t = np.linspace(0.0, duration_s, int(duration_s * knots_per_s) + 1)
    w = 2.0 * math.pi * freq_hz
    return ActuatorTrack(t, amplitude_steps * np.sin(w * t), amplitude_steps * w * np.cos(w * t))


def run() -> dict[str, Any]:
    track = swim_like_track()
    t_vec, sched = _best_of(lambda: solve_step_times(track), 3)
    n = int(sched.times_s.size)
    # The scalar baseline on the first 1 % of the knots (the same segments).
    k = max(2, track.t_s.size // 100)
    part = ActuatorTrack(track.t_s[:k], track.pos_steps[:k], track.vel_steps_per_s[:k])
    t_sca, ref = _best_of(lambda: solve_step_times_scalar(part), 1)
    t_vpart, vpart = _best_of(lambda: solve_step_times(part), 3)
    same = vpart.times_s.size == ref.times_s.size and bool(np.array_equal(vpart.directions, ref.directions))
    err = float(np.max(np.abs(vpart.times_s - ref.times_s))) if same else math.inf
    # Closed form: p = 0.3 + 1e6 t crosses n + 0.5 at (n + 0.2) / 1e6.
    line = ActuatorTrack(np.array([0.0, 1.0]), np.array([0.3, 1e6 + 0.3]), np.array([1e6, 1e6]))
    lin = solve_step_times(line)
    exact = (np.arange(lin.times_s.size) + 0.2) / 1e6
    vec_rate = n / t_vec
    sca_rate = ref.times_s.size / t_sca
    return {
        "steps": n,
        "segments": int(track.t_s.size - 1),
        "vector_s": t_vec,
        "vector_steps_per_s": vec_rate,
        "scalar_steps": int(ref.times_s.size),
        "scalar_steps_per_s": sca_rate,
        "speedup": vec_rate / sca_rate,
        "vector_on_scalar_part_steps_per_s": vpart.times_s.size / t_vpart,
        "counts_and_directions_agree": same,
        "max_error_s": err,
        "max_error_vs_closed_form_s": float(np.max(np.abs(lin.times_s - exact))),
        "target_steps_per_s": 1e7,
        "target_error_s": 1e-6,
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value}")
