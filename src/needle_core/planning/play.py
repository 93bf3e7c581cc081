"""The swim motor's play (backlash) as the closed loop sees it (ROS-free).

The prototype's bar mechanism has play between the swim motor and the links
(``mechanism.backlash_rad``, 0.707 rad of motor fitted to Ch 6.2.3.1; see
``mechanism.BacklashState``): after a reversal the motor turns that far before the
links follow, and while engaged the links lag the motor by half of it. The driver
steps the motor as commanded (no compensation, as on the thesis's rig). Where the
joint states show the links (hardware_sim's do, through its ``BacklashState``), the
controller accounts for the play:

* the plan's tip, which a correction's model error is measured against, is taken
  with the links where the joint state shows them, carried along the plan's motor
  path through the play (:func:`carry`) to the pose's time. Measured against the
  rigid mechanism, the dead band read as an error that each correction added to
  the aim again while the links stood still; once the slack was taken up the tip
  overshot by what the aim had wound up (0.5 mm in ``bench_graph``'s 200 Hz loop)
  and the goal took 2-3 s more to come back;
* a correction ends the motor half the play beyond the links' goal, on the side the
  motor pushes from (:func:`engaging_motor_angle`); it turns back (a whole play of
  travel) only for a goal more than a motor step behind the links.

The half-play used is the largest gap between commanded motor and shown links seen
in the goal (:class:`ObservedPlay`, capped at the profile's whole play; the last joint
state's gap where that is larger): a rig whose joint states are the motor's counts
mapped through the rigid mechanism (no link sensing) shows none and is corrected as
before, and a play smaller than the profile's is not over-compensated (that would
hunt between the two sides).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..mechanism import BacklashState, apply_backlash

__all__ = ["ObservedPlay", "carry", "engaging_motor_angle"]

F64 = NDArray[np.float64]


def carry(output_rad: float, motor_rad: F64, half_rad: float) -> float:
    """The links' angle (as a motor angle, rad) after the motor passes through ``motor_rad``
    (N,) in order, from ``output_rad``, with ``half_rad`` of play each way: the mechanism's
    play operator (``BacklashState``, ``apply_backlash``)."""
    if motor_rad.size == 0:
        return output_rad
    state = BacklashState(2.0 * half_rad, output_rad, float(motor_rad[0]))
    step = np.diff(motor_rad)
    if bool(np.all(step >= 0.0)) or bool(np.all(step <= 0.0)):
        # One direction (the usual case over a few ms): only the first and the last angle count.
        return state.update(float(motor_rad[0])).update(float(motor_rad[-1])).output_rad
    return apply_backlash(motor_rad, state=state)[1].output_rad


def engaging_motor_angle(goal_output_rad: float, *, motor_rad: float, output_rad: float, half_rad: float,
                         reverse_deadband_rad: float) -> float:
    """The motor angle that leaves the links at ``goal_output_rad``, from the motor at ``motor_rad``
    with the links at ``output_rad`` (rad of motor).

    The motor keeps pushing the way it stands from the links (up when above them); a goal
    behind the links by no more than ``reverse_deadband_rad`` leaves them where they are.
    """
    if motor_rad >= output_rad:
        if goal_output_rad >= output_rad - reverse_deadband_rad:
            return max(goal_output_rad, output_rad) + half_rad
        return goal_output_rad - half_rad
    if goal_output_rad <= output_rad + reverse_deadband_rad:
        return min(goal_output_rad, output_rad) - half_rad
    return goal_output_rad + half_rad


class ObservedPlay:
    """The half-play a goal has seen: the largest gap between the commanded motor and the
    links a joint state showed, capped at ``max_half_rad``; below ``min_half_rad`` (a motor
    step: the counts' own rounding) none.
    """

    def __init__(self, *, max_half_rad: float, min_half_rad: float) -> None:
        for name, v in (("max_half_rad", max_half_rad), ("min_half_rad", min_half_rad)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: got {v!r}, expected a finite number >= 0")
        self.max_half_rad = max_half_rad
        self.min_half_rad = min_half_rad
        self._seen_rad = 0.0

    def observe(self, *, motor_rad: float, links_rad: float) -> None:
        """One joint state: the links at ``links_rad`` with the motor commanded to ``motor_rad``."""
        gap = abs(motor_rad - links_rad)
        if math.isfinite(gap):
            self._seen_rad = max(self._seen_rad, min(gap, self.max_half_rad))

    @property
    def half_rad(self) -> float:
        """The half-play to compensate (rad of motor)."""
        return self._seen_rad if self._seen_rad >= self.min_half_rad else 0.0
