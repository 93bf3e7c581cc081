"""What every IK solver shares: the result type, target validation and limit messages."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .kinematics import TipPose

__all__ = ["IkResult", "TOL_M", "check_target", "limit_text"]

TOL_M = 1e-9
"""Default tip tolerance of every solver (m)."""


class IkResult(NamedTuple):
    """One inverse-kinematics solution.

    Attributes
    ----------
    q : ndarray, shape (n + 1,)
        Insertion (m), then theta2, theta3, ... (rad).
    tip : TipPose
        Forward kinematics of ``q``.
    residual_m : float
        Distance from the tip to the target (m).
    iterations : int
        Solver iterations (SLSQP plus polish, or root refinements).
    motor_angle_rad : float or None
        Swim-wave motor angle, coupled mechanism only.
    """

    q: NDArray[np.float64]
    tip: TipPose
    residual_m: float
    iterations: int
    motor_angle_rad: float | None = None


def check_target(target_xy_m: ArrayLike) -> NDArray[np.float64]:
    """The target as a finite (x, y) array (m) or InputError."""
    t = np.asarray(target_xy_m, dtype=np.float64).reshape(-1)
    if t.shape != (2,) or not np.all(np.isfinite(t)):
        raise InputError("target_xy_m", list(t), "expected two finite values (x, y) in m")
    return t


def limit_text(name: str, value: float, lo: float, hi: float, unit: str) -> str | None:
    """"theta3: 0.82 rad exceeds limit 0.6 rad by 0.22 rad", or None within the limits."""
    if value > hi:
        return f"{name}: {value:.6g} {unit} exceeds limit {hi:.6g} {unit} by {value - hi:.3g} {unit}"
    if value < lo:
        return f"{name}: {value:.6g} {unit} is below limit {lo:.6g} {unit} by {lo - value:.3g} {unit}"
    return None
