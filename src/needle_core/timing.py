"""Step/direction timing rules of a stepper driver, checked on arrays of steps.

The same checker serves the driver (before it emits a schedule) and the
hardware simulator (on the pulses it receives), so it works on plain arrays of
rising-edge times and directions.

Rule semantics (the four numbers of LinuxCNC's stepgen, ``steplen``,
``stepspace``, ``dirsetup`` and ``dirhold``; the L297 row of LinuxCNC's
stepper-timing table gives 0.5 us, 0.5 us, 1 us and 4 us from ST's L297
datasheet, whose CLOCK minimum pulse width is 0.5 us and whose CW/CCW set-up
and hold times are 1 us and 4 us):

``pulse_too_short``
    Every step pulse is high over ``[t_k, t_k + pulse_width]``; the pulse
    width must be at least ``min_pulse_width_s`` (reported once, index 0).
``steps_too_close``
    The line must stay low at least ``min_step_spacing_s`` between the falling
    edge of one pulse and the rising edge of the next:
    ``t_k - t_{k-1} >= pulse_width + min_step_spacing_s``.
``dir_hold`` / ``dir_setup``
    Where the direction changes between steps ``k-1`` and ``k``, the DIR line
    is switched at the midpoint of the low gap,
    ``t_dir = (t_{k-1} + pulse_width + t_k) / 2``. The line must hold its old
    level at least ``dir_hold_s`` after the falling edge of step ``k-1``
    (``t_dir - t_{k-1} - pulse_width >= dir_hold_s``) and be set at least
    ``dir_setup_s`` before the rising edge of step ``k``
    (``t_k - t_dir >= dir_setup_s``). The midpoint is a convention both sides
    share: a receiver sees only the steps and their directions.

A first step whose direction differs from ``initial_direction`` (the DIR
line's level before the schedule) is checked for set-up against
``dir_set_time_s``, when given.
"""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import TimingError
from .profiles import TimingRules
from .steps import StepSchedule

__all__ = ["ViolationKind", "TimingViolation", "check_schedule", "check_steps", "raise_on_violation"]


class ViolationKind(str, Enum):
    PULSE_TOO_SHORT = "pulse_too_short"
    STEPS_TOO_CLOSE = "steps_too_close"
    DIR_SETUP = "dir_setup"
    DIR_HOLD = "dir_hold"


class TimingViolation(NamedTuple):
    """One broken rule.

    Attributes
    ----------
    kind : ViolationKind
    index : int
        Index of the step whose rising edge breaks the rule.
    time_s : float
        That step's time (s).
    value_s : float
        The measured width or gap (s).
    limit_s : float
        The least allowed value (s).
    """

    kind: ViolationKind
    # The field deliberately shadows tuple.index (the public name used by callers);
    # mypy cannot express a NamedTuple field overriding a tuple method.
    index: int  # type: ignore[assignment]
    time_s: float
    value_s: float
    limit_s: float

    @property
    def time(self) -> float:
        """Alias of ``time_s``."""
        return self.time_s

    @property
    def value(self) -> float:
        """Alias of ``value_s``."""
        return self.value_s

    @property
    def limit(self) -> float:
        """Alias of ``limit_s``."""
        return self.limit_s

    def message(self) -> str:
        return (
            f"{self.kind.value} at step {self.index} (t = {self.time_s:.9f} s): "
            f"{self.value_s * 1e6:.3f} us is below the limit {self.limit_s * 1e6:.3f} us "
            f"by {(self.limit_s - self.value_s) * 1e6:.3f} us"
        )


