"""The planning API: validate a request, plan a strategy, enforce every limit.

``Planner.plan(request)`` never raises for bad input: it returns a
:class:`PlanResult` whose message names the field, the value and the limit
(``target.x: got nan, must be a finite number (m)``), or the joint and the limit
a trajectory would break and by how much.

Limits enforced on every trajectory (the published joint knots, rebuilt as
cubic Hermite segments, and the actuator trajectory behind them):

* each joint's position, velocity and acceleration (``profile.limits``),
  found analytically on every cubic segment by ``trajectory.check_limits``;
* for the coupled prototype, the swim-wave motor's travel (the crank's dead
  centres) and its step-rate and acceleration limits, and the mechanism
  itself: joints are sampled from theta = f(phi), so they satisfy it.

Durations. ``duration_s = 0`` asks for the default: the straight start-to-target
tip distance over ``insertion_speed_mps`` (at least ``min_duration_s``),
lengthened until every limit holds. A duration given by the caller is never
changed: if it is too short the result says which limit breaks, by how much,
and the shortest feasible duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, LimitError, MechanismError, NeedleError, UnreachableError
from ..kinematics import tip_position
from ..profiles import RigProfile, load_profile
from ..trajectory import HermiteTrajectory, LimitViolation, RestToRestCubic, Trajectory, check_limits
from .actuation import Actuation, CoupledActuation, actuation_for
from .strategies import STRATEGIES, PlannedTrajectory, build

__all__ = ["PlannerConfig", "PlanRequest", "PlanResult", "Planner", "violation_text"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (validated by the node's parameter callback or by ``__post_init__``).

    Attributes
    ----------
    profile : str
        Profile name or YAML path.
    insertion_speed_mps : float
        Tip speed that sets default durations (m/s); the thesis's 3 mm/s.
    default_strategy : str
        Used when a request's strategy is "".
    min_duration_s, max_duration_s : float
        Floor of default durations; largest duration accepted (s).
    n_via : int
        Via-points of the path strategies.
    """

    profile: str = "prototype"
    insertion_speed_mps: float = 0.003
    default_strategy: str = "cubic"
    min_duration_s: float = 0.2
    max_duration_s: float = 600.0
    n_via: int = 16

    def __post_init__(self) -> None:
        if not (math.isfinite(self.insertion_speed_mps) and self.insertion_speed_mps > 0.0):
            raise InputError("insertion_speed_mps", self.insertion_speed_mps, "must be a finite speed > 0 m/s")
        if self.default_strategy not in STRATEGIES:
            raise InputError("default_strategy", self.default_strategy, f"expected one of {', '.join(STRATEGIES)}")
        if not 0.0 < self.min_duration_s < self.max_duration_s:
            raise InputError("min_duration_s", self.min_duration_s, f"must be > 0 and < max_duration_s {self.max_duration_s}")
        if self.n_via < 2:
            raise InputError("n_via", self.n_via, "must be >= 2")


@dataclass(frozen=True)
class PlanRequest:
    """One request: a tip target, a duration (0 = default), a strategy ("" = default).

    ``start_q`` (joint positions, at rest) defaults to the home configuration:
    every joint at zero, the insertion at its stroke's start.
    """

    target_x_m: float
    target_y_m: float
    target_z_m: float = 0.0
    duration_s: float = 0.0
    strategy: str = ""
    start_q: tuple[float, ...] | None = None


class PlanResult(NamedTuple):
    """``planned`` is None exactly when ``success`` is False; ``message`` says why."""

    success: bool
    message: str
    planned: PlannedTrajectory | None


def violation_text(violations: Sequence[LimitViolation], *, prefix: str = "") -> str:
    """All violations, worst relative excess first, in one message."""
    worst = sorted(violations, key=lambda v: -v.excess / max(abs(v.limit), 1e-300))
    return prefix + "; ".join(v.message for v in worst)


