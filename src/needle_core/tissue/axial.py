"""Axial needle-insertion forces: stiffness, puncture, cutting and friction (Eq 2.1-2.4).

Sign convention: every force is the tissue's force on the needle along the
insertion axis, positive when it opposes forward (insertion) motion.

Phases (Simone & Okamura's model as the thesis states it, Ch 2.5):

``pre_puncture``
    The tip presses a layer's membrane: f = a1 z + a2 z^2 (Eq 2.2), z the depth
    past the point of contact. Elastic and reversible: retracting lowers it.
``puncture``
    When that force reaches the layer's puncture force the membrane fails: the
    time t_p is recorded and the stiffness force drops to zero (Fig 2.3).
``punctured``
    A constant cutting force acts on the tip while it advances into uncut tissue
    (Eq 2.4), plus the modified Karnopp friction along the inserted shaft
    (Eq 2.3), scaled by the length of needle in each layer.

The model remembers the deepest point reached (the end of the track): retraction
reverses the friction and removes the cutting force; re-insertion along the
track meets no new puncture and cuts only beyond that point. A layered profile
has one puncture per layer with a membrane (``puncture_force_n > 0``); a layer
without one is cut on arrival.

Eq 2.3 as printed has ``C sgn(zdot) + b zddot``. Karnopp's model (and the
description "damping coefficients") is viscous: ``b zdot``; and with ``C_n``
defined as the negative dynamic value, ``C_n sgn(zdot)`` would flip its sign.
The physics here is ``C + b zdot`` with C signed; ``thesis_literal=True``
evaluates the printed expression (docs/errata/tissue.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple, Sequence

from .profile import KarnoppParams, StiffnessParams, TissueProfile

__all__ = [
    "Phase",
    "AxialForces",
    "stiffness_force_n",
    "karnopp_friction_n",
    "combine_friction",
    "AxialModel",
]


class Phase(str, Enum):
    OUTSIDE = "outside"
    PRE_PUNCTURE = "pre_puncture"
    PUNCTURED = "punctured"


class AxialForces(NamedTuple):
    """Axial forces at one instant (N, positive opposes insertion)."""

    phase: Phase
    layer_index: int
    depth_m: float
    deepest_m: float
    stiffness_n: float
    cutting_n: float
    friction_n: float
    puncture_times_s: tuple[float, ...]

    @property
    def total_n(self) -> float:
        """Eq 2.1: f_needle = f_cutting + f_friction + f_stiffness."""
        return self.stiffness_n + self.cutting_n + self.friction_n


def stiffness_force_n(deformation_m: float, params: StiffnessParams) -> float:
    """Eq 2.2 inside its band: a1 z + a2 z^2 for z >= 0, else 0 (N)."""
    if deformation_m <= 0.0:
        return 0.0
    return params.a1_n_per_m * deformation_m + params.a2_n_per_m2 * deformation_m**2


def combine_friction(params: Sequence[KarnoppParams], lengths_m: Sequence[float]) -> KarnoppParams:
    """Total (not per-length) Karnopp parameters of a shaft spanning several layers.

    Forces and damping add with the length in each layer; the stiction band is
    the length-weighted mean (the first layer's when no length is inside).
    """
    if not params:
        return KarnoppParams(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-6)
    cn = cp = bn = bp = dn = dp = dv = total = 0.0
    for p, length in zip(params, lengths_m):
        cn += p.c_n_n_per_m * length
        cp += p.c_p_n_per_m * length
        bn += p.b_n_ns_per_m2 * length
        bp += p.b_p_ns_per_m2 * length
        dn += p.d_n_n_per_m * length
        dp += p.d_p_n_per_m * length
        dv += p.dv_half_mps * length
        total += length
    return KarnoppParams(cn, cp, bn, bp, dn, dp, dv / total if total > 0.0 else params[0].dv_half_mps)


def karnopp_friction_n(
    *,
    v_mps: float,
    a_mps2: float,
    f_applied_n: float,
    params: KarnoppParams,
    length_m: float = 1.0,
    thesis_literal: bool = False,
) -> float:
    """Modified Karnopp friction on ``length_m`` of shaft (Eq 2.3), N.

    Parameters
    ----------
    v_mps : float
        Relative velocity of the needle along the track (m/s), positive inserting.
    a_mps2 : float
        Relative acceleration (m/s^2); used only by the printed (literal) form.
    f_applied_n : float
        F_a, the sum of the non-frictional axial forces (N): inside the stiction
        band the friction balances it, up to the static limits.
    params : KarnoppParams
        Per-metre parameters (or totals with ``length_m = 1``).
    thesis_literal : bool
        Evaluate Eq 2.3 exactly as printed (``C sgn(zdot) + b zddot``; in the band
        ``max(D_n, F_a)`` / ``min(D_p, F_a)``) instead of the physics.
    """
    p = params
    dv = p.dv_half_mps
    if thesis_literal:
        sgn = math.copysign(1.0, v_mps) if v_mps != 0.0 else 0.0
        if v_mps <= -dv:
            return length_m * (p.c_n_n_per_m * sgn + p.b_n_ns_per_m2 * a_mps2)
        if v_mps <= 0.0:
            return max(length_m * p.d_n_n_per_m, f_applied_n)
        if v_mps < dv:
            return min(length_m * p.d_p_n_per_m, f_applied_n)
        return length_m * (p.c_p_n_per_m * sgn + p.b_p_ns_per_m2 * a_mps2)
    if v_mps <= -dv:
        return length_m * (p.c_n_n_per_m + p.b_n_ns_per_m2 * v_mps)
    if v_mps >= dv:
        return length_m * (p.c_p_n_per_m + p.b_p_ns_per_m2 * v_mps)
    # Stiction: friction holds F_a, but never beyond the static limits on either side.
    return min(max(f_applied_n, length_m * p.d_n_n_per_m), length_m * p.d_p_n_per_m)


@dataclass
class AxialModel:
    """The piecewise axial model with its memory (punctures, deepest point reached).

    Parameters
    ----------
    tissue : TissueProfile
    thesis_literal : bool
        Friction evaluated as Eq 2.3 is printed (see module docstring).
    """

    tissue: TissueProfile
    thesis_literal: bool = False
    next_layer: int = 0
    deepest_m: float = 0.0
    puncture_times_s: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.puncture_times_s = [math.nan] * len(self.tissue.layers)
        self._friction = [layer.friction for layer in self.tissue.layers]

    def punctured(self, index: int) -> bool:
        return index < self.next_layer

    def _advance_membranes(self, t_s: float, depth_m: float) -> float:
        """Puncture every membrane the tip has broken; return the stiffness force on it."""
        layers = self.tissue.layers
        while self.next_layer < len(layers):
            layer = layers[self.next_layer]
            contact = max(layer.start_depth_m, self.deepest_m)
            if depth_m < contact:
                return 0.0
            f = stiffness_force_n(depth_m - contact, layer.stiffness)
            if layer.puncture_force_n > 0.0 and f < layer.puncture_force_n:
                return f
            # Membrane broken (or none): the tissue is cut up to here from now on.
            self.puncture_times_s[self.next_layer] = t_s
            self.deepest_m = max(self.deepest_m, contact if layer.puncture_force_n == 0.0 else depth_m)
            self.next_layer += 1
        return 0.0

    def update(
        self,
        *,
        t_s: float,
        depth_m: float,
        v_mps: float,
        a_mps2: float,
        inserted_m: Sequence[float],
    ) -> AxialForces:
        """Advance the phase memory to tip depth ``depth_m`` and return the forces.

        Parameters
        ----------
        inserted_m : sequence of float, shape (n_layers,)
            Length of needle inside each layer's cut track (m), from the geometry.
        """
        layers = self.tissue.layers
        deepest_before = self.deepest_m
        stiffness = self._advance_membranes(t_s, depth_m)
        layer_at = self.tissue.layer_index_at(depth_m)
        cutting = 0.0
        if stiffness == 0.0 and layer_at >= 0 and self.punctured(layer_at):
            if v_mps > 0.0 and depth_m >= deepest_before:
                cutting = layers[layer_at].cutting_force_n
            self.deepest_m = max(self.deepest_m, depth_m)
        if stiffness > 0.0:
            phase, index = Phase.PRE_PUNCTURE, self.next_layer
        elif depth_m > 0.0 and self.next_layer > 0:
            phase, index = Phase.PUNCTURED, layer_at
        else:
            phase, index = Phase.OUTSIDE, -1
        friction = 0.0
        if any(l > 0.0 for l in inserted_m):
            total = combine_friction(self._friction, inserted_m)
            friction = karnopp_friction_n(
                v_mps=v_mps,
                a_mps2=a_mps2,
                f_applied_n=stiffness + cutting,
                params=total,
                thesis_literal=self.thesis_literal,
            )
        return AxialForces(
            phase=phase,
            layer_index=index,
            depth_m=depth_m,
            deepest_m=self.deepest_m,
            stiffness_n=stiffness,
            cutting_n=cutting,
            friction_n=friction,
            puncture_times_s=tuple(self.puncture_times_s),
        )
