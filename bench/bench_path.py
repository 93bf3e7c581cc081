"""Benchmark of the path optimisation (issue 3): ``run() -> dict``.

Figures, each against a baseline measured in the same process:

* ``thesis_increments_s``: the thesis's 24-increment method (``solve_thesis_increments``,
  SLSQP with the exact closed-form gradient of Eq 4.6 and of Eq 4.5). Baseline: the
  same SLSQP loop with finite-difference gradients (scipy's default ``jac=None``).
* ``min_energy_s``: ``solve_min_energy_path`` (closed-form k scan, then SLSQP on the
  true-curvature energy). Baseline: a naive multistart, SLSQP from 12 evenly spaced k
  with c2 = 0 and c1 set by the tip constraint, no closed-form scan.
* ``energy_eval_s``: one Eq 4.6 evaluation in closed form. Baseline: scipy ``quad``.

Run: ``PYTHONPATH=src python -c "import bench.bench_path as b; print(b.run())"``.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
from scipy.optimize import minimize

from needle_core.energy import bending_energy, bending_energy_quadrature, bending_energy_true_curvature, eq_4_5_residual
from needle_core.path_optimization import COLLAPSE_C, k_bounds_from_links, solve_min_energy_path, solve_thesis_increments
from needle_core.profiles import load_profile
from needle_core.wave import SwimPath

__all__ = ["run"]


def _best_of(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _thesis_fd_baseline(ei: float) -> list[tuple[float, float, float]]:
    guess = np.array([0.1, 0.1, 70.0])
    out = []
    for i in range(1, 25):
        d = 0.01 * i
        scale = 1.0 / bending_energy(c1=guess[0], c2=guess[1], k=guess[2], depth_m=d, ei_nm2=ei)

        def stop(xk: np.ndarray) -> None:
            if max(abs(xk[0]), abs(xk[1])) < COLLAPSE_C:
                raise StopIteration

        res = minimize(lambda v: scale * bending_energy(c1=v[0], c2=v[1], k=v[2], depth_m=d, ei_nm2=ei), guess,
                       method="SLSQP", bounds=[(-1, 1), (-1, 1), (20, 120)], callback=stop,
                       constraints=[{"type": "eq", "fun": lambda v: float(eq_4_5_residual(
                           c1=v[0], c2=v[1], k=v[2], x_m=d, ei_nm2=ei, e1=1, e2=1, eta=1, tau_s=1, literal=True))}],
                       options={"maxiter": 200, "ftol": 1e-12})
        out.append((float(res.x[0]), float(res.x[1]), float(res.x[2])))
        guess = np.array([0.1, 0.1, 70.0]) if max(abs(res.x[0]), abs(res.x[1])) < COLLAPSE_C else res.x
    return out


def _min_energy_baseline(depth: float, off: float, ei: float, kb: tuple[float, float]) -> float:
    best = math.inf
    for k in np.linspace(kb[0], kb[1], 12):
        s = math.sin(k * depth)
        if abs(s) < 1e-3:
            continue
        res = minimize(lambda v: bending_energy_true_curvature(c1=v[0], c2=v[1], k=v[2], depth_m=depth, ei_nm2=ei),
                       np.array([off / (s * depth), 0.0, k]), method="SLSQP",
                       bounds=[(-1, 1), (-1, 1), kb],
                       constraints=[{"type": "eq", "fun": lambda v: float(SwimPath(*v).y(depth)) - off}],
                       options={"maxiter": 200, "ftol": 1e-12})
        if res.success:
            best = min(best, float(res.fun))
    return best


def run() -> dict[str, Any]:
    prof = load_profile("prototype")
    ei = prof.flexural_rigidity_nm2
    kb = k_bounds_from_links(prof.geometry.link_lengths_m)
    t_th, _ = _best_of(lambda: solve_thesis_increments(ei_nm2=ei), 3)
    t_th_fd, _ = _best_of(lambda: _thesis_fd_baseline(ei), 1)
    t_me, me = _best_of(lambda: solve_min_energy_path(depth_m=0.24, lateral_offset_m=0.002, ei_nm2=ei, k_bounds=kb), 3)
    t_me_base, base_cost = _best_of(lambda: _min_energy_baseline(0.24, 0.002, ei, kb), 1)
    n = 200
    t_cf, _ = _best_of(lambda: [bending_energy(c1=0.01, c2=-0.04, k=71.0, depth_m=0.24, ei_nm2=ei) for _ in range(n)], 3)
    t_q, _ = _best_of(lambda: [bending_energy_quadrature(c1=0.01, c2=-0.04, k=71.0, depth_m=0.24, ei_nm2=ei)
                               for _ in range(n // 10)], 1)
    return {
        "thesis_increments_s": t_th,
        "thesis_increments_fd_baseline_s": t_th_fd,
        "thesis_increments_speedup_vs_fd": t_th_fd / t_th,
        "thesis_increments_under_1s": t_th < 1.0,
        "min_energy_s": t_me,
        "min_energy_cost_j": me.cost_j,
        "min_energy_multistart_baseline_s": t_me_base,
        "min_energy_multistart_baseline_cost_j": base_cost,
        "min_energy_speedup_vs_multistart": t_me_base / t_me,
        "energy_eval_s": t_cf / n,
        "energy_eval_quad_baseline_s": t_q / (n // 10),
        "energy_eval_speedup_vs_quad": (t_q / (n // 10)) / (t_cf / n),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