def _cubic_violations(traj: RestToRestCubic, actuation: CoupledActuation) -> list[LimitViolation]:
    """Closed-form limits of Eq 3.7: monotonic, peak speed 1.5 d/T at T/2, peak acceleration 6 d/T^2 at the ends."""
    lim = actuation.limits
    d = traj.qf - traj.q0
    out: list[LimitViolation] = []
    for i, name in enumerate(actuation.names):
        for kind, t, value, limit in (
            ("position", traj.tf_s, float(traj.qf[i]), lim.position_max[i] if traj.qf[i] > lim.position_max[i] else lim.position_min[i]),
            ("velocity", 0.5 * traj.tf_s, 1.5 * float(d[i]) / traj.tf_s, math.copysign(lim.velocity_max[i], d[i])),
            ("acceleration", 0.0, 6.0 * float(d[i]) / traj.tf_s**2, math.copysign(lim.acceleration_max[i], d[i])),
        ):
            if kind == "position":
                excess = max(value - lim.position_max[i], lim.position_min[i] - value, 0.0)
            else:
                excess = abs(value) - abs(limit)
            if excess > 1e-12:
                out.append(LimitViolation(name, kind, t, value, float(limit), excess))
    return out


def _finite(field: str, value: float, unit: str) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise InputError(field, value, f"must be a finite number ({unit})")
    return v


