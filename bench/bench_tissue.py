"""Benchmark of the tissue simulation: physics steps per second and the real-time factor at 1 kHz.

Scenario: the Ch 5.4 actuation (3 mm/s, 2 deg swings) into the liver profile,
punctured and cutting, stepped at 1 kHz. The baseline, run in the same process
on the same scenario, re-assembles and densely solves the beam-tissue system
every step instead of reusing the cached Cholesky factors.

Run: ``PYTHONPATH=src python bench/bench_tissue.py``.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from needle_core.profiles import load_profile
from needle_core.tissue.profile import load_tissue_profile
from needle_core.tissue.simulator import SimConfig, TissueSimulator

__all__ = ["run"]


def _motion(t0_s: float, n: int, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = t0_s + np.arange(n) / rate_hz
    w1, w2 = 4 * math.pi / 32, 4 * math.pi / 16
    a = math.radians(2.0)
    q = np.column_stack((0.003 * t, a * (np.cos(w1 * t) - 1), a * (1 - np.cos(w2 * t))))
    qd = np.column_stack((np.full(n, 0.003), -a * w1 * np.sin(w1 * t), a * w2 * np.sin(w2 * t)))
    return t, q, qd


def _steps_per_s(cache: bool, *, sim_s: float, rate_hz: float, repeats: int) -> float:
    rig = load_profile("prototype")
    tissue = load_tissue_profile("liver")
    best = 0.0
    for _ in range(repeats):
        sim = TissueSimulator(rig=rig, tissue=tissue, config=SimConfig(rate_hz=rate_hz, cache_factors=cache))
        # Warm up to past the puncture (not timed): the timed part is the cutting phase.
        t, q, qd = _motion(0.0, int(6.0 * rate_hz), rate_hz)
        for i in range(t.shape[0]):
            sim.step(float(t[i]), q[i], qd[i])
        t, q, qd = _motion(6.0, int(sim_s * rate_hz), rate_hz)
        start = time.perf_counter()
        for i in range(t.shape[0]):
            sim.step(float(t[i]), q[i], qd[i])
        elapsed = time.perf_counter() - start
        best = max(best, t.shape[0] / elapsed)
    return best


def run(*, sim_s: float = 6.0, rate_hz: float = 1000.0, repeats: int = 3) -> dict:
    """Measure the cached solver and the naive baseline; return the figures.

    Returns
    -------
    dict
        ``steps_per_s`` (cached), ``baseline_steps_per_s`` (dense re-solve),
        ``speedup_vs_baseline``, ``real_time_factor_1khz`` (steps/s over 1000),
        ``baseline_real_time_factor_1khz``, ``target_real_time_factor``, ``meets_target``.
    """
    fast = _steps_per_s(True, sim_s=sim_s, rate_hz=rate_hz, repeats=repeats)
    naive = _steps_per_s(False, sim_s=sim_s, rate_hz=rate_hz, repeats=repeats)
    rtf = fast / rate_hz
    return {
        "scenario": f"Ch 5.4 actuation into liver, cutting phase, {sim_s:g} s simulated at {rate_hz:g} Hz",
        "steps_per_s": fast,
        "baseline_steps_per_s": naive,
        "speedup_vs_baseline": fast / naive,
        "real_time_factor_1khz": rtf,
        "baseline_real_time_factor_1khz": naive / rate_hz,
        "target_real_time_factor": 10.0,
        "meets_target": rtf >= 10.0,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
