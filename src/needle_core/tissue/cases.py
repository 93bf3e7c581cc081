"""The four needle-tissue force assumptions of Ch 5.5, with the Ch 5.4 actuation.

Actuation (Ch 5.4), integrated from rest:

* insertion at 3 mm/s;
* theta2'' = -2 (4 pi/32)^2 sin(4 pi t/32 + pi/2), theta3'' = 2 (4 pi/16)^2 sin(4 pi t/16 + pi/2).

The thesis gives no unit for the amplitude 2. Integrated from rest these are
theta2 = 2 (cos(w1 t) - 1) and theta3 = 2 (1 - cos(w2 t)): 2 *degrees* keeps the
links within 4 deg of straight; 2 radians would fold them back on themselves
(docs/thesis-notes.md item 9). ``angle_unit`` defaults to ``deg``; ``rad`` is
available for comparison.

Forces (Ch 5.5; the thesis's three links are our carrier, link 2 and link 3),
cutting 0.94 N, friction the step profile [0.5, 0, -1, -1.5, -1, 0.4] N held
1 s each (zero after 6 s: the thesis gives no more), every force along its
link's axis, opposing insertion:

I    cutting force on the needle tip only;
II   friction on the first link (carrier), 0.94 N cutting on links 2 and 3 each;
III  cutting and friction on all three links;
IV   friction on all three links, cutting on the tip.

Where the thesis's SimMechanics model needed a cylindrical joint (an extra,
unactuated rotation) to show any effect of the forces, here the forces act on
the elastic links (EI of the profile) held by the motors; the carrier is rigid
on the stage. The result is the honest consequence of that model: the forces
change the stage load and the joint loads but bend the aluminium links by
well under a micrometre, so the four tip trajectories coincide to that level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve

from ..errors import ConfigError
from ..profiles import RigProfile
from .lateral import BeamModel
from .simulator import generalised_force

__all__ = ["ForceCase", "CASE_TEXT", "CaseConfig", "CaseResult", "actuation", "run_case", "THESIS_COMPARISON"]

_F64 = NDArray[np.float64]


class ForceCase(str, Enum):
    I = "I"
    II = "II"
    III = "III"
    IV = "IV"


CASE_TEXT = {
    ForceCase.I: "cutting force on the needle tip only",
    ForceCase.II: "friction on the first link, cutting on links 2 and 3",
    ForceCase.III: "cutting and friction on all three links",
    ForceCase.IV: "friction on all three links, cutting on the tip",
}

THESIS_COMPARISON = (
    "Thesis (Figs 5.8-5.17): cases I and IV follow the prismatic-joint trend, case III an opposite "
    "trend and case II is noisy; the forces do not change the forward motion. Here: the forward "
    "motion is likewise unchanged (the stage is a stiff lead screw), but the lateral tip paths of "
    "all four cases agree to well under a micrometre, because the forces act along the links and "
    "the motors hold the joints: only the links' bending (EI) can respond, and it is stiff. The "
    "thesis's case-to-case differences came from its cylindrical joint, a free rotation that lets "
    "axial loads turn the shaft, and from solver noise; neither exists in the rig we model. The "
    "path itself comes from the joint motion: its extremes fall at t = 8 s and near t = 2-3 s, the "
    "times the thesis reports for cases I and IV (maximum at 8 s, minimum at 2 s), with the sign "
    "reversed: here y and the joint angles are positive counter-clockwise, and the thesis states no "
    "sign convention for its figures."
)


@dataclass(frozen=True)
class CaseConfig:
    """Ch 5.4-5.5 settings (SI; ``angle_unit`` applies to the actuation amplitude only)."""

    duration_s: float = 16.0
    dt_s: float = 0.001
    sample_s: float = 0.05
    insertion_speed_mps: float = 0.003
    cutting_force_n: float = 0.94
    friction_steps_n: tuple[float, ...] = (0.5, 0.0, -1.0, -1.5, -1.0, 0.4)
    friction_step_s: float = 1.0
    amplitude: float = 2.0
    angle_unit: str = "deg"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and 0.0 < self.duration_s <= 600.0):
            raise ConfigError("duration_s", self.duration_s, "a time in s > 0 and <= 600")
        if not (math.isfinite(self.dt_s) and 1e-5 <= self.dt_s <= 0.1):
            raise ConfigError("dt_s", self.dt_s, "a step in s >= 1e-05 and <= 0.1")
        if not (math.isfinite(self.sample_s) and self.sample_s >= self.dt_s):
            raise ConfigError("sample_s", self.sample_s, f"a period in s >= dt_s = {self.dt_s:g}")
        if self.angle_unit not in ("deg", "rad"):
            raise ConfigError("angle_unit", self.angle_unit, "one of deg, rad")

    @property
    def amplitude_rad(self) -> float:
        return math.radians(self.amplitude) if self.angle_unit == "deg" else self.amplitude

    def friction_n(self, t_s: float) -> float:
        k = int(t_s // self.friction_step_s)
        return self.friction_steps_n[k] if 0 <= k < len(self.friction_steps_n) else 0.0


class CaseResult(NamedTuple):
    """Sampled trajectory of one case. Arrays have one row per sample.

    q: (m, 3) joint states; tip_m / tip_rigid_m: (m, 2) tip with and without the
    links' deflection; deflection_m: (m,) normal tip deflection; stage_load_n: (m,);
    joint_load: (m, 3) tau = sum J^T F (N, N m).
    """

    case: ForceCase
    t_s: _F64
    q: _F64
    tip_m: _F64
    tip_rigid_m: _F64
    deflection_m: _F64
    stage_load_n: _F64
    joint_load: _F64
    config: CaseConfig


def actuation(config: CaseConfig) -> tuple[_F64, _F64, _F64]:
    """Integrate the Ch 5.4 accelerations from rest (trapezoidal rule at dt_s).

    Returns
    -------
    t_s : (m,), q : (m, 3), qd : (m, 3)
    """
    n = int(round(config.duration_s / config.dt_s)) + 1
    t: _F64 = np.arange(n, dtype=np.float64) * config.dt_s
    w1, w2 = 4 * math.pi / 32, 4 * math.pi / 16
    amp = config.amplitude_rad
    acc = np.column_stack(
        (
            np.zeros(n),
            -amp * w1**2 * np.sin(w1 * t + math.pi / 2),
            amp * w2**2 * np.sin(w2 * t + math.pi / 2),
        )
    )
    qd = np.zeros((n, 3))
    qd[1:] = np.cumsum(0.5 * (acc[1:] + acc[:-1]) * config.dt_s, axis=0)
    qd[:, 0] = config.insertion_speed_mps
    q = np.zeros((n, 3))
    q[1:] = np.cumsum(0.5 * (qd[1:] + qd[:-1]) * config.dt_s, axis=0)
    return t, q, qd


def _loads(case: ForceCase, cfg: CaseConfig, t_s: float, lengths: _F64, phi: _F64) -> list[tuple[int, float, _F64]]:
    """(link, offset from the link's start, world force) for one instant; link -1 is the carrier."""
    tangents = [np.array([1.0, 0.0])] + [np.array([math.cos(p), math.sin(p)]) for p in phi]
    links = list(range(-1, len(phi)))
    cut, fric = cfg.cutting_force_n, cfg.friction_n(t_s)
    out: list[tuple[int, float, _F64]] = []

    def along(link: int, offset: float, magnitude: float) -> None:
        out.append((link, offset, -magnitude * tangents[link + 1]))

    last = len(phi) - 1
    if case in (ForceCase.I, ForceCase.IV):
        along(last, lengths[-1], cut)
    if case is ForceCase.II:
        along(-1, 0.5 * lengths[0], fric)
        for k in range(len(phi)):
            along(k, lengths[k + 1], cut)
    if case is ForceCase.III:
        for k in links:
            along(k, lengths[k + 1], cut)
    if case in (ForceCase.III, ForceCase.IV):
        for k in links:
            along(k, 0.5 * lengths[k + 1], fric)
    return out


def run_case(case: ForceCase | str, *, rig: RigProfile, config: CaseConfig = CaseConfig()) -> CaseResult:
    """Simulate one Ch 5.5 case on ``rig`` (quasi-static links, joints prescribed)."""
    case = ForceCase(case)
    if rig.n_revolute != 2:
        raise ConfigError("profile", rig.name, "a rig with two revolute links (the Ch 5 three-link model)")
    beam = BeamModel(link_lengths_m=rig.geometry.link_lengths_m, ei_nm2=rig.flexural_rigidity_nm2)
    factor = cho_factor(beam.k_free)
    lengths = rig.geometry.lengths_m
    t_all, q_all, _qd = actuation(config)
    stride = max(1, int(round(config.sample_s / config.dt_s)))
    idx = np.arange(0, t_all.shape[0], stride)
    m = idx.shape[0]
    tip = np.zeros((m, 2))
    rigid = np.zeros((m, 2))
    defl = np.zeros(m)
    stage = np.zeros(m)
    tau = np.zeros((m, 3))
    for row, i in enumerate(idx):
        q = q_all[i]
        phi = np.cumsum(q[1:])
        joints = np.zeros((4, 2))
        joints[0] = (q[0], 0.0)
        joints[1] = (q[0] + lengths[0], 0.0)
        joints[2:, 0] = joints[1, 0] + np.cumsum(lengths[1:] * np.cos(phi))
        joints[2:, 1] = np.cumsum(lengths[1:] * np.sin(phi))
        loads = _loads(case, config, float(t_all[i]), lengths, phi)
        beam_loads = [ld for ld in loads if ld[0] >= 0]
        x = cho_solve(factor, beam.point_load_vector(loads=beam_loads, phi_rad=phi)) if beam_loads else np.zeros(
            beam.k_free.shape[0]
        )
        w_tip = float(x[-2])
        normal = np.array([-math.sin(phi[-1]), math.cos(phi[-1])])
        rigid[row] = joints[-1]
        tip[row] = joints[-1] + w_tip * normal
        defl[row] = w_tip
        pts = []
        for link, offset, _f in loads:
            start = joints[0] if link < 0 else joints[1 + link]
            direction = np.array([1.0, 0.0]) if link < 0 else np.array([math.cos(phi[link]), math.sin(phi[link])])
            pts.append(start + offset * direction)
        forces = np.array([f for _l, _o, f in loads]) if loads else np.zeros((0, 2))
        g = generalised_force(
            joints,
            points_m=np.array(pts).reshape(-1, 2),
            forces_n=forces.reshape(-1, 2),
            link_of_point=np.array([ld[0] for ld in loads], dtype=np.intp),
        )
        tau[row] = g
        stage[row] = -g[0]
    return CaseResult(
        case=case,
        t_s=t_all[idx],
        q=q_all[idx],
        tip_m=tip,
        tip_rigid_m=rigid,
        deflection_m=defl,
        stage_load_n=stage,
        joint_load=tau,
        config=config,
    )
