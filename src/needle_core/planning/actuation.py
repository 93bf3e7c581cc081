"""Actuator space: what the planner moves, and how it maps to the joints.

The planner plans in *actuator space* and maps to joint space for publishing,
so that every trajectory is one the rig can produce:

``IndependentActuation`` (``thesis4``)
    One actuator per joint; actuator space is joint space.
``CoupledActuation`` (``prototype``)
    Two actuators: the forward stage (insertion, m) and the swim-wave motor
    (angle phi, rad). The revolute joints follow the bar mechanism,
    theta = f(phi), so a joint trajectory sampled from an actuator trajectory
    satisfies the mechanism at every instant by construction.

Both answer the same few questions: the actuator names and limits, the
map to joints (with velocities), the map back from a joint state, and IK to a
tip target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import MechanismError, UnreachableError
from ..ik import solve_ik, solve_ik_coupled
from ..kinematics import check_q, tip_position
from ..mechanism import BarMechanism
from ..profiles import Limits, RigProfile

__all__ = ["Actuation", "IndependentActuation", "CoupledActuation", "actuation_for"]

F64 = NDArray[np.float64]


class Actuation(Protocol):
    """The actuator space of one rig."""

    @property
    def profile(self) -> RigProfile:
        """The rig."""
        ...

    @property
    def names(self) -> tuple[str, ...]:
        """Actuator names, in actuator-vector order."""
        ...

    @property
    def limits(self) -> Limits:
        """Actuator position, velocity and acceleration limits."""
        ...

    @property
    def joints_are_linear(self) -> bool:
        """True when joint trajectories are exactly the actuator trajectories."""
        ...

    def to_joints(self, a: F64, ad: F64) -> tuple[F64, F64]:
        """Joint positions and velocities, shape (T, n_joints), from actuator samples (T, m)."""
        ...

    def from_joints(self, q: ArrayLike) -> F64:
        """Actuator positions, shape (m,), of a joint configuration (n_joints,)."""
        ...

    def ik(self, target_xy_m: ArrayLike, *, seed: F64 | None = None) -> F64:
        """Actuator positions (m,) putting the tip on ``target_xy_m``; raises UnreachableError."""
        ...

    def height_bounds_m(self) -> tuple[float, float] | None:
        """Tip heights (m) outside which no target is reachable, or None where none are known cheaply.

        A search for the edge of the workspace (``closed_loop.nearest_reachable``) refuses
        such points without an IK solve: a solve that fails costs the full solver.
        """
        ...


@dataclass(frozen=True)
class IndependentActuation:
    """Every joint has its own actuator: the identity map."""

    profile: RigProfile

    @property
    def names(self) -> tuple[str, ...]:
        return self.profile.joint_names

    @property
    def limits(self) -> Limits:
        return self.profile.limits

    @property
    def joints_are_linear(self) -> bool:
        return True

    def to_joints(self, a: F64, ad: F64) -> tuple[F64, F64]:
        return np.array(a, dtype=np.float64), np.array(ad, dtype=np.float64)

    def from_joints(self, q: ArrayLike) -> F64:
        return check_q(q, self.profile.n_joints)

    def ik(self, target_xy_m: ArrayLike, *, seed: F64 | None = None) -> F64:
        return solve_ik(profile=self.profile, target_xy_m=target_xy_m, q_seed=seed).q

    def height_bounds_m(self) -> tuple[float, float] | None:
        return None


@dataclass(frozen=True)
class CoupledActuation:
    """Forward stage plus one swim-wave motor driving every revolute joint.

    Actuator vector ``a = (insertion_m, motor_angle_rad)``.
    """

    profile: RigProfile
    mechanism: BarMechanism

    @property
    def names(self) -> tuple[str, ...]:
        return ("insertion", "swim_motor")

    @property
    def limits(self) -> Limits:
        """Stage limits from the insertion joint; motor travel from the crank, rates from the motor."""
        lim = self.profile.limits
        lo, hi = self.mechanism.motor_angle_limits_rad
        swim = self.profile.swim
        rate = swim.max_step_rate_hz * swim.units_per_step
        accel = swim.max_accel_steps_per_s2 * swim.units_per_step
        return Limits(
            position_min=(lim.position_min[0], lo),
            position_max=(lim.position_max[0], hi),
            velocity_max=(lim.velocity_max[0], rate),
            acceleration_max=(lim.acceleration_max[0], accel),
        )

    @property
    def joints_are_linear(self) -> bool:
        return False

    def to_joints(self, a: F64, ad: F64) -> tuple[F64, F64]:
        a2 = np.atleast_2d(np.asarray(a, dtype=np.float64))
        ad2 = np.atleast_2d(np.asarray(ad, dtype=np.float64))
        if a2.shape[0] == 1 and ad2.shape[0] == 1:  # one state: the mechanism's float path
            phi, rate = float(a2[0, 1]), float(ad2[0, 1])
            return (np.concatenate((a2[0, :1], self.mechanism.joint_angles(phi)))[None, :],
                    np.concatenate((ad2[0, :1], self.mechanism.joint_angles_derivative(phi) * rate))[None, :])
        theta = self.mechanism.joint_angles_array(a2[:, 1])
        dtheta = self.mechanism.joint_angles_derivative_array(a2[:, 1]) * ad2[:, 1:2]
        return np.column_stack((a2[:, 0], theta)), np.column_stack((ad2[:, 0], dtheta))

    def from_joints(self, q: ArrayLike) -> F64:
        qa = check_q(q, self.profile.n_joints)
        phi, residual = self.mechanism.motor_angle(qa[1:])
        tol = self.profile.mechanism.tolerance_rad
        if residual > tol:
            raise MechanismError(
                f"joint_states: angles {qa[1:].tolist()} rad are {residual:.3g} rad from any the mechanism "
                f"produces (tolerance {tol:.3g} rad)"
            )
        return np.array([qa[0], phi])

    def ik(self, target_xy_m: ArrayLike, *, seed: F64 | None = None) -> F64:
        """Newton on the motor angle from ``seed``, checked; ``solve_ik_coupled`` otherwise.

        ``solve_ik_coupled`` brackets every root on a grid of the mechanism
        (about 0.25 ms with the grid evaluated at once); the tip height depends
        on the motor angle alone and is monotonic inside the joint limits, so a
        warm Newton solve from the current motor angle finds the same root in
        a few microseconds. Any
        failure (no convergence, a limit, a second root nearer zero) falls back
        to the full solver, which also gives the reason when there is none.
        """
        goal = np.asarray(target_xy_m, dtype=np.float64).reshape(-1)
        fast = self._newton(goal, 0.0 if seed is None else float(seed[1]))
        if fast is not None:
            return fast
        # BarMechanism exposes n_revolute as a property; ik.CoupledMechanism declares a plain attribute.
        res = solve_ik_coupled(profile=self.profile, target_xy_m=goal, mechanism=self.mechanism)  # type: ignore[arg-type]
        if res.motor_angle_rad is None:
            raise UnreachableError(f"target {goal.tolist()} m: the coupled IK returned no motor angle")
        return np.array([res.q[0], res.motor_angle_rad])

    def _newton(self, goal: F64, phi0: float) -> F64 | None:
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            return None
        lengths = self.profile.geometry.lengths_m
        m_lo, m_hi = self.mechanism.motor_angle_limits_rad
        phi = min(max(phi0, m_lo + 1e-6), m_hi - 1e-6)
        links = lengths[1:].tolist()
        y_goal = float(goal[1])
        for _ in range(30):
            # The tip height and its slope in phi, link by link in float arithmetic (a few links).
            theta = self.mechanism.joint_angles(phi)
            y = dy = cum = dcum = 0.0
            for length, th, dth in zip(links, theta.tolist(), self.mechanism.joint_angles_derivative(phi).tolist()):
                cum += th
                dcum += dth
                y += length * math.sin(cum)
                dy += length * math.cos(cum) * dcum
            err = y - y_goal
            if abs(err) < 1e-13:
                break
            if dy == 0.0 or not math.isfinite(dy):
                return None
            phi -= err / dy
            if not m_lo < phi < m_hi:
                return None
        else:
            return None
        # theta is the mechanism at the converged phi (the loop breaks before moving phi).
        q = np.concatenate(([0.0], theta))
        q[0] = float(goal[0]) - float(tip_position(lengths, q)[0])
        lo = np.asarray(self.profile.limits.position_min)
        hi = np.asarray(self.profile.limits.position_max)
        if np.any(q < lo) or np.any(q > hi):
            return None
        # Unique root inside the limits only if y is monotonic there; else let the full solver choose.
        if not self._monotonic:
            return None
        return np.array([q[0], phi])

    def height_bounds_m(self) -> tuple[float, float] | None:
        return self._height_bounds

    @cached_property
    def _travel(self) -> tuple[F64, F64]:
        """The revolute angles (2001, n) and the tip height (2001,) over the motor's whole travel."""
        m_lo, m_hi = self.mechanism.motor_angle_limits_rad
        th = np.asarray(self.mechanism.joint_angles_array(np.linspace(m_lo, m_hi, 2001)), dtype=np.float64)
        y: F64 = np.sin(np.cumsum(th, axis=1)) @ self.profile.geometry.lengths_m[1:]
        return th, y

    @cached_property
    def _height_bounds(self) -> tuple[float, float]:
        """The tip heights sampled over the motor's whole travel (its ends included), widened by
        what a smooth height can rise between two samples: at an extremum between them at most
        y'' h^2 / 8, about a second difference / 8; four times that, plus 1 pm, is kept."""
        _, y = self._travel
        margin = float(np.max(np.abs(np.diff(y, n=2)))) / 2.0 + 1e-12
        return float(y.min()) - margin, float(y.max()) + margin

    @cached_property
    def _monotonic(self) -> bool:
        lo = np.asarray(self.profile.limits.position_min)[1:]
        hi = np.asarray(self.profile.limits.position_max)[1:]
        th, y = self._travel
        inside = np.all((th >= lo) & (th <= hi), axis=1)
        d = np.diff(y[inside])
        return bool(np.all(d > 0.0) or np.all(d < 0.0))


def actuation_for(profile: RigProfile) -> IndependentActuation | CoupledActuation:
    """The actuation of a profile: coupled for a ``bar_linkage`` mechanism."""
    if profile.coupled:
        return CoupledActuation(profile, BarMechanism.from_profile(profile))
    return IndependentActuation(profile)
