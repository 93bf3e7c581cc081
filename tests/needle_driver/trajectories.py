"""Trajectories for the driver tests, built from closed forms (no planner involved).

A minimum-jerk blend s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 takes the stage from
``x0`` to ``x0 + depth`` and the swim motor from ``phi0`` to ``phi0 + dphi`` in
``duration_s``; the joints of the prototype follow as theta = ratios * atan(sin phi)
(crank radius = moment arm) scaled by the profile's calibration gain G, with exact
velocities by the chain rule.
"""

from __future__ import annotations

import math

import numpy as np

from needle_core.profiles import load_profile

NAMES = ("insertion", "theta2", "theta3")
_MECH = load_profile("prototype").mechanism
RATIOS = np.asarray(_MECH.joint_ratios, dtype=np.float64)
GAIN = _MECH.calibration_gain
K = _MECH.crank_radius_m / _MECH.moment_arm_m


def min_jerk(tau):
    tau = np.asarray(tau, dtype=np.float64)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5, (30 * tau**2 - 60 * tau**3 + 30 * tau**4)


def insertion(*, depth_m=0.005, duration_s=2.0, dphi_rad=0.0, x0_m=0.0, phi0_rad=0.0, n=21, t0_s=0.0):
    """(names, t_s (K,), positions (K,3), velocities (K,3)) of a rest-to-rest move."""
    t = np.linspace(0.0, duration_s, n)
    s, ds = min_jerk(t / duration_s)
    x = x0_m + depth_m * s
    v = depth_m * ds / duration_s
    phi = phi0_rad + dphi_rad * s
    phid = dphi_rad * ds / duration_s
    u = GAIN * np.arctan(K * np.sin(phi))
    du = GAIN * K * np.cos(phi) / (1.0 + (K * np.sin(phi)) ** 2) * phid
    pos = np.column_stack((x, u[:, None] * RATIOS[None, :]))
    vel = np.column_stack((v, du[:, None] * RATIOS[None, :]))
    return NAMES, t + t0_s, pos, vel


def swim_angle(steps: int) -> float:
    """Motor angle of ``steps`` full steps (rad)."""
    return steps * math.radians(1.8)


def theta2(phi_rad: float) -> float:
    """First joint's angle at motor angle ``phi_rad`` (rad)."""
    return GAIN * math.atan(K * math.sin(phi_rad))
