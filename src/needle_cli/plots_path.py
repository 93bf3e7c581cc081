"""Figures of the path optimisation (like the thesis's Figs 4.3-4.5), drawn with matplotlib Agg."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from needle_core.path_optimization import THESIS_EQ_4_7, PathResult
from needle_core.wave import SwimPath

__all__ = ["plot_paths"]


def plot_paths(
    *,
    increments: Sequence[PathResult],
    min_energy: PathResult,
    out_path: str | Path,
    eq_4_7_depths_m: Sequence[float] = (0.24, 0.30),
) -> Path:
    """Draw the thesis-method increments, Eq 4.7 and the min-energy path; return the file written.

    Lateral displacement is shown in mm against depth in cm, as the thesis's figures do.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7.5, 9.0))
    ax = axes[0]
    for r in increments:
        x = np.linspace(0.0, r.depth_m, 200)
        ax.plot(100 * x, 1e3 * SwimPath(r.c1, r.c2, r.k).y(x), lw=0.8)
    ax.set_title("Thesis method (Eq 4.5 + 4.6), one path per 1 cm increment")
    ax = axes[1]
    for d in eq_4_7_depths_m:
        x = np.linspace(0.0, d, 600)
        ax.plot(100 * x, 1e3 * SwimPath(*THESIS_EQ_4_7).y(x), label=f"Eq 4.7 to {100 * d:g} cm")
    ax.legend(loc="best")
    ax.set_title("Eq 4.7: y = (0.01x - 0.04x^2) sin(71x)  (Figs 4.4, 4.5)")
    ax = axes[2]
    x = np.linspace(0.0, min_energy.depth_m, 400)
    ax.plot(100 * x, 1e3 * SwimPath(min_energy.c1, min_energy.c2, min_energy.k).y(x), color="k")
    ax.plot([100 * min_energy.depth_m], [1e3 * SwimPath(min_energy.c1, min_energy.c2, min_energy.k).y(min_energy.depth_m)],
            "o", color="r")
    ax.set_title(f"Min-energy path: c1={min_energy.c1:.4g}, c2={min_energy.c2:.4g}, k={min_energy.k:.4g}")
    for ax in axes:
        ax.set_xlabel("depth x (cm)")
        ax.set_ylabel("y (mm)")
        ax.grid(True, lw=0.3)
    fig.tight_layout()
    out = Path(out_path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
