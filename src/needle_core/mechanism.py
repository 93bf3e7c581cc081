"""The closed-loop bar mechanism: one swim-wave motor angle to every joint angle.

Model (Ch 3.3, 6.1.1-6.1.2; the thesis gives no equations, so this is derived
from the described geometry):

1. Crank. Two rods sit in holes 8 mm apart on the motor disk, i.e. at crank
   radius ``r = 4 mm`` on opposite sides of the shaft; one pair of bars is
   pushed while its partner is pulled. With the motor angle ``phi`` measured
   from the position where the needle is straight, and rods long against the
   crank (the connecting-rod angle neglected), the bar travel is the
   Scotch-yoke ``s = r sin(phi)``.
2. Slot. A pin on the bar runs in a slot of the next link whose centre line
   passes the joint at the moment arm ``a = 4 mm``; a pin moving along the bar
   line at distance ``a`` from the pivot turns the slotted link by
   ``atan(s / a)``.
3. Chain. The bars transfer the motion down the chain and "the last joint
   turns furthest" (Ch 6.1.1; Appendix A's q_2 : q_3 : q_4 = 1 : 2 : 3), so
   joint ``j`` turns by ``ratio_j`` times the first joint's angle.
4. Calibration. The real linkage is far stiffer in geometry than in practice:
   the measured tip moves only millimetres, so a gain ``G`` multiplies the
   geometric angle; slack in the pins is a motor-angle dead band ``b``.

Hence ``theta_j = ratio_j * G * atan((r / a) sin(phi))`` for the slack-free
output angle ``phi``, monotonic on ``(-pi/2, pi/2)`` (the crank's dead
centres), which are the motor angle limits. :func:`fit_calibration` fits ``G``
and ``b`` to Ch 6.2.3.1's measured tip vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from .errors import MechanismError
from .kinematics import forward_kinematics
from .profiles import RigProfile

__all__ = [
    "BarMechanism",
    "BacklashState",
    "apply_backlash",
    "MeasuredVector",
    "MEASURED_CW",
    "MEASURED_CCW",
    "SWIM_TEST_COMMANDS",
    "CalibrationFit",
    "fit_calibration",
    "tip_displacement_m",
]


@dataclass(frozen=True)
class BarMechanism:
    """Map between the swim-wave motor's (slack-free) angle and the joint angles.

    Parameters
    ----------
    crank_radius_m : float
        Crank radius on the motor disk (m).
    moment_arm_m : float
        Distance from each revolute joint to its slot's centre line (m).
    joint_ratios : tuple of float
        Angle of each joint relative to the first, ``(1, 2)`` on the prototype.
    calibration_gain : float
        Measured angle over geometric angle (1).
    backlash_rad : float
        Dead band of the motor angle on reversal (rad of motor).
    """

    crank_radius_m: float
    moment_arm_m: float
    joint_ratios: tuple[float, ...]
    calibration_gain: float = 1.0
    backlash_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("crank_radius_m", "moment_arm_m", "calibration_gain"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise MechanismError(f"{name}: got {v!r}, expected a finite number > 0")
        if not self.joint_ratios or any(not (math.isfinite(x) and x > 0.0) for x in self.joint_ratios):
            raise MechanismError(f"joint_ratios: got {self.joint_ratios!r}, expected one or more numbers > 0")
        if not (math.isfinite(self.backlash_rad) and self.backlash_rad >= 0.0):
            raise MechanismError(f"backlash_rad: got {self.backlash_rad!r}, expected a finite number >= 0")

    @classmethod
    def from_profile(cls, profile: RigProfile) -> "BarMechanism":
        """The mechanism of a ``bar_linkage`` profile.

        Raises
        ------
        MechanismError
            For an ``independent`` profile, which has no swim-wave motor linkage.
        """
        m = profile.mechanism
        if m.kind != "bar_linkage":
            raise MechanismError(
                f"mechanism.kind: profile {profile.name!r} is {m.kind!r}; a BarMechanism needs 'bar_linkage'"
            )
        return cls(
            crank_radius_m=m.crank_radius_m,
            moment_arm_m=m.moment_arm_m,
            joint_ratios=tuple(m.joint_ratios),
            calibration_gain=m.calibration_gain,
            backlash_rad=m.backlash_rad,
        )

    # ------------------------------------------------------------------ protocol

    @property
    def n_revolute(self) -> int:
        return len(self.joint_ratios)

    @property
    def motor_angle_limits_rad(self) -> tuple[float, float]:
        """The crank's dead centres, ``(-pi/2, pi/2)``: beyond them the bars come back."""
        return (-0.5 * math.pi, 0.5 * math.pi)

    @cached_property
    def _ratios(self) -> NDArray[np.float64]:
        r = np.array(self.joint_ratios, dtype=np.float64)
        r.setflags(write=False)
        return r

    def base_angle(self, motor_angle_rad: ArrayLike) -> NDArray[np.float64]:
        """First joint's angle ``G atan((r/a) sin(phi))`` (rad), same shape as the input."""
        phi = np.asarray(motor_angle_rad, dtype=np.float64)
        k = self.crank_radius_m / self.moment_arm_m
        return self.calibration_gain * np.arctan(k * np.sin(phi))

    def base_angle_derivative(self, motor_angle_rad: ArrayLike) -> NDArray[np.float64]:
        """d(base angle)/d(phi) (1), same shape as the input."""
        phi = np.asarray(motor_angle_rad, dtype=np.float64)
        k = self.crank_radius_m / self.moment_arm_m
        ks = k * np.sin(phi)
        return self.calibration_gain * k * np.cos(phi) / (1.0 + ks * ks)

    @property
    def max_base_angle_rad(self) -> float:
        """First joint's angle at the dead centre (rad)."""
        return float(self.calibration_gain * math.atan(self.crank_radius_m / self.moment_arm_m))

    def _one_base_angle(self, phi: float) -> float:
        """``base_angle`` of one motor angle, in float arithmetic (one angle needs no array)."""
        return self.calibration_gain * math.atan(self.crank_radius_m / self.moment_arm_m * math.sin(phi))

    def joint_angles(self, motor_angle_rad: float) -> NDArray[np.float64]:
        """Joint angles (rad), shape (n_revolute,), at one motor angle (rad)."""
        return self._ratios * self._one_base_angle(float(motor_angle_rad))

    def joint_angles_derivative(self, motor_angle_rad: float) -> NDArray[np.float64]:
        """d theta_j / d phi (1), shape (n_revolute,): ``base_angle_derivative`` in float arithmetic."""
        phi = float(motor_angle_rad)
        k = self.crank_radius_m / self.moment_arm_m
        ks = k * math.sin(phi)
        return self._ratios * (self.calibration_gain * k * math.cos(phi) / (1.0 + ks * ks))

    def joint_angles_array(self, motor_angle_rad: ArrayLike) -> NDArray[np.float64]:
        """Joint angles for samples of shape (N,): shape (N, n_revolute) (rad)."""
        u = self.base_angle(np.asarray(motor_angle_rad, dtype=np.float64).reshape(-1))
        return u[:, None] * self._ratios[None, :]

    def joint_angles_derivative_array(self, motor_angle_rad: ArrayLike) -> NDArray[np.float64]:
        """d theta / d phi for samples of shape (N,): shape (N, n_revolute)."""
        du = self.base_angle_derivative(np.asarray(motor_angle_rad, dtype=np.float64).reshape(-1))
        return du[:, None] * self._ratios[None, :]

    def motor_angle_array(self, joint_angles_rad: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Best motor angle and residual for joint angles of shape (N, n_revolute).

        The best angle is the least-squares fit of the common base angle,
        ``u = sum(ratio_j theta_j) / sum(ratio_j^2)``, clipped to the dead
        centres and inverted. The residual is the largest deviation of any joint
        from the angle the mechanism produces at that motor angle (rad).

        Returns
        -------
        phi : ndarray, shape (N,)
            Motor angle (rad), within ``motor_angle_limits_rad``.
        residual : ndarray, shape (N,)
            ``max_j |theta_j - ratio_j u(phi)|`` (rad).
        """
        th = np.asarray(joint_angles_rad, dtype=np.float64)
        if th.ndim != 2 or th.shape[1] != self.n_revolute:
            raise MechanismError(f"joint_angles_rad: got shape {th.shape}, expected (N, {self.n_revolute})")
        r = self._ratios
        u = th @ r / float(r @ r)
        umax = self.max_base_angle_rad
        u_c = np.clip(u, -umax, umax)
        k = self.crank_radius_m / self.moment_arm_m
        arg = np.clip(np.tan(u_c / self.calibration_gain) / k, -1.0, 1.0)
        phi = np.arcsin(arg)
        residual = np.max(np.abs(th - self.base_angle(phi)[:, None] * r[None, :]), axis=1)
        return phi, residual

    def motor_angle(self, joint_angles_rad: ArrayLike) -> tuple[float, float]:
        """Best motor angle (rad) and residual (rad) for one set of joint angles.

        See :meth:`motor_angle_array`. The driver rejects a residual above
        ``profile.mechanism.tolerance_rad``.
        """
        th = np.asarray(joint_angles_rad, dtype=np.float64).reshape(-1)
        if th.shape[0] != self.n_revolute:
            raise MechanismError(f"joint_angles_rad: got shape {(1, th.shape[0])}, expected (N, {self.n_revolute})")
        # motor_angle_array's arithmetic on one set, in floats (a few joints need no arrays).
        angles, ratios = th.tolist(), self.joint_ratios
        if not all(math.isfinite(a) for a in angles):
            phi_a, res_a = self.motor_angle_array(th.reshape(1, -1))  # NaN propagates there
            return float(phi_a[0]), float(res_a[0])
        u = sum(r * a for r, a in zip(ratios, angles)) / sum(r * r for r in ratios)
        umax = self.max_base_angle_rad
        k = self.crank_radius_m / self.moment_arm_m
        arg = min(max(math.tan(min(max(u, -umax), umax) / self.calibration_gain) / k, -1.0), 1.0)
        phi = math.asin(arg)
        base = self._one_base_angle(phi)
        residual = max(abs(a - base * r) for r, a in zip(ratios, angles))
        return phi, residual

    def motor_angle_derivative(self, motor_angle_rad: ArrayLike, joint_rates: ArrayLike) -> NDArray[np.float64]:
        """Motor rate (rad/s) from joint rates of shape (N, n) by the chain rule.

        ``dphi/dt = (sum_j ratio_j dtheta_j/dt / sum_j ratio_j^2) / u'(phi)``,
        the derivative of the least-squares inverse; infinite at a dead centre.
        """
        rates = np.asarray(joint_rates, dtype=np.float64)
        r = self._ratios
        du = rates.reshape(-1, self.n_revolute) @ r / float(r @ r)
        with np.errstate(divide="ignore"):
            return du / self.base_angle_derivative(np.asarray(motor_angle_rad, dtype=np.float64).reshape(-1))


@dataclass(frozen=True)
class BacklashState:
    """Dead band between the motor and the linkage (a play operator).

    The output angle stays put while the motor moves inside the slack; once the
    motor has moved ``backlash_rad`` past the point of reversal it drags the
    output along, lagging by ``backlash_rad / 2`` about the band's centre.

    Attributes
    ----------
    backlash_rad : float
        Total slack (rad of motor).
    output_rad : float
        Slack-free angle that drives :class:`BarMechanism` (rad).
    motor_rad : float
        Last motor angle seen (rad).
    """

    backlash_rad: float
    output_rad: float = 0.0
    motor_rad: float = 0.0

    @classmethod
    def engaged(cls, *, motor_rad: float, backlash_rad: float, direction: int) -> "BacklashState":
        """A state with the slack taken up after moving in ``direction`` (+1 or -1)."""
        if direction not in (1, -1):
            raise MechanismError(f"direction: got {direction!r}, expected +1 or -1")
        return cls(backlash_rad, motor_rad - direction * 0.5 * backlash_rad, motor_rad)

    def update(self, motor_rad: float) -> "BacklashState":
        """The state after the motor has moved (monotonically) to ``motor_rad``."""
        half = 0.5 * self.backlash_rad
        out = min(max(self.output_rad, motor_rad - half), motor_rad + half)
        return BacklashState(self.backlash_rad, out, float(motor_rad))


def apply_backlash(motor_rad: ArrayLike, *, state: BacklashState) -> tuple[NDArray[np.float64], BacklashState]:
    """Output angles (rad) for a sequence of motor angles, shape (N,), and the final state."""
    m = np.asarray(motor_rad, dtype=np.float64).reshape(-1)
    out = np.empty_like(m)
    half = 0.5 * state.backlash_rad
    y = state.output_rad
    for i, x in enumerate(m.tolist()):
        y = min(max(y, x - half), x + half)
        out[i] = y
    final = BacklashState(state.backlash_rad, y, float(m[-1]) if m.size else state.motor_rad)
    return out, final


# ------------------------------------------------------------------ calibration


class MeasuredVector(NamedTuple):
    """A mean tip displacement reported in Ch 6.2.3.1 (world frame of Fig 6.9)."""

    magnitude_m: float
    angle_rad: float
    rotation: str

    @property
    def xy_m(self) -> NDArray[np.float64]:
        return self.magnitude_m * np.array([math.cos(self.angle_rad), math.sin(self.angle_rad)])


# Ch 6.2.3.1 calls both counter-clockwise; Ch 6.2.2 reaches the 143 deg target by
# counter-clockwise and the 49 deg target by clockwise rotation, so the 171 deg
# vector is the counter-clockwise run and the 63 deg one the clockwise run.
MEASURED_CW = MeasuredVector(2.9e-3, math.radians(63.0), "clockwise")
MEASURED_CCW = MeasuredVector(2.4e-3, math.radians(171.0), "counter-clockwise")
SWIM_TEST_COMMANDS = 50
"""Motor commands per swim-wave run (Ch 6.2.1: "fifty number of steps")."""


class CalibrationFit(NamedTuple):
    """Gain and backlash fitted to the two measured vectors, and how well they fit.

    Residuals compare the model's tip displacement (needle frame: x along the
    straight needle, y to the clockwise run's side) with the measured vector
    read in the same axes (Fig 6.9's world frame taken as the needle frame).

    Attributes
    ----------
    gain : float
    backlash_rad : float
        Motor-angle slack lost by the run that follows a reversal.
    step_angle_rad : float
        Motor angle per command used for the fit (rad).
    motor_travel_rad : float
        ``SWIM_TEST_COMMANDS * step_angle_rad``.
    model_cw_m, model_ccw_m : ndarray, shape (2,)
        Model tip displacements (m).
    magnitude_residual_m : tuple of float
        |model| - |measured| for (cw, ccw) (m); zero by construction.
    direction_residual_rad : tuple of float
        Model direction minus measured direction, wrapped to (-pi, pi].
    vector_residual_m : tuple of ndarray
        Model minus measured vector (m), (cw, ccw).
    best_frame_rotation_rad : float
        The world-frame rotation that best aligns both directions.
    best_frame_direction_residual_rad : float
        The direction error (each vector) left after that rotation.
    """

    gain: float
    backlash_rad: float
    step_angle_rad: float
    motor_travel_rad: float
    model_cw_m: NDArray[np.float64]
    model_ccw_m: NDArray[np.float64]
    magnitude_residual_m: tuple[float, float]
    direction_residual_rad: tuple[float, float]
    vector_residual_m: tuple[NDArray[np.float64], NDArray[np.float64]]
    best_frame_rotation_rad: float
    best_frame_direction_residual_rad: float


def tip_displacement_m(profile: RigProfile, mechanism: BarMechanism, output_rad: float) -> NDArray[np.float64]:
    """Tip displacement (m), shape (2,), from straight to the slack-free angle ``output_rad``."""
    n = profile.n_joints
    q = np.zeros(n)
    q[1:] = mechanism.joint_angles(output_rad)
    lengths = profile.geometry.lengths_m
    tip = forward_kinematics(lengths, q).tip
    tip0 = forward_kinematics(lengths, np.zeros(n)).tip
    return np.array([tip.x_m - tip0.x_m, tip.y_m - tip0.y_m])


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def fit_calibration(profile: RigProfile, *, step_unit: str = "full_step") -> CalibrationFit:
    """Fit gain and backlash to Ch 6.2.3.1's 2.9 mm (clockwise) and 2.4 mm runs.

    Each run starts from the straight needle and turns the motor by
    ``SWIM_TEST_COMMANDS`` commands. The clockwise run (the larger) is taken
    with the slack already taken up; the counter-clockwise run follows a
    reversal and loses ``backlash_rad`` of motor travel. ``gain`` is solved from
    the clockwise magnitude, then ``backlash_rad`` from the other; both are
    exact in magnitude, so the directions carry all the misfit.

    Parameters
    ----------
    profile : RigProfile
        A ``bar_linkage`` profile (geometry and crank are read from it).
    step_unit : {'full_step', 'command_unit'}
        Motor angle per command: the 1.8 deg full step (default: 50 steps are
        then exactly the quarter turn to the crank's dead centre) or Ch 6.2's
        measured 2.1 deg LabVIEW unit (105 deg, past the dead centre).
    """
    if step_unit == "full_step":
        step = profile.swim.full_step_rad
    elif step_unit == "command_unit":
        step = profile.swim.command_unit_rad
    else:
        raise MechanismError(f"step_unit: got {step_unit!r}, expected 'full_step' or 'command_unit'")
    base = BarMechanism.from_profile(profile)
    travel = SWIM_TEST_COMMANDS * step

    def mech(gain: float) -> BarMechanism:
        return BarMechanism(base.crank_radius_m, base.moment_arm_m, base.joint_ratios, gain, 0.0)

    def size(gain: float, phi: float) -> float:
        return float(np.linalg.norm(tip_displacement_m(profile, mech(gain), phi)))

    reach = min(travel, 0.5 * math.pi)
    eff_cw = min(travel, math.pi - travel) if travel > 0.5 * math.pi else travel
    gain = float(brentq(lambda g: size(g, eff_cw) - MEASURED_CW.magnitude_m, 1e-6, 0.5, xtol=1e-14))
    # The counter-clockwise run ends at -(travel - b); find the effective angle on
    # the monotonic branch (0, pi/2] and the slack that makes it.
    if size(gain, reach) < MEASURED_CCW.magnitude_m:
        raise MechanismError("calibration: the counter-clockwise magnitude exceeds the mechanism's reach")
    eff = float(brentq(lambda p: size(gain, p) - MEASURED_CCW.magnitude_m, 1e-9, reach, xtol=1e-14))
    backlash = travel - eff
    fitted = mech(gain)
    cw = tip_displacement_m(profile, fitted, travel)
    ccw = tip_displacement_m(profile, fitted, -(travel - backlash))
    mcw, mccw = MEASURED_CW.xy_m, MEASURED_CCW.xy_m
    dir_cw = _wrap(math.atan2(cw[1], cw[0]) - MEASURED_CW.angle_rad)
    dir_ccw = _wrap(math.atan2(ccw[1], ccw[0]) - MEASURED_CCW.angle_rad)
    # Rotating the world frame by alpha shifts both measured directions by -alpha;
    # the least-squares alpha is the circular mean of the two direction errors.
    alpha = math.atan2(math.sin(dir_cw) + math.sin(dir_ccw), math.cos(dir_cw) + math.cos(dir_ccw))
    left = abs(_wrap(dir_cw - alpha))
    return CalibrationFit(
        gain=gain,
        backlash_rad=backlash,
        step_angle_rad=step,
        motor_travel_rad=travel,
        model_cw_m=cw,
        model_ccw_m=ccw,
        magnitude_residual_m=(
            float(np.linalg.norm(cw)) - MEASURED_CW.magnitude_m,
            float(np.linalg.norm(ccw)) - MEASURED_CCW.magnitude_m,
        ),
        direction_residual_rad=(dir_cw, dir_ccw),
        vector_residual_m=(cw - mcw, ccw - mccw),
        best_frame_rotation_rad=-alpha,
        best_frame_direction_residual_rad=left,
    )