def check_steps(
    times_s: ArrayLike,
    directions: ArrayLike,
    rules: TimingRules,
    *,
    pulse_width_s: float,
    initial_direction: int = 0,
    dir_set_time_s: float | None = None,
    max_violations: int | None = None,
) -> list[TimingViolation]:
    """Every timing violation of a pulse train given as arrays.

    Parameters
    ----------
    times_s : array_like, shape (M,)
        Rising-edge time of every step (s).
    directions : array_like, shape (M,)
        +1 or -1 for every step.
    rules : TimingRules
    pulse_width_s : float
        Width of every pulse (s).
    initial_direction : int
        DIR level before the first step (0: unknown, not checked).
    dir_set_time_s : float, optional
        When the DIR line was set for the first step, if it changed.
    max_violations : int, optional
        Stop after this many (all by default).

    Returns
    -------
    list of TimingViolation
        In order of step index, then kind.
    """
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    d = np.asarray(directions).reshape(-1)
    if t.shape != d.shape:
        raise TimingError(f"directions: got {d.shape[0]} values for {t.shape[0]} step times")
    if d.size and not np.all((d == 1) | (d == -1)):
        i = int(np.flatnonzero((d != 1) & (d != -1))[0])
        raise TimingError(f"directions[{i}]: got {d[i].item()!r}, expected +1 or -1")
    out: list[TimingViolation] = []
    if t.size == 0:
        return out
    if pulse_width_s < rules.min_pulse_width_s:
        out.append(
            TimingViolation(ViolationKind.PULSE_TOO_SHORT, 0, float(t[0]), pulse_width_s, rules.min_pulse_width_s)
        )
    gap = np.diff(t)
    spacing_limit = pulse_width_s + rules.min_step_spacing_s
    low = gap - pulse_width_s  # time the STEP line is low between pulses
    change = d[1:] != d[:-1]
    half = 0.5 * low
    kinds = (ViolationKind.STEPS_TOO_CLOSE, ViolationKind.DIR_HOLD, ViolationKind.DIR_SETUP)
    masks = (gap < spacing_limit, change & (half < rules.dir_hold_s), change & (half < rules.dir_setup_s))
    values = (gap, half, half)
    limits = (spacing_limit, rules.dir_hold_s, rules.dir_setup_s)
    idx_parts: list[NDArray[np.intp]] = []
    code_parts: list[NDArray[np.intp]] = []
    val_parts: list[NDArray[np.float64]] = []
    lim_parts: list[NDArray[np.float64]] = []
    for code, (mask, val, lim) in enumerate(zip(masks, values, limits)):
        hits = np.flatnonzero(mask)
        idx_parts.append(hits + 1)
        code_parts.append(np.full(hits.size, code))
        val_parts.append(val[hits])
        lim_parts.append(np.full(hits.size, lim))
    if initial_direction in (1, -1) and d[0] != initial_direction and dir_set_time_s is not None:
        setup = float(t[0] - dir_set_time_s)
        if setup < rules.dir_setup_s:
            idx_parts.append(np.array([0]))
            code_parts.append(np.array([2]))
            val_parts.append(np.array([setup]))
            lim_parts.append(np.array([rules.dir_setup_s]))
    idx = np.concatenate(idx_parts)
    code_a = np.concatenate(code_parts)
    order = np.lexsort((code_a, idx))
    if max_violations is not None:
        order = order[: max(0, max_violations - len(out))]
    val_a, lim_a = np.concatenate(val_parts), np.concatenate(lim_parts)
    out.extend(
        TimingViolation(kinds[c], i, tt, v, lm)
        for i, c, tt, v, lm in zip(
            idx[order].tolist(), code_a[order].tolist(), t[idx[order]].tolist(), val_a[order].tolist(), lim_a[order].tolist()
        )
    )
    if max_violations is not None:
        out = out[:max_violations]
    return out


def check_schedule(schedule: StepSchedule, rules: TimingRules, *, pulse_width_s: float) -> list[TimingViolation]:
    """Every timing violation of a :class:`~needle_core.steps.StepSchedule` (see :func:`check_steps`)."""
    return check_steps(schedule.times_s, schedule.directions, rules, pulse_width_s=pulse_width_s)


def raise_on_violation(violations: list[TimingViolation], *, motor: str, rules: TimingRules) -> None:
    """Raise TimingError naming the first broken rule, its time and the rules' source."""
    if violations:
        v = violations[0]
        more = f" (and {len(violations) - 1} more)" if len(violations) > 1 else ""
        raise TimingError(f"{motor}: {v.message()}{more}; rules: {rules.source}")
