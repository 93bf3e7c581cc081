"""The tissue simulation: prescribed needle motion in, tissue forces and tip pose out.

Dynamics decision
    The steppers hold the joints (a stepper at rest is a stiff position servo,
    and the forward stage is a lead screw), so the rigid-body motion of the needle
    is *prescribed* by the joint states; the links' own dynamics do not feed back
    on q. What is integrated is the tissue: the Maxwell-arm states of the SLS
    cells and the track memory, stepped at the physics rate (1 kHz by default,
    well above the SLS bandwidth E2/eta ~ 1 rad/s and the joint motion of
    Ch 5.4, 0.4-0.8 rad/s). The links' elastic deflection is quasi-static: their
    first bending mode (a 0.13 m aluminium cantilever, EI ~ 140 N m^2) is in the
    kHz range, so inertia is negligible at these speeds and the beam is solved in
    equilibrium with the tissue every step (lateral.py).

    The needle slides along its track at the stage velocity qd[0]: that is the
    relative velocity of the friction law (the links' rotation moves the shaft
    sideways, into the SLS cells, and only to second order along the track).
    Axial forces are resolved along the insertion axis x, as TissueState states them.

    The forces the tissue puts on the needle come back as joint loads
    tau = sum_i J_i^T F_i (the generalised force of the tissue, one Jacobian per
    point of application; kinematics.jacobian for a tip force): an actuator that
    holds still supplies -tau, and dynamics.inverse_dynamics adds D qdd + C qd + G.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigError, InputError
from ..kinematics import TipPose, check_q
from ..profiles import RigProfile
from .axial import AxialForces, AxialModel
from .lateral import BeamModel, LateralModel, LateralResult
from .profile import TissueProfile

__all__ = ["SimConfig", "TissueOutput", "TissueSimulator", "generalised_force", "inserted_lengths_m", "run_motion"]

_F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SimConfig:
    """Physics settings.

    rate_hz : nominal physics rate (Hz): the first step's period and the rate a
        caller should step at. element_m : beam element length (m). cell_m : tissue
        cell spacing (m). thesis_literal_friction : evaluate Eq 2.3 as printed.
        cache_factors : cache the beam-tissue Cholesky factors (False: the
        benchmark's naive dense re-solve every step).
    """

    rate_hz: float = 1000.0
    element_m: float = 0.004
    cell_m: float = 2.5e-4
    thesis_literal_friction: bool = False
    cache_factors: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 10.0 <= self.rate_hz <= 1.0e5):
            raise ConfigError("rate_hz", self.rate_hz, "a rate in Hz >= 10 and <= 100000")
        if not (math.isfinite(self.element_m) and 1e-4 <= self.element_m <= 0.1):
            raise ConfigError("element_m", self.element_m, "a length in m >= 0.0001 and <= 0.1")
        if not (math.isfinite(self.cell_m) and 1e-5 <= self.cell_m <= 0.01):
            raise ConfigError("cell_m", self.cell_m, "a length in m >= 1e-05 and <= 0.01")


class TissueOutput(NamedTuple):
    """One physics step's result. Axial forces: N, positive opposes insertion.

    ``wrench_xy_n`` / ``wrench_torque_nm``: resultant of the tissue's force on the
    needle, expressed at the (deflected) tip, world frame. ``joint_load`` is
    tau = sum J^T F, shape (n + 1,): stage (N) then joints (N m).
    """

    t_s: float
    tip: TipPose
    tip_rigid: TipPose
    wrench_xy_n: tuple[float, float]
    wrench_torque_nm: float
    phase: str
    layer: str
    layer_index: int
    depth_m: float
    inserted_length_m: float
    stiffness_force_n: float
    cutting_force_n: float
    friction_force_n: float
    axial_force_n: float
    lateral_force_n: float
    tip_deflection_m: float
    bending_energy_j: float
    tissue_stored_energy_j: float
    tissue_dissipated_j: float
    work_on_tissue_j: float
    puncture_time_s: float
    stage_load_n: float
    stage_velocity_mps: float
    joint_load: tuple[float, ...]


def inserted_lengths_m(
    joints_m: _F64 | Sequence[Sequence[float]], *, surface_x_m: float, tissue: TissueProfile, deepest_m: float, punctured: int
) -> tuple[list[float], list[float]]:
    """Needle length inside each cut layer, and per segment (arc length, m).

    Parameters
    ----------
    joints_m : ndarray or nested list, shape (n + 2, 2)
        FkResult.joints_m: the needle polyline from the carrier's rear to the tip.
    punctured : int
        Layers ``[0, punctured)`` are open; the track ends at ``deepest_m`` past the surface.

    Returns
    -------
    per_layer : list of float, length n_layers
    per_segment : list of float, length n + 1 (carrier, then each revolute link)
    """
    pts = joints_m.tolist() if isinstance(joints_m, np.ndarray) else joints_m
    segs = []
    for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
        dx = abs(x1 - x0)
        # Arc length per unit of x along this straight segment.
        segs.append((min(x0, x1), max(x0, x1), math.hypot(x1 - x0, y1 - y0) / dx if dx > 1e-15 else 0.0))
    per_layer: list[float] = []
    per_seg = [0.0] * len(segs)
    for k, layer in enumerate(tissue.layers):
        hi_depth = min(layer.end_depth_m, deepest_m)
        if k >= punctured or hi_depth <= layer.start_depth_m:
            per_layer.append(0.0)
            continue
        a = surface_x_m + layer.start_depth_m
        b = surface_x_m + hi_depth
        total = 0.0
        for i, (lo, hi, per_x) in enumerate(segs):
            span = min(hi, b) - max(lo, a)
            if span > 0.0:
                per_seg[i] += span * per_x
                total += span * per_x
        per_layer.append(total)
    return per_layer, per_seg


def generalised_force(
    joints_m: _F64, *, points_m: _F64, forces_n: _F64, link_of_point: NDArray[np.intp]
) -> _F64:
    """tau = sum_i J_i^T F_i for world forces at points on the needle.

    Parameters
    ----------
    joints_m : ndarray, shape (n + 2, 2)
        FkResult.joints_m.
    points_m, forces_n : ndarray, shape (m, 2)
        Points of application and forces (N), world frame.
    link_of_point : ndarray of int, shape (m,)
        -1 for the carrier, k = 0..n-1 for revolute link k.

    Returns
    -------
    ndarray, shape (n + 1,)
        Stage force (N), then one torque per revolute joint (N m).
    """
    n = joints_m.shape[0] - 2
    tau = np.zeros(n + 1)
    tau[0] = float(np.sum(forces_n[:, 0]))
    for j in range(n):
        sel = link_of_point >= j
        if not sel.any():
            continue
        r = points_m[sel] - joints_m[1 + j]
        f = forces_n[sel]
        tau[1 + j] = float(np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]))
    return tau


class TissueSimulator:
    """Steps the tissue for a prescribed needle motion.

    Parameters
    ----------
    rig : RigProfile
    tissue : TissueProfile
    config : SimConfig
    """

    def __init__(self, *, rig: RigProfile, tissue: TissueProfile, config: SimConfig = SimConfig()) -> None:
        self.rig = rig
        self.tissue = tissue
        self.config = config
        self.lengths_m = rig.geometry.lengths_m
        self._lengths_list: list[float] = self.lengths_m.tolist()
        self.beam = BeamModel(
            link_lengths_m=rig.geometry.link_lengths_m, ei_nm2=rig.flexural_rigidity_nm2, element_m=config.element_m
        )
        self.axial = AxialModel(tissue=tissue, thesis_literal=config.thesis_literal_friction)
        self.lateral = LateralModel(
            beam=self.beam, tissue=tissue, cell_m=config.cell_m, cache_factors=config.cache_factors
        )
        self._node_rows = 1 + self.beam.node_link
        self._node_offsets = self.beam.node_offset_m[:, None]
        n_rev = rig.n_revolute
        self._node_mask = np.array(
            [(self.beam.node_link[1:] >= j).astype(np.float64) for j in range(n_rev)]
        ).reshape(n_rev, -1)
        self.t_start_s: float | None = None
        self.t_last_s: float | None = None
        self.v_last_mps = 0.0
        self.last: TissueOutput | None = None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.rig.joint_names

    def step(self, t_s: float, q: ArrayLike, qd: ArrayLike) -> TissueOutput:
        """Advance to time ``t_s`` (s) with joint positions ``q`` and velocities ``qd``.

        Parameters
        ----------
        q, qd : array_like, shape (n + 1,)
            Insertion (m), theta2, ... (rad) and their rates (m/s, rad/s).

        Raises
        ------
        InputError
            Non-finite time or joint values (naming the field), or time going backwards.
        """
        try:
            t_s = float(t_s)
        except (TypeError, ValueError):
            raise InputError("t_s", t_s, "must be a finite time in s") from None
        if not math.isfinite(t_s):
            raise InputError("t_s", t_s, "must be a finite time in s")
        try:
            both = np.array((q, qd), dtype=np.float64)
            ok = both.shape == (2, self.rig.n_joints) and bool(np.isfinite(both).all())
        except (TypeError, ValueError):
            ok = False
        if not ok:
            both = np.array(
                (check_q(q, self.rig.n_joints, field="q"), check_q(qd, self.rig.n_joints, field="qd"))
            )
        if self.t_last_s is not None:
            if t_s < self.t_last_s:
                raise InputError(
                    "t_s",
                    t_s,
                    f"time went backwards by {self.t_last_s - t_s:.6g} s (last step at {self.t_last_s:.9g} s)",
                )
            if t_s == self.t_last_s and self.last is not None:
                return self.last
            dt = t_s - self.t_last_s
        else:
            self.t_start_s = t_s
            dt = 1.0 / self.config.rate_hz
        v = float(both[1, 0])
        a = (v - self.v_last_mps) / dt if self.t_last_s is not None else 0.0
        # The polyline in plain floats: for three or four bodies this beats numpy's call overhead.
        q_list = both[0].tolist()
        lengths = self._lengths_list
        x = q_list[0] + lengths[0]
        y = 0.0
        pts = [[q_list[0], 0.0], [x, 0.0]]
        phi = 0.0
        cs: list[list[float]] = []
        for length, angle in zip(lengths[1:], q_list[1:]):
            phi += angle
            c, sn = math.cos(phi), math.sin(phi)
            cs.append([c, sn])
            x += length * c
            y += length * sn
            pts.append([x, y])
        joints = np.array(pts)
        cos_last, sin_last = cs[-1] if cs else (1.0, 0.0)
        rigid = TipPose(x, y, phi)
        surface = self.tissue.surface_x_m
        per_layer, per_seg = inserted_lengths_m(
            pts,
            surface_x_m=surface,
            tissue=self.tissue,
            deepest_m=self.axial.deepest_m,
            punctured=self.axial.next_layer,
        )
        ax = self.axial.update(t_s=t_s, depth_m=rigid.x_m - surface, v_mps=v, a_mps2=a, inserted_m=per_layer)
        nodes_xy = joints[self._node_rows] + self._node_offsets * np.array(cs)[self.beam.node_link]
        lat = self.lateral.step(t_s=t_s, dt_s=dt, node_xy_m=nodes_xy, surface_x_m=surface)
        w_tip = lat.tip_deflection_m
        tip = TipPose(
            rigid.x_m - w_tip * sin_last,
            rigid.y_m + w_tip * cos_last,
            rigid.heading_rad + lat.tip_rotation_rad,
        )
        self.lateral.cut_to(deepest_m=self.axial.deepest_m, tip_y_m=tip.y_m)
        out = self._output(t_s=t_s, v=v, pts=pts, tip=tip, rigid=rigid, ax=ax, lat=lat,
                           nodes_xy=nodes_xy, per_seg=per_seg)
        self.t_last_s = t_s
        self.v_last_mps = v
        self.last = out
        return out

    def _output(
        self,
        *,
        t_s: float,
        v: float,
        pts: list[list[float]],
        tip: TipPose,
        rigid: TipPose,
        ax: AxialForces,
        lat: LateralResult,
        nodes_xy: _F64,
        per_seg: list[float],
    ) -> TissueOutput:
        # Points of application: the tip (stiffness + cutting, along -x), each
        # segment's inserted part (its share of the friction, at the middle of that
        # part) and the beam nodes (the SLS reaction, along y).
        n_rev = len(pts) - 2
        fx_tip = -(ax.stiffness_n + ax.cutting_n)
        total_in = sum(per_seg)
        fric: list[tuple[int, float, float]] = []  # (segment, y of application, fx)
        if total_in > 0.0:
            for k, length in enumerate(per_seg):
                if length > 0.0:
                    (x0, y0), (x1, y1) = pts[k], pts[k + 1]
                    seg = math.hypot(x1 - x0, y1 - y0)
                    y_mid = y1 - 0.5 * length * (y1 - y0) / seg
                    fric.append((k, y_mid, -ax.friction_n * length / total_in))
        fy = lat.node_force_n[1:]
        xn = nodes_xy[1:, 0]
        s0 = self._node_mask @ fy
        s1 = self._node_mask @ (xn * fy)
        tau = [fx_tip + sum(f for _, _, f in fric)]
        for j in range(n_rev):
            jx, jy = pts[1 + j]
            t = -(tip.y_m - jy) * fx_tip + float(s1[j] - jx * s0[j])
            t += sum(-(y - jy) * f for k, y, f in fric if k - 1 >= j)
            tau.append(t)
        fy_total = lat.lateral_force_n
        torque = float((xn * fy).sum()) - tip.x_m * fy_total - sum((y - tip.y_m) * f for _, y, f in fric)
        t0 = self.t_start_s if self.t_start_s is not None else t_s
        first = ax.puncture_times_s[0] if ax.puncture_times_s else math.nan
        punct = next((p for p in ax.puncture_times_s if not math.isnan(p)), first)
        return TissueOutput(
            t_s=t_s,
            tip=tip,
            tip_rigid=rigid,
            wrench_xy_n=(tau[0], fy_total),
            wrench_torque_nm=torque,
            phase=ax.phase.value,
            layer=self.tissue.layers[ax.layer_index].name if ax.layer_index >= 0 else "",
            layer_index=ax.layer_index,
            depth_m=ax.depth_m,
            inserted_length_m=total_in,
            stiffness_force_n=ax.stiffness_n,
            cutting_force_n=ax.cutting_n,
            friction_force_n=ax.friction_n,
            axial_force_n=ax.total_n,
            lateral_force_n=fy_total,
            tip_deflection_m=lat.tip_deflection_m,
            bending_energy_j=lat.bending_energy_j,
            tissue_stored_energy_j=lat.stored_energy_j,
            tissue_dissipated_j=lat.dissipated_j,
            work_on_tissue_j=lat.work_j,
            puncture_time_s=punct - t0,
            stage_load_n=-tau[0],
            stage_velocity_mps=v,
            joint_load=tuple(tau),
        )


def run_motion(
    sim: TissueSimulator, *, t_s: Sequence[float], q: _F64, qd: _F64
) -> list[TissueOutput]:
    """Step ``sim`` through sampled joint states (rows of q, qd); a convenience for tests and the CLI."""
    return [sim.step(float(t), q[i], qd[i]) for i, t in enumerate(t_s)]
