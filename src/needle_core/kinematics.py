"""Planar forward kinematics and the analytic Jacobian of the active needle.

The carrier slides along the world x axis by the insertion ``x``; revolute link
``i`` (i = 1..n) of length ``L_i`` is rotated by the cumulative angle
``phi_i = theta_2 + ... + theta_{i+1}``. This is Eq 3.10 with a length per link
(Eq 3.3-3.4 write l/n, equal only for equal links):

    x_p = x + L_0 + sum_i L_i cos(phi_i),    y_p = sum_i L_i sin(phi_i).

The world origin is the carrier's rear end at zero insertion, so the needle
base is at (x, 0) and the first revolute joint at (x + L_0, 0).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

__all__ = ["TipPose", "FkResult", "forward_kinematics", "tip_position", "jacobian", "check_q"]


class TipPose(NamedTuple):
    """Tip position (m) and heading (rad, from the world x axis)."""

    x_m: float
    y_m: float
    heading_rad: float


class FkResult(NamedTuple):
    """Forward kinematics of every body.

    Attributes
    ----------
    tip : TipPose
    joints_m : ndarray, shape (n + 2, 2)
        The needle base (carrier rear), every revolute joint, then the tip.
    centres_m : ndarray, shape (n + 1, 2)
        Centre of the carrier and of every revolute link.
    """

    tip: TipPose
    joints_m: NDArray[np.float64]
    centres_m: NDArray[np.float64]


def check_q(q: ArrayLike, n_joints: int, *, field: str = "q") -> NDArray[np.float64]:
    """Return ``q`` as a finite float array of length ``n_joints`` or raise InputError."""
    try:
        arr = np.asarray(q, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(field, q, f"expected {n_joints} numbers (insertion, theta2, ...)") from None
    # Plain floats in the message: numpy 2 would print np.float64(...) for each value.
    shown = [float(v) for v in arr]
    if arr.shape[0] != n_joints:
        raise InputError(field, shown, f"expected {n_joints} values (insertion, theta2, ...)")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, shown, "every value must be finite")
    return arr


def forward_kinematics(lengths_m: ArrayLike, q: ArrayLike) -> FkResult:
    """Positions of the base, every joint, every link centre and the tip.

    Parameters
    ----------
    lengths_m : array_like, shape (n + 1,)
        Carrier length, then each revolute link's length (m).
    q : array_like, shape (n + 1,)
        Insertion (m), then theta2, theta3, ... (rad).
    """
    lengths = np.asarray(lengths_m, dtype=np.float64)
    qa = check_q(q, lengths.shape[0])
    phi = np.cumsum(qa[1:])
    seg = np.column_stack((lengths[1:] * np.cos(phi), lengths[1:] * np.sin(phi)))
    base = np.array([qa[0], 0.0])
    first = base + np.array([lengths[0], 0.0])
    pts = np.vstack((base, first, first + np.cumsum(seg, axis=0)))
    centres = 0.5 * (pts[:-1] + pts[1:])
    heading = float(phi[-1]) if phi.size else 0.0
    tip = TipPose(float(pts[-1, 0]), float(pts[-1, 1]), heading)
    return FkResult(tip=tip, joints_m=pts, centres_m=centres)


def tip_position(lengths_m: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tip (x, y) for one configuration or a batch ``q`` of shape (..., n + 1), unchecked."""
    if q.ndim == 1:  # one configuration: the same sums in float arithmetic
        x, y, phi_j = float(q[0]) + float(lengths_m[0]), 0.0, 0.0
        for length, theta in zip(lengths_m[1:].tolist(), q[1:].tolist()):
            phi_j += theta
            x += length * math.cos(phi_j)
            y += length * math.sin(phi_j)
        return np.array([x, y])
    phi = np.cumsum(q[..., 1:], axis=-1)
    x = q[..., 0] + lengths_m[0] + np.sum(lengths_m[1:] * np.cos(phi), axis=-1)
    y = np.sum(lengths_m[1:] * np.sin(phi), axis=-1)
    return np.stack((x, y), axis=-1)


def jacobian(lengths_m: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Analytic 2 x (n + 1) Jacobian d(x_p, y_p)/dq (Eq 3.13, corrected).

    Column 0 is the insertion, [1, 0]. Column j >= 1 (joint theta_{j+1}) sums over
    the links at and beyond that joint:

        dx_p/dtheta = -sum_{i>=j} L_i sin(phi_i),  dy_p/dtheta = sum_{i>=j} L_i cos(phi_i).

    The printed second row of Eq 3.13 has five entries for four joints; its first
    entry must be 0 (y does not depend on x).
    """
    lengths = np.asarray(lengths_m, dtype=np.float64)
    qa = check_q(q, lengths.shape[0])
    phi = np.cumsum(qa[1:])
    sx = lengths[1:] * np.sin(phi)
    cy = lengths[1:] * np.cos(phi)
    tail_s = np.cumsum(sx[::-1])[::-1]
    tail_c = np.cumsum(cy[::-1])[::-1]
    j = np.zeros((2, lengths.shape[0]))
    j[0, 0] = 1.0
    j[0, 1:] = -tail_s
    j[1, 1:] = tail_c
    return j
