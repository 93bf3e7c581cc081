"""The ROS-free core of the stepper driver: joint trajectory in, step pulses out.

Pipeline (:func:`plan_pulses`): validate the trajectory, map it to one
Hermite track per motor in (micro)step units, slow it down uniformly if the
policy allows and a motor's step rate or acceleration (or a joint limit)
demands it, solve the exact step times, check them against the driver's
timing rules, and hand back per-motor schedules that
:mod:`needle_core.chunking` cuts into ``StepPulseTrain`` messages.

Motors
------
``stage``
    Insertion ``x`` (m) over ``profile.stage.units_per_step`` (m per step);
    step 0 is insertion 0.
``swim``
    Coupled profiles only: the motor angle ``phi = mechanism.motor_angle(theta)``
    at every knot, its rate by the chain rule, over
    ``profile.swim.units_per_step`` (rad per step, full_step_rad / microsteps);
    step 0 is the straight needle. The motor track is the Hermite through the
    mapped knots, so between knots it follows the mechanism's inverse of the
    joint path only to second order in the knot spacing. Backlash is not
    compensated (the thesis's rig did not either); the simulator models it.

Independent-joint profiles (``thesis4``) have no revolute actuator on this
rig: only the ``stage`` track exists, and revolute motion is rejected unless
``unactuated='ignore'`` (then the joints are left where they are).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Mapping, NamedTuple, TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .actuation_validate import (
    JointTrajectoryData,
    TrajectoryBounds,
    as_arrays,
    segment_peaks,
    validate_trajectory,
)
from .chunking import PulseChunk, chunk_schedule
from .errors import LimitError, MechanismError, TrajectoryError
from .mechanism import BarMechanism
from .profiles import MotorProfile, RigProfile
from .steps import ActuatorTrack, StepSchedule, solve_step_times
from .timing import check_schedule, raise_on_violation

__all__ = [
    "JointTrajectoryData",
    "TrajectoryBounds",
    "POLICIES",
    "PulseChunk",
    "PulsePlan",
    "validate_trajectory",
    "to_actuator_tracks",
    "track_peaks",
    "time_scale_factor",
    "joint_time_scale_factor",
    "scale_time",
    "chunk_schedule",
    "plan_pulses",
    "motor_profile",
]

POLICIES = ("reject", "time_scale")


class PulsePlan(NamedTuple):
    """Everything the driver emits for one trajectory.

    Attributes
    ----------
    trajectory : JointTrajectoryData
        The trajectory actually run (profile joint order, time-scaled).
    time_scale : float
        Factor applied to every time (1.0 if none).
    tracks : dict of str to ActuatorTrack
    schedules : dict of str to StepSchedule
    pulse_width_s : dict of str to float
    duration_s : float
    """

    trajectory: JointTrajectoryData
    time_scale: float
    tracks: dict[str, ActuatorTrack]
    schedules: dict[str, StepSchedule]
    pulse_width_s: dict[str, float]
    duration_s: float


class _ValidateArgs(TypedDict):
    """The keywords :func:`plan_pulses` hands unchanged to both of its validations."""

    profile: RigProfile
    current_q: ArrayLike | None
    start_tolerance: float | None
    mechanism: BarMechanism | None
    bounds: TrajectoryBounds
    unactuated: str


def motor_profile(profile: RigProfile, motor: str) -> MotorProfile:
    """``profile.stage`` or ``profile.swim`` by name."""
    if motor == "stage":
        return profile.stage
    if motor == "swim":
        return profile.swim
    raise TrajectoryError(f"motor: got {motor!r}, expected 'stage' or 'swim'")


def to_actuator_tracks(
    traj: JointTrajectoryData, *, profile: RigProfile, mechanism: BarMechanism | None
) -> dict[str, ActuatorTrack]:
    """Hermite tracks in (micro)steps for ``stage`` and, if coupled, ``swim``.

    Raises
    ------
    MechanismError
        A coupled profile without a mechanism, or a joint moving at a crank dead
        centre (where no finite motor rate produces it).
    """
    t, pos, vel, _ = as_arrays(traj, profile=profile)
    stage_unit = profile.stage.units_per_step
    tracks = {"stage": ActuatorTrack(t, pos[:, 0] / stage_unit, vel[:, 0] / stage_unit)}
    if profile.coupled:
        if mechanism is None:
            raise MechanismError(f"mechanism: profile {profile.name!r} is coupled; a BarMechanism is required")
        phi, _ = mechanism.motor_angle_array(pos[:, 1:])
        with np.errstate(invalid="ignore"):
            rate = mechanism.motor_angle_derivative(phi, vel[:, 1:])
        still = np.abs(vel[:, 1:]).max(axis=1) == 0.0
        rate = np.where(still, 0.0, rate)
        if not np.all(np.isfinite(rate)):
            k = int(np.flatnonzero(~np.isfinite(rate))[0])
            raise MechanismError(
                f"{', '.join(profile.joint_names[1:])}: point {k} moves the joints at the crank's dead centre "
                f"(motor angle {phi[k]:.6g} rad, limit +-{0.5 * math.pi:.6g} rad), where no finite motor rate produces it"
            )
        unit = profile.swim.units_per_step
        tracks["swim"] = ActuatorTrack(t, phi / unit, rate / unit)
    return tracks


def track_peaks(track: ActuatorTrack) -> tuple[float, float]:
    """Analytic peak speed (steps/s) and acceleration (steps/s^2) of a track."""
    _, _, speed, accel = segment_peaks(track.t_s, track.pos_steps[:, None], track.vel_steps_per_s[:, None])
    return float(speed[0]), float(accel[0])


def time_scale_factor(tracks: Mapping[str, ActuatorTrack], *, profile: RigProfile) -> float:
    """Least uniform slow-down bringing every motor within its step rate and acceleration.

    Scaling time by ``f`` divides speeds by ``f`` and accelerations by ``f^2``,
    so ``f = max(1, v / v_max, sqrt(a / a_max))`` over the motors.
    """
    f = 1.0
    for name, (v, a) in _peaks(tracks).items():
        m = motor_profile(profile, name)
        f = max(f, v / m.max_step_rate_hz, math.sqrt(a / m.max_accel_steps_per_s2))
    return f


def _peaks(tracks: Mapping[str, ActuatorTrack]) -> dict[str, tuple[float, float]]:
    """:func:`track_peaks` of every track; one pass over the segments when the tracks share their knots."""
    items = list(tracks.items())
    if len(items) < 2 or any(not np.array_equal(tr.t_s, items[0][1].t_s) for _, tr in items[1:]):
        return {name: track_peaks(tr) for name, tr in items}
    t0 = items[0][1].t_s
    pos = np.column_stack([tr.pos_steps for _, tr in items])
    vel = np.column_stack([tr.vel_steps_per_s for _, tr in items])
    _, _, speed, accel = segment_peaks(t0, pos, vel)
    return {name: (float(speed[k]), float(accel[k])) for k, (name, _) in enumerate(items)}


def joint_time_scale_factor(traj: JointTrajectoryData, *, profile: RigProfile) -> float:
    """The same factor for the joints' own velocity and acceleration limits."""
    t, pos, vel, acc = as_arrays(traj, profile=profile)
    _, _, vmax, amax = profile.limits.as_arrays()
    _, _, speed, accel = segment_peaks(t, pos, vel)
    f = max(1.0, float(np.max(speed / vmax)), math.sqrt(float(np.max(accel / amax))))
    if acc is not None:
        f = max(f, math.sqrt(float(np.max(np.abs(acc).max(axis=0) / amax))))
    return f


def scale_time(traj: JointTrajectoryData, factor: float) -> JointTrajectoryData:
    """The same path ``factor`` times slower: t * f, v / f, a / f^2 (f >= 1 slows down)."""
    if not (math.isfinite(factor) and factor > 0.0):
        raise TrajectoryError(f"time scale factor: got {factor!r}, expected a finite number > 0")
    vel = None if traj.velocities is None else np.asarray(traj.velocities, dtype=np.float64) / factor
    acc = None if traj.accelerations is None else np.asarray(traj.accelerations, dtype=np.float64) / factor**2
    return replace(
        traj,
        t_s=np.asarray(traj.t_s, dtype=np.float64) * factor,
        positions=np.asarray(traj.positions, dtype=np.float64),
        velocities=vel,
        accelerations=acc,
    )


def plan_pulses(
    traj: JointTrajectoryData,
    *,
    profile: RigProfile,
    mechanism: BarMechanism | None,
    policy: str = "reject",
    current_q: ArrayLike | None = None,
    start_tolerance: float | None = None,
    bounds: TrajectoryBounds = TrajectoryBounds(),
    unactuated: str = "reject",
    pulse_width_s: Mapping[str, float] | None = None,
    start_positions_steps: Mapping[str, int] | None = None,
    check_timing: bool = True,
) -> PulsePlan:
    """Validate, map, time-scale per ``policy``, solve and timing-check a trajectory.

    Parameters
    ----------
    policy : {'reject', 'time_scale'}
        Over a rate limit: raise LimitError, or slow the whole trajectory down
        uniformly by :func:`time_scale_factor` (reported in the plan).
    pulse_width_s : mapping, optional
        Pulse width per motor; default each driver's ``min_pulse_width_s``.
    start_positions_steps : mapping, optional
        The motors' step counters now (e.g. ``{'stage': 1200, 'swim': -3}``);
        each must be within half a step of its track's start. Default: the
        track's first position rounded to the nearest step.
    check_timing : bool
        Check each schedule against its driver's timing rules (TimingError below).
        A caller that checks a larger schedule containing these (the driver's
        splice: the steps kept before the cut, then these) passes False.

    Raises
    ------
    TrajectoryError, LimitError, MechanismError
        From validation (see :func:`validate_trajectory`).
    TimingError
        A schedule that would break a timing rule, naming the rule and time
        (e.g. a path that turns just past a half-step boundary emits a step and
        its reversal closer than ``dir_hold + dir_setup``).
    """
    if policy not in POLICIES:
        raise TrajectoryError(f"policy: got {policy!r}, expected one of {POLICIES}")
    mech = mechanism
    if profile.coupled and mech is None:
        mech = BarMechanism.from_profile(profile)
    common = _ValidateArgs(profile=profile, current_q=current_q, start_tolerance=start_tolerance, mechanism=mech, bounds=bounds, unactuated=unactuated)
    # Under 'reject' the joints' own limits are reported before the motors'; under
    # 'time_scale' rates are checked only once the slow-down is applied.
    validate_trajectory(traj, check_rates=policy == "reject", **common)
    t, pos, vel, acc = as_arrays(traj, profile=profile)
    run = JointTrajectoryData(profile.joint_names, t, pos, vel, acc)
    tracks = to_actuator_tracks(run, profile=profile, mechanism=mech)
    # Under 'reject' the validation has just checked the joints' own rates (check_rates): within them
    # their factor is 1.
    joint_factor = 1.0 if policy == "reject" else joint_time_scale_factor(run, profile=profile)
    factor = max(time_scale_factor(tracks, profile=profile), joint_factor)
    if factor > 1.0 and policy == "reject":
        _raise_rate(tracks, profile)
    elif factor > 1.0:
        factor *= 1.0 + 1e-9  # land strictly inside the limits
        run = scale_time(run, factor)
        tracks = to_actuator_tracks(run, profile=profile, mechanism=mech)
    else:
        factor = 1.0
    if factor > 1.0 or policy != "reject":
        # Under 'reject' with no slow-down the first validation already checked the rates of
        # these very points, and factor <= 1 says the motors are within theirs.
        validate_trajectory(run, check_rates=True, **common)
        _raise_rate(tracks, profile)
    schedules: dict[str, StepSchedule] = {}
    widths: dict[str, float] = {}
    for name, tr in tracks.items():
        m = motor_profile(profile, name)
        width = m.timing.min_pulse_width_s if pulse_width_s is None else float(pulse_width_s.get(name, m.timing.min_pulse_width_s))
        start = None if start_positions_steps is None else start_positions_steps.get(name)
        sched = solve_step_times(tr, start_position_steps=start)
        if check_timing:
            raise_on_violation(check_schedule(sched, m.timing, pulse_width_s=width), motor=name, rules=m.timing)
        schedules[name], widths[name] = sched, width
    duration = float(np.asarray(run.t_s, dtype=np.float64)[-1])
    return PulsePlan(run, factor, tracks, schedules, widths, duration)


def _raise_rate(tracks: Mapping[str, ActuatorTrack], profile: RigProfile) -> None:
    """LimitError for the first motor over its step rate or step acceleration."""
    for name, tr in tracks.items():
        m = motor_profile(profile, name)
        v, a = track_peaks(tr)
        if v > m.max_step_rate_hz * (1.0 + 1e-9):
            raise LimitError(f"{name} motor: step rate {v:.6g} steps/s exceeds the limit {m.max_step_rate_hz:.6g} steps/s by {v - m.max_step_rate_hz:.3g} (policy 'time_scale' would slow the trajectory by {v / m.max_step_rate_hz:.4g})")
        if a > m.max_accel_steps_per_s2 * (1.0 + 1e-9):
            raise LimitError(f"{name} motor: step acceleration {a:.6g} steps/s^2 exceeds the limit {m.max_accel_steps_per_s2:.6g} steps/s^2 by {a - m.max_accel_steps_per_s2:.3g}")