class Planner:
    """Plans insertions for one rig profile (the ROS-free core of the planner node)."""

    def __init__(self, *, config: PlannerConfig, profile: RigProfile | None = None) -> None:
        self.config = config
        self.profile = profile if profile is not None else load_profile(config.profile)
        self.actuation: Actuation = actuation_for(self.profile)
        self._n_hint: dict[str, int] = {}

    # ------------------------------------------------------------------ state

    def home_q(self) -> F64:
        """Every joint at zero, clipped into the limits (insertion at its stroke's start)."""
        lim = self.profile.limits
        return np.clip(np.zeros(self.profile.n_joints), lim.position_min, lim.position_max)

    def tip_xy(self, q: ArrayLike) -> F64:
        return tip_position(self.profile.geometry.lengths_m, np.asarray(q, dtype=np.float64))

    def start_actuators(self, start_q: ArrayLike | None) -> F64:
        """Actuator positions of a validated start configuration (home when None)."""
        q = self.home_q() if start_q is None else np.asarray(start_q, dtype=np.float64)
        if q.shape != (self.profile.n_joints,) or not np.all(np.isfinite(q)):
            raise InputError("start_q", q.tolist(), f"expected {self.profile.n_joints} finite joint positions")
        lim = self.profile.limits
        for j, name in enumerate(self.profile.joint_names):
            unit = "m" if j == 0 else "rad"
            lo, hi = lim.position_min[j], lim.position_max[j]
            if not lo - 1e-9 <= q[j] <= hi + 1e-9:
                raise InputError(f"start_q.{name}", float(q[j]), f"outside the limits {lo:g}..{hi:g} {unit}")
        return self.actuation.from_joints(np.clip(q, lim.position_min, lim.position_max))

    # ------------------------------------------------------------------ limits

    def violations(self, planned_joints: HermiteTrajectory, actuator: Trajectory, *,
                   t0_s: float = 0.0) -> list[LimitViolation]:
        """Joint-limit violations of the published knots, then actuator-limit ones (coupled only),
        then the swim motor's as the driver rebuilds it from the knots (``planned_joints``'s knot
        times are ``t0_s`` later on ``actuator``'s clock)."""
        out = check_limits(planned_joints, limits=self.profile.limits, names=self.profile.joint_names)
        if isinstance(self.actuation, CoupledActuation):
            act = _cubic_violations(actuator, self.actuation) if isinstance(actuator, RestToRestCubic) else (
                check_limits(actuator, limits=self.actuation.limits, names=self.actuation.names))
            out += [v for v in act if v.joint != "insertion"]
            if not any(v.joint == "swim_motor" for v in out):
                out += _knot_motor_violations(planned_joints, actuator, self.actuation, t0_s=t0_s)
        return out

    def default_duration(self, start_xy: F64, target_xy: F64) -> float:
        dist = float(np.hypot(*(np.asarray(target_xy) - np.asarray(start_xy))))
        return max(dist / self.config.insertion_speed_mps, self.config.min_duration_s)

    # ------------------------------------------------------------------ planning

    def validate(self, request: PlanRequest) -> tuple[F64, float, str]:
        """Target (2,), duration (s, 0 = default) and strategy, or InputError naming the field."""
        x = _finite("target.x", request.target_x_m, "m")
        y = _finite("target.y", request.target_y_m, "m")
        z = _finite("target.z", request.target_z_m, "m")
        if abs(z) > 1e-9:
            raise InputError("target.z", z, "the rig is planar: must be 0 m")
        d = float(request.duration_s)
        if not math.isfinite(d) or d < 0.0:
            raise InputError("duration", request.duration_s, "must be a finite time >= 0 s (0 = default)")
        if d > self.config.max_duration_s:
            raise InputError("duration", d, f"exceeds limit {self.config.max_duration_s:g} s by {d - self.config.max_duration_s:.3g} s")
        if 0.0 < d < 1e-3:
            raise InputError("duration", d, "must be 0 (default) or >= 0.001 s")
        strategy = request.strategy or self.config.default_strategy
        if strategy not in STRATEGIES:
            raise InputError("strategy", request.strategy, f"expected one of {', '.join(STRATEGIES)} (or '' for {self.config.default_strategy})")
        return np.array([x, y]), d, strategy

    def plan(self, request: PlanRequest) -> PlanResult:
        """Validate and plan; never raises a NeedleError (the message says why)."""
        try:
            target, duration, strategy = self.validate(request)
            a0 = self.start_actuators(request.start_q)
            planned = self.plan_from(a0=a0, target_xy_m=target, duration_s=duration, strategy=strategy)
        except NeedleError as exc:
            return PlanResult(False, str(exc), None)
        tip_err = float(np.hypot(*(planned.tip_xy_m[-1] - target)))
        msg = (f"strategy={strategy} duration={planned.duration_s:.6g} s knots={planned.joints.knot_t_s.size} "
               f"tip_error={tip_err:.3g} m")
        return PlanResult(True, msg, planned)

    def plan_from(self, *, a0: F64, target_xy_m: F64, duration_s: float, strategy: str) -> PlannedTrajectory:
        """Plan from rest at actuator positions ``a0``; raises UnreachableError / LimitError / InputError."""
        try:
            a_goal = self.actuation.ik(target_xy_m, seed=a0)
        except UnreachableError as exc:
            raise UnreachableError(f"target: {exc}") from None
        q0, _ = self.actuation.to_joints(a0[None, :], np.zeros((1, a0.size)))
        start_xy = self.tip_xy(q0[0])
        user = duration_s > 0.0
        tf = duration_s if user else self.default_duration(start_xy, target_xy_m)

        def make(t: float) -> PlannedTrajectory:
            return build(strategy=strategy, actuation=self.actuation, a0=a0, target_xy_m=target_xy_m,
                         tf_s=t, a_goal=a_goal, n_via=self.config.n_via, n_hint=self._n_hint.get(strategy))

        planned, viol, tf_ok = self._fit(make, tf, grow=not user)
        if not self.actuation.joints_are_linear:
            # Knot count that sufficed, as a first guess for the next plan (the check still decides).
            self._n_hint[strategy] = planned.n_intervals_hint
        if viol:
            if user and tf_ok is not None:
                raise LimitError(violation_text(viol, prefix=f"duration {tf:.6g} s is too short: ")
                                 + f"; the shortest feasible duration is about {tf_ok:.4g} s")
            raise LimitError(violation_text(viol, prefix=f"strategy {strategy}: "))
        return planned

    def _fit(self, make, tf: float, *, grow: bool) -> tuple[PlannedTrajectory, list[LimitViolation], float | None]:  # type: ignore[no-untyped-def]
        """Plan at ``tf``; if rates break, lengthen by the worst ratio (v ~ 1/T, a ~ 1/T^2)."""
        first: tuple[PlannedTrajectory, list[LimitViolation]] | None = None
        t = tf
        for _ in range(10):
            planned = make(t)
            viol = self.violations(planned.joints, planned.actuator)
            if first is None:
                first = (planned, viol)
                if not viol:
                    return planned, viol, t
            if not viol:
                return (planned, [], t) if grow else (first[0], first[1], t)
            if any(v.kind == "position" for v in viol):
                return (planned, viol, None) if grow else (first[0], first[1], None)
            ratio = max(
                abs(v.value / v.limit) if v.kind == "velocity" else math.sqrt(abs(v.value / v.limit))
                for v in viol
            )
            t = min(t * ratio * 1.02, self.config.max_duration_s)
        assert first is not None
        return first[0], first[1], None

    def mechanism_residual(self, planned: PlannedTrajectory) -> float:
        """Largest distance (rad) of any knot's joint angles from the mechanism (0 for independent joints)."""
        if not isinstance(self.actuation, CoupledActuation):
            return 0.0
        _, res = self.actuation.mechanism.motor_angle_array(planned.joints.knot_q[:, 1:])
        worst = float(np.max(res))
        if worst > self.profile.mechanism.tolerance_rad:
            raise MechanismError(f"planned knots are {worst:.3g} rad from the mechanism")
        return worst


