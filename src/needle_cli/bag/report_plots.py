"""The report's plots (matplotlib, Agg): drawing only, the numbers come from
:mod:`.report`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .report import RunData

__all__ = ["draw_all"]

_PHASES = ("outside", "pre_puncture", "punctured")


def _figure(**kw: Any) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(**kw)


def _save(fig: Any, path: Path) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def tip_path(data: RunData, *, planned: list[NDArray[np.float64]], target: tuple[float, float] | None, path: Path) -> str:
    fig, ax = _figure(figsize=(7, 4.5))
    for k, p in enumerate(planned):
        last = k == len(planned) - 1
        ax.plot(p[:, 0] * 1e3, p[:, 1] * 1e3, "--", color="C0", alpha=1.0 if last else 0.35,
                label="planned" if last else None)
    if len(data.tip_xy_m):
        _, xy = data.tip_xy_m.arrays()
        ax.plot(xy[:, 0] * 1e3, xy[:, 1] * 1e3, "-", color="C1", label="actual (tip_pose)")
    if target is not None:
        ax.plot(target[0] * 1e3, target[1] * 1e3, "x", color="C3", ms=10, mew=2, label="target")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("Tip path in the x-y plane")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return _save(fig, path)


def force_phase(data: RunData, *, path: Path) -> str:
    fig, ax = _figure(figsize=(7, 4.5))
    if len(data.force_n):
        t, f = data.force_n.arrays()
        for i, name in enumerate("xyz"):
            ax.plot(t, f[:, i], label=f"F{name}")
    if len(data.axial_force_n):
        t, fa = data.axial_force_n.arrays()
        ax.plot(t, fa, ":", color="k", label="axial (tissue_state)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("force (N)")
    ax.grid(True, alpha=0.3)
    if len(data.phase):
        ax2 = ax.twinx()
        t, ph = data.phase.arrays()
        levels = [(_PHASES.index(p) if p in _PHASES else -1) for p in ph]
        ax2.step(t, levels, where="post", color="C7", alpha=0.6, label="phase")
        ax2.set_yticks(range(len(_PHASES)))
        ax2.set_yticklabels(_PHASES)
        ax2.set_ylim(-0.5, len(_PHASES) - 0.5)
    ax.set_title("Tip force components and tissue phase")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left")
    return _save(fig, path)


def motor_steps(data: RunData, *, path: Path) -> str:
    fig, ax = _figure(figsize=(7, 4.5))
    for i, motor in enumerate(sorted(set(data.commanded_steps) | set(data.executed_steps))):
        if motor in data.commanded_steps:
            t, v = data.commanded_steps[motor].arrays()
            ax.step(t, v, where="post", color=f"C{i}", label=f"{motor} commanded")
        if motor in data.executed_steps:
            t, v = data.executed_steps[motor].arrays()
            ax.plot(t, v, "--", color=f"C{i}", label=f"{motor} executed")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position (steps)")
    ax.set_title("Motor steps: commanded vs executed")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best")
    return _save(fig, path)


def joint_angles(data: RunData, *, path: Path) -> str:
    fig, ax = _figure(figsize=(7, 4.5))
    if len(data.joints):
        t, q = data.joints.arrays()
        for j, name in enumerate(data.joint_names):
            if name == "insertion":
                continue
            ax.plot(t, q[:, j], label=f"{name} (rad)")
        if "insertion" in data.joint_names:
            ax2 = ax.twinx()
            ax2.plot(t, q[:, data.joint_names.index("insertion")] * 1e3, color="k", alpha=0.5, label="insertion")
            ax2.set_ylabel("insertion (mm)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("angle (rad)")
    ax.set_title("Joint positions (joint_states)")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best")
    return _save(fig, path)


def draw_all(data: RunData, *, planned: list[NDArray[np.float64]], target: tuple[float, float] | None, out_dir: Path) -> list[str]:
    """Draw every plot into ``out_dir``; return the file names."""
    return [
        tip_path(data, planned=planned, target=target, path=out_dir / "tip_path.png"),
        force_phase(data, path=out_dir / "force_phase.png"),
        motor_steps(data, path=out_dir / "motor_steps.png"),
        joint_angles(data, path=out_dir / "joint_angles.png"),
    ]
