"""``needle report``: what a run did, from its bag alone (rosbags; no ROS graph).

:func:`extract` turns the bag into time series (SI units, time in s from the
first message); :func:`summarize` computes the figures of ``summary.json``;
:func:`write_report` also draws the plots (:mod:`.report_plots`).

Figures (``summary.json``)
--------------------------
``targeting_error_m``
    Distance in the x-y plane from the last ``/needle/tip_pose`` to the target.
    The target is ``--target``, else the bag's ``needle.target`` custom data
    (``"x,y"`` or ``"x,y,z"``, m), else the tip position of the last planned
    trajectory's last point (forward kinematics of the rig profile), and
    ``target_source`` says which.
``peak_force_n``
    Largest magnitude of the ``/needle/tip_wrench`` force; ``peak_axial_force_n``
    the largest ``TissueState.axial_force``.
``puncture_time_s``
    The first finite ``TissueState.puncture_time``, else the time of the first
    state whose phase is ``punctured``; null if the capsule was not punctured.
``steps_lost``
    Per motor, the last ``effort`` of ``/needle/motor_states_executed`` (the
    simulator counts lost steps there); when absent, the last commanded
    (``/needle/motor_states``) minus the last executed position.
``bending_energy_j``
    The last ``TissueState.bending_energy`` (J), and its maximum.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from .reading import custom_data, read_decoded

__all__ = ["Series", "RunData", "extract", "planned_tip_paths", "summarize", "write_report"]

F64 = NDArray[np.float64]


def _stamp_s(msg: Any) -> float:
    st = msg.header.stamp
    return float(st.sec) + 1e-9 * float(st.nanosec)


@dataclass
class Series:
    """Samples of one quantity: times (s) and values, shape (n,) or (n, k)."""

    t_s: list[float] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)

    def arrays(self) -> tuple[F64, NDArray[Any]]:
        return np.asarray(self.t_s, dtype=np.float64), np.asarray(self.values)

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass
class RunData:
    """A run's time series, times in s from ``t0_s`` (the first message's log time)."""

    t0_s: float = 0.0
    tip_xy_m: Series = field(default_factory=Series)
    force_n: Series = field(default_factory=Series)  # (n, 3)
    phase: Series = field(default_factory=Series)  # str
    axial_force_n: Series = field(default_factory=Series)
    puncture_time_s: list[float] = field(default_factory=list)
    bending_energy_j: Series = field(default_factory=Series)
    joint_names: tuple[str, ...] = ()
    joints: Series = field(default_factory=Series)  # (n, n_joints)
    commanded_steps: dict[str, Series] = field(default_factory=dict)
    executed_steps: dict[str, Series] = field(default_factory=dict)
    lost_steps: dict[str, Series] = field(default_factory=dict)
    trajectories: list[tuple[tuple[str, ...], F64]] = field(default_factory=list)  # (names, positions (m, n))
    custom: dict[str, str] = field(default_factory=dict)


def _motor_series(target: dict[str, Series], msg: Any, t: float, attr: str) -> None:
    values = list(getattr(msg, attr))
    for i, name in enumerate(msg.name):
        if i < len(values):
            target.setdefault(str(name), Series()).t_s.append(t)
            target[str(name)].values.append(float(values[i]))


def extract(bag: Path | str) -> RunData:
    """Read the bag's rig topics into time series.

    Message times are the log (receive) times relative to the first message,
    so that series from nodes with different clocks share one axis.
    """
    data = RunData(custom=custom_data(bag))
    t0: float | None = None
    for raw, msg in read_decoded(bag):
        t_abs = raw.timestamp_ns * 1e-9
        if t0 is None:
            t0 = data.t0_s = t_abs
        t = t_abs - t0
        topic = raw.topic
        if topic == "/needle/tip_pose":
            data.tip_xy_m.t_s.append(t)
            data.tip_xy_m.values.append((msg.pose.position.x, msg.pose.position.y))
        elif topic == "/needle/tip_wrench":
            f = msg.wrench.force
            data.force_n.t_s.append(t)
            data.force_n.values.append((f.x, f.y, f.z))
        elif topic == "/needle/tissue_state":
            data.phase.t_s.append(t)
            data.phase.values.append(str(msg.phase))
            data.axial_force_n.t_s.append(t)
            data.axial_force_n.values.append(float(msg.axial_force))
            data.bending_energy_j.t_s.append(t)
            data.bending_energy_j.values.append(float(msg.bending_energy))
            if math.isfinite(msg.puncture_time):
                data.puncture_time_s.append(float(msg.puncture_time))
        elif topic == "/needle/joint_states":
            names = tuple(str(n) for n in msg.name)
            if not data.joint_names:
                data.joint_names = names
            if names == data.joint_names and len(msg.position) == len(names):
                data.joints.t_s.append(t)
                data.joints.values.append([float(x) for x in msg.position])
        elif topic == "/needle/motor_states":
            _motor_series(data.commanded_steps, msg, t, "position")
        elif topic == "/needle/motor_states_executed":
            _motor_series(data.executed_steps, msg, t, "position")
            _motor_series(data.lost_steps, msg, t, "effort")
        elif topic == "/needle/joint_trajectory":
            names = tuple(str(n) for n in msg.joint_names)
            pts = [list(p.positions) for p in msg.points if len(p.positions) == len(names)]
            if pts:
                data.trajectories.append((names, np.asarray(pts, dtype=np.float64)))
    return data


def planned_tip_paths(data: RunData, *, lengths_m: F64, joint_order: Sequence[str]) -> list[F64]:
    """The tip path (shape (m, 2), m) of every planned trajectory, by forward kinematics.

    Joints missing from a trajectory are taken as 0.
    """
    from needle_core.kinematics import tip_position

    paths = []
    for names, pos in data.trajectories:
        index = {n: i for i, n in enumerate(names)}
        q = np.zeros((pos.shape[0], len(joint_order)))
        for j, name in enumerate(joint_order):
            if name in index:
                q[:, j] = pos[:, index[name]]
        paths.append(np.array([tip_position(lengths_m, row) for row in q]))
    return paths


def _target_from(data: RunData, target_m: Sequence[float] | None, paths: list[F64]) -> tuple[tuple[float, float] | None, str]:
    if target_m is not None:
        return (float(target_m[0]), float(target_m[1])), "command line"
    text = data.custom.get("needle.target")
    if text:
        parts = [float(v) for v in text.split(",")]
        return (parts[0], parts[1]), "bag metadata (needle.target)"
    if paths:
        return (float(paths[-1][-1, 0]), float(paths[-1][-1, 1])), "end of the last planned trajectory"
    return None, "none"


def summarize(data: RunData, *, target: tuple[float, float] | None, target_source: str) -> dict[str, Any]:
    """The figures of ``summary.json`` (see the module docstring)."""
    out: dict[str, Any] = {"target_m": list(target) if target else None, "target_source": target_source}
    if len(data.tip_xy_m):
        final = np.asarray(data.tip_xy_m.values[-1], dtype=np.float64)
        out["final_tip_m"] = final.tolist()
        out["targeting_error_m"] = float(np.hypot(*(final - np.asarray(target)))) if target else None
    else:
        out["final_tip_m"] = out["targeting_error_m"] = None
    forces = np.asarray(data.force_n.values, dtype=np.float64).reshape(-1, 3)
    out["peak_force_n"] = float(np.max(np.linalg.norm(forces, axis=1))) if len(forces) else None
    out["peak_axial_force_n"] = float(np.max(np.abs(data.axial_force_n.values))) if len(data.axial_force_n) else None
    if data.puncture_time_s:
        out["puncture_time_s"] = data.puncture_time_s[0]
    else:
        hits = [t for t, p in zip(data.phase.t_s, data.phase.values) if p == "punctured"]
        out["puncture_time_s"] = hits[0] if hits else None
    lost: dict[str, int] = {}
    for motor in sorted(set(data.executed_steps) | set(data.commanded_steps)):
        if motor in data.lost_steps and len(data.lost_steps[motor]):
            lost[motor] = int(round(data.lost_steps[motor].values[-1]))
        elif motor in data.commanded_steps and motor in data.executed_steps:
            lost[motor] = int(round(data.commanded_steps[motor].values[-1] - data.executed_steps[motor].values[-1]))
    out["steps_lost"] = lost
    out["steps_lost_total"] = int(sum(abs(v) for v in lost.values()))
    energies = data.bending_energy_j.values
    out["bending_energy_j"] = float(energies[-1]) if energies else None
    out["max_bending_energy_j"] = float(max(energies)) if energies else None
    out["duration_s"] = max([s.t_s[-1] for s in (data.tip_xy_m, data.force_n, data.joints, data.phase) if len(s)], default=0.0)
    return out


def write_report(
    bag: Path | str,
    *,
    out_dir: Path | str,
    target_m: Sequence[float] | None = None,
    profile: str | None = None,
) -> dict[str, Any]:
    """Write ``tip_path.png``, ``force_phase.png``, ``motor_steps.png``,
    ``joint_angles.png`` and ``summary.json`` into ``out_dir``; return the summary.

    ``profile`` (for the planned path's kinematics) defaults to the ``profile``
    parameter the recorder captured from the planner, driver or tissue_sim,
    else ``prototype`` (the nodes' default).
    """
    from needle_core.profiles import load_profile

    from . import report_plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = extract(bag)
    rig = load_profile(profile or _recorded_profile(data.custom))
    paths = planned_tip_paths(data, lengths_m=rig.geometry.lengths_m, joint_order=rig.joint_names) if data.trajectories else []
    target, source = _target_from(data, target_m, paths)
    summary = summarize(data, target=target, target_source=source)
    summary["profile"] = rig.name
    summary["bag"] = str(bag)
    summary["plots"] = report_plots.draw_all(data, planned=paths, target=target, out_dir=out)
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=2, sort_keys=True) + "\n")
    return summary


def _recorded_profile(custom: Mapping[str, str]) -> str:
    for node in ("planner", "driver", "tissue_sim", "hardware_sim"):
        text = custom.get(f"needle.params./{node}")
        if text:
            value = json.loads(text).get("profile")
            if isinstance(value, str) and value:
                return value
    return "prototype"


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj
