"""The thesis's Ch 6 experiments, run in the simulation (ROS-free).

``swim_wave``
    Ch 6.2.1: 50 swim-wave motor steps one way, then back, 12 repetitions; the
    mean tip displacement vector of each direction, measured through the
    sensor model (noise), with the mechanism's calibrated gain and backlash.
``targets``
    Ch 6.2.2: the two pre-defined targets reached by the thesis's pre-planning
    (40 swim-wave steps and 5000 forward steps, motors together), 12
    insertions each with a retraction between them, through the tissue model
    (its lateral reaction deflects the tip) and the sensor model; the mean
    distance of the final tip from the target.

The targets are read as displacement vectors in the frame of Fig 6.9 from the
tip the forward motion alone would reach (2 mm at 143 deg, reached
counter-clockwise; 1.7 mm at 49 deg, clockwise: Ch 6.2.2), rotated into the
needle frame by the world-frame rotation the calibration fit finds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, TypedDict

import numpy as np
from numpy.typing import NDArray

from .kinematics import forward_kinematics
from .mechanism import BacklashState, BarMechanism, apply_backlash, fit_calibration
from .profiles import RigProfile, load_profile

__all__ = ["SwimWaveResult", "TargetResult", "swim_wave", "targets", "THESIS_SWIM", "THESIS_TARGETS"]

THESIS_SWIM = {"clockwise": (2.9e-3, 63.0), "counter-clockwise": (2.4e-3, 171.0)}


class ThesisTarget(TypedDict):
    """One of the thesis's Ch 6.2.2 targets (distance m, angle deg, error m)."""

    name: str
    distance_m: float
    angle_deg: float
    rotation: str
    mean_error_m: float


THESIS_TARGETS: tuple[ThesisTarget, ...] = (
    {"name": "target 1", "distance_m": 2.0e-3, "angle_deg": 143.0, "rotation": "counter-clockwise", "mean_error_m": 4.9e-3},
    {"name": "target 2", "distance_m": 1.7e-3, "angle_deg": 49.0, "rotation": "clockwise", "mean_error_m": 1.8e-3},
)


class SwimWaveResult(NamedTuple):
    rotation: str
    mean_vector_m: tuple[float, float]
    magnitude_m: float
    angle_deg: float
    angle_fig69_deg: float
    std_magnitude_m: float
    thesis_magnitude_m: float
    thesis_angle_deg: float


class TargetResult(NamedTuple):
    name: str
    target_xy_m: tuple[float, float]
    mean_error_m: float
    max_error_m: float
    thesis_mean_error_m: float
    errors_m: tuple[float, ...]


@dataclass(frozen=True)
class _Rig:
    profile: RigProfile
    mech: BarMechanism
    step_rad: float
    frame_rotation_rad: float


def _rig(profile_name: str) -> _Rig:
    prof = load_profile(profile_name)
    fit = fit_calibration(prof)
    return _Rig(prof, BarMechanism.from_profile(prof), fit.step_angle_rad, fit.best_frame_rotation_rad)


def _tip(rig: _Rig, x_m: float, output_rad: float) -> NDArray[np.float64]:
    q = np.zeros(rig.profile.n_joints)
    q[0] = x_m
    q[1:] = rig.mech.joint_angles(output_rad)
    t = forward_kinematics(rig.profile.geometry.lengths_m, q).tip
    return np.array([t.x_m, t.y_m])


def _angle_deg(v: NDArray[np.float64]) -> float:
    return math.degrees(math.atan2(float(v[1]), float(v[0])))


def swim_wave(
    *, profile: str = "prototype", steps: int = 50, repetitions: int = 12, noise_sigma_m: float = 5e-5, seed: int = 1
) -> list[SwimWaveResult]:
    """Ch 6.2.1 in simulation. The needle frame's +y is the clockwise side.

    Each run starts from the straight needle with the mechanism's slack taken
    up clockwise (the state the thesis's asymmetry implies: the clockwise run
    keeps its full travel, the counter-clockwise run first crosses the slack).
    """
    rig = _rig(profile)
    rng = np.random.default_rng(seed)
    travel = steps * rig.step_rad
    out: list[SwimWaveResult] = []
    vectors: dict[str, list[NDArray[np.float64]]] = {"clockwise": [], "counter-clockwise": []}

    def measure(output: float) -> NDArray[np.float64]:
        return _tip(rig, 0.0, output) + noise_sigma_m * rng.standard_normal(2)

    for _ in range(repetitions):
        for rotation, sign in (("clockwise", 1.0), ("counter-clockwise", -1.0)):
            state = BacklashState.engaged(motor_rad=0.0, backlash_rad=rig.mech.backlash_rad, direction=1)
            state = BacklashState(state.backlash_rad, 0.0, 0.5 * rig.mech.backlash_rad)
            before = measure(state.output_rad)
            path = state.motor_rad + sign * np.linspace(rig.step_rad, travel, steps)
            _, state = apply_backlash(path, state=state)
            vectors[rotation].append(measure(state.output_rad) - before)
    for rotation, vs in vectors.items():
        arr = np.array(vs)
        mean = arr.mean(axis=0)
        mags = np.linalg.norm(arr, axis=1)
        thesis_mag, thesis_ang = THESIS_SWIM[rotation]
        ang = _angle_deg(mean)
        out.append(
            SwimWaveResult(
                rotation=rotation,
                mean_vector_m=(float(mean[0]), float(mean[1])),
                magnitude_m=float(np.linalg.norm(mean)),
                angle_deg=ang,
                angle_fig69_deg=(ang + math.degrees(rig.frame_rotation_rad) + 180.0) % 360.0 - 180.0,
                std_magnitude_m=float(mags.std()),
                thesis_magnitude_m=thesis_mag,
                thesis_angle_deg=thesis_ang,
            )
        )
    return out


def targets(
    *,
    profile: str = "prototype",
    insertions: int = 12,
    swim_steps: int = 40,
    forward_steps: int = 5000,
    noise_sigma_m: float = 5e-5,
    seed: int = 2,
    tissue_profile: str = "liver",
    rate_hz: float = 200.0,
    duration_s: float = 10.0,
) -> list[TargetResult]:
    """Ch 6.2.2 in simulation: pre-planned insertions, motors together, 12 each."""
    from .tissue.profile import load_tissue_profile
    from .tissue.simulator import SimConfig, TissueSimulator

    rig = _rig(profile)
    rng = np.random.default_rng(seed)
    tissue = load_tissue_profile(tissue_profile)
    stroke_m = forward_steps * rig.profile.stage.units_per_step
    results: list[TargetResult] = []
    state = BacklashState.engaged(motor_rad=0.0, backlash_rad=rig.mech.backlash_rad, direction=1)
    motor = 0.0
    n = int(round(duration_s * rate_hz))
    t = np.arange(1, n + 1) / rate_hz
    s = 3.0 * (t / duration_s) ** 2 - 2.0 * (t / duration_s) ** 3  # both motors together, rest to rest
    for spec in THESIS_TARGETS:
        sign = -1.0 if spec["rotation"] == "counter-clockwise" else 1.0
        ang = math.radians(float(spec["angle_deg"])) - rig.frame_rotation_rad
        target = _tip(rig, stroke_m, 0.0) + float(spec["distance_m"]) * np.array([math.cos(ang), math.sin(ang)])
        errors: list[float] = []
        for _ in range(insertions):
            sim = TissueSimulator(rig=rig.profile, tissue=tissue, config=SimConfig(rate_hz=rate_hz))
            motor_path = motor + sign * swim_steps * rig.step_rad * s
            # whole motor steps, as the stepper moves
            motor_path = motor + np.round((motor_path - motor) / rig.step_rad) * rig.step_rad
            outputs, state = apply_backlash(motor_path, state=state)
            x_path = np.round(stroke_m * s / rig.profile.stage.units_per_step) * rig.profile.stage.units_per_step
            q_prev = None
            tip = None
            for k in range(n):
                q = np.zeros(rig.profile.n_joints)
                q[0] = x_path[k]
                q[1:] = rig.mech.joint_angles(float(outputs[k]))
                qd = np.zeros_like(q) if q_prev is None else (q - q_prev) * rate_hz
                tip = sim.step(float(t[k]), q, qd).tip
                q_prev = q
            assert tip is not None
            measured = np.array([tip.x_m, tip.y_m]) + noise_sigma_m * rng.standard_normal(2)
            errors.append(float(np.linalg.norm(measured - target)))
            # retract along the track and swing back to straight for the next trial
            back = motor_path[-1] - sign * swim_steps * rig.step_rad * s
            back = motor_path[-1] + np.round((back - motor_path[-1]) / rig.step_rad) * rig.step_rad
            _, state = apply_backlash(back, state=state)
            motor = float(back[-1])
        results.append(
            TargetResult(
                name=str(spec["name"]),
                target_xy_m=(float(target[0]), float(target[1])),
                mean_error_m=float(np.mean(errors)),
                max_error_m=float(np.max(errors)),
                thesis_mean_error_m=float(spec["mean_error_m"]),
                errors_m=tuple(errors),
            )
        )
    return results