KNOT_MOTOR_MARGIN = 0.99
"""The swim motor's rate and acceleration on the published knots are kept within this share of
its limits: the driver rebuilds them from the joint knots through the mechanism's inverse, which
agrees with the actuator samples to the mechanism's tolerance only."""


def _knot_motor_violations(joints: HermiteTrajectory, actuator: Trajectory, actuation: CoupledActuation, *,
                           t0_s: float) -> list[LimitViolation]:
    """The swim motor's peak rate and acceleration on the cubic Hermite through its angle and rate
    at the published knots, as the driver runs it (``needle_core.actuation.to_actuator_tracks``).

    Between the knots the driver's motor path is not the actuator trajectory: the knots are spaced
    for the joints' position tolerance, and the links move about 1/72 as far as the motor, so a
    fast motor move on sparse knots can ask the motor for more acceleration than the trajectory
    itself does (a correction that turned the motor through the mechanism's play was refused
    by the driver at 2730 steps/s^2 against 2000 in a make soak).
    """
    t = np.asarray(joints.knot_t_s, dtype=np.float64)
    if t.size < 2:
        return []
    s = actuator.sample(t0_s + t)
    phi = np.asarray(s.q, dtype=np.float64).reshape(t.size, -1)[:, 1]
    rate = np.asarray(s.qd, dtype=np.float64).reshape(t.size, -1)[:, 1]
    speed, accel = _hermite_rate_peaks(t, phi, rate)
    lim = actuation.limits
    out = []
    for kind, value, limit in (("velocity", speed, float(lim.velocity_max[1])),
                               ("acceleration", accel, float(lim.acceleration_max[1]))):
        allowed = KNOT_MOTOR_MARGIN * limit
        if value > allowed:
            out.append(LimitViolation("swim_motor", kind, t0_s, value, allowed, value - allowed))
    return out


def _hermite_rate_peaks(t: F64, p: F64, v: F64) -> tuple[float, float]:
    """Peak |rate| and |acceleration| of the cubic Hermite through ``p``, ``v`` at ``t`` (K,).

    On each segment the acceleration is linear, so its peak is at an end; the rate is
    quadratic, with its extremum where the acceleration crosses zero.
    """
    h, dp, v0, v1 = np.diff(t), np.diff(p), v[:-1], v[1:]
    a0 = (6.0 * dp - h * (4.0 * v0 + 2.0 * v1)) / (h * h)
    a1 = (-6.0 * dp + h * (2.0 * v0 + 4.0 * v1)) / (h * h)
    accel = float(max(np.abs(a0).max(), np.abs(a1).max()))
    speed = float(np.abs(v).max())
    cross = a0 * a1 < 0.0
    if bool(cross.any()):
        tau = a0[cross] * h[cross] / (a0[cross] - a1[cross])
        peak = v0[cross] + a0[cross] * tau + (a1[cross] - a0[cross]) * tau * tau / (2.0 * h[cross])
        speed = max(speed, float(np.abs(peak).max()))
    return speed, accel
