"""Benchmark of the model core's dynamics and IK (issue 2): ``run() -> dict``.

Figures, each against a baseline measured in the same process:

* ``forward_dynamics_s``: one ``forward_dynamics`` call on thesis4 with gravity
  and a tip force (closed-form D, Christoffel contraction in closed form).
  Baseline: the textbook route, D = sum_i m_i Jv_i^T Jv_i + I_i Jw_i^T Jw_i built
  link by link and C from central-difference derivatives of that D (Eq 3.28).
  ``forward_dynamics_share_of_1khz`` is the fraction of a 1 ms step one call uses.
* ``ik_s``: one minimum-bending ``solve_ik`` on thesis4. Baseline: the same SLSQP
  problem with scipy's finite-difference gradients and no polish, single seed.

Run: ``PYTHONPATH=src python -c "import bench.bench_dynamics as b; print(b.run())"``.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from needle_core.dynamics import DynamicsParams, forward_dynamics
from needle_core.ik import solve_ik
from needle_core.kinematics import forward_kinematics, tip_position
from needle_core.profiles import load_profile

__all__ = ["run"]


def _best_of(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _naive_d(par: DynamicsParams, q: NDArray[np.float64]) -> NDArray[np.float64]:
    n1 = par.n_joints
    phi = np.cumsum(q[1:])
    d = np.zeros((n1, n1))
    d[0, 0] = par.masses_kg[0]
    for i in range(n1 - 1):
        jv = np.zeros((2, n1))
        jv[0, 0] = 1.0
        jw = np.zeros(n1)
        for j in range(i + 1):
            for k in range(j, i + 1):
                a = par.lengths_m[k + 1] * (0.5 if k == i else 1.0)
                jv[0, j + 1] -= a * math.sin(phi[k])
                jv[1, j + 1] += a * math.cos(phi[k])
            jw[j + 1] = 1.0
        d += par.masses_kg[i + 1] * jv.T @ jv + par.inertias_kgm2[i] * np.outer(jw, jw)
    return d


def _naive_forward(par: DynamicsParams, q: NDArray[np.float64], qd: NDArray[np.float64], tau: NDArray[np.float64],
                   force: NDArray[np.float64]) -> NDArray[np.float64]:
    n1 = par.n_joints
    h = 1e-6
    dd = np.array([(_naive_d(par, q + h * e) - _naive_d(par, q - h * e)) / (2 * h) for e in np.eye(n1)])
    c = 0.5 * (np.einsum("i,ikj->kj", qd, dd) + np.einsum("i,jki->kj", qd, dd) - np.einsum("i,kij->kj", qd, dd))
    u = lambda qq: par.gravity_mps2 * sum(  # noqa: E731
        m * y for m, y in zip(par.masses_kg[1:], forward_kinematics(par.lengths_m, qq).centres_m[1:, 1])
    )
    g = np.array([(u(q + h * e) - u(q - h * e)) / (2 * h) for e in np.eye(n1)])
    jac = np.array([(tip_position(par.lengths_m, q + h * e) - tip_position(par.lengths_m, q - h * e)) / (2 * h)
                    for e in np.eye(n1)]).T
    return np.linalg.solve(_naive_d(par, q), tau + jac.T @ force - c @ qd - g)


def _ik_baseline(lengths: NDArray[np.float64], target: NDArray[np.float64], lo: NDArray[np.float64],
                 hi: NDArray[np.float64]) -> NDArray[np.float64]:
    res = minimize(lambda q: 0.5 * float(q[1:] @ q[1:]), np.zeros(lengths.shape[0]), method="SLSQP",
                   bounds=list(zip(lo, hi)),
                   constraints=[{"type": "eq", "fun": lambda q: tip_position(lengths, q) - target}],
                   options={"maxiter": 200, "ftol": 1e-14})
    return np.asarray(res.x)


def run() -> dict[str, Any]:
    prof = load_profile("thesis4")
    base = DynamicsParams.from_profile(prof)
    par = DynamicsParams.build(lengths_m=base.lengths_m, masses_kg=base.masses_kg,
                               inertias_kgm2=base.inertias_kgm2, gravity_mps2=9.81)
    q = np.array([0.02, 0.3, -0.2, 0.4])
    qd = np.array([0.01, 1.0, -0.5, 0.8])
    tau = np.array([0.1, 1e-3, -2e-3, 5e-4])
    force = np.array([-0.94, 0.1])
    n = 2000
    t_fd, fast = _best_of(lambda: [forward_dynamics(par, q, qd, tau, tip_force_xy_n=force) for _ in range(n)], 3)
    t_naive, slow = _best_of(lambda: [_naive_forward(par, q, qd, tau, force) for _ in range(n // 20)], 1)
    per_fd, per_naive = t_fd / n, t_naive / (n // 20)
    lengths = prof.geometry.lengths_m
    lo, hi = np.asarray(prof.limits.position_min), np.asarray(prof.limits.position_max)
    tip = forward_kinematics(lengths, [0.03, 0.2, 0.15, -0.1]).tip
    target = np.array([tip.x_m, tip.y_m])
    m = 20
    t_ik, res = _best_of(lambda: [solve_ik(profile=prof, target_xy_m=target) for _ in range(m)], 3)
    t_ik_base, q_base = _best_of(lambda: [_ik_baseline(lengths, target, lo, hi) for _ in range(m)], 3)
    base_resid = float(np.linalg.norm(tip_position(lengths, q_base[-1]) - target))
    return {
        "forward_dynamics_s": per_fd,
        "forward_dynamics_naive_baseline_s": per_naive,
        "forward_dynamics_speedup_vs_naive": per_naive / per_fd,
        "forward_dynamics_share_of_1khz": per_fd / 1e-3,
        "forward_dynamics_max_rel_diff_vs_naive": float(np.max(np.abs(fast[-1] - slow[-1]) / np.abs(slow[-1]))),
        "ik_s": t_ik / m,
        "ik_residual_m": float(res[-1].residual_m),
        "ik_fd_baseline_s": t_ik_base / m,
        "ik_fd_baseline_residual_m": base_resid,
        "ik_time_ratio_vs_fd_baseline": (t_ik / m) / (t_ik_base / m),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
