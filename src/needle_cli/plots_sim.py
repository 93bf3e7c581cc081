"""Figures of the Ch 5.5 force cases (like the thesis's Figs 5.8-5.17), drawn with matplotlib Agg."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from needle_core.tissue.cases import CASE_TEXT, CaseResult, ForceCase

__all__ = ["plot_case"]


def plot_case(*, result: CaseResult, others: Mapping[ForceCase, CaseResult], out_path: str | Path) -> Path:
    """Tip trajectory of one case (and the others' deflections for comparison); return the file.

    Panels: tip y against tip x (Fig 5.8), tip y against time (Figs 5.10, 5.12,
    5.14, 5.16), tip x against time (Figs 5.9, 5.11, ...), link deflection (um).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10.0, 7.5))
    t = result.t_s
    ax = axes[0, 0]
    ax.plot(1e3 * result.tip_m[:, 0], 1e3 * result.tip_m[:, 1])
    ax.set_xlabel("tip x (mm)")
    ax.set_ylabel("tip y (mm)")
    ax.set_title("Tip path (cf. Fig 5.8)")
    ax = axes[0, 1]
    ax.plot(t, 1e3 * result.tip_m[:, 1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tip y (mm)")
    ax.set_title("Normal to insertion (cf. Figs 5.10-5.16)")
    ax = axes[1, 0]
    ax.plot(t, 1e3 * result.tip_m[:, 0])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tip x (mm)")
    ax.set_title("Along insertion (cf. Figs 5.11-5.17)")
    ax = axes[1, 1]
    ax.plot(t, 1e6 * result.deflection_m, label=f"case {result.case.value}", lw=2)
    for case, r in others.items():
        ax.plot(r.t_s, 1e6 * r.deflection_m, label=f"case {case.value}", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("link deflection at tip (um)")
    ax.set_title("Effect of the forces (elastic links)")
    ax.legend(fontsize=8)
    fig.suptitle(f"Case {result.case.value}: {CASE_TEXT[result.case]} ({result.config.angle_unit} amplitude)")
    fig.tight_layout()
    out = Path(out_path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
