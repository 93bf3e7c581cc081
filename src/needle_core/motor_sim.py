"""Simulated stepper hardware: received pulse chunks to executed motor positions.

The model stands where the motor drivers stand on the rig. It receives chunks of
exact step times (what the driver streams), checks every one against the
drivers' timing rules from the profile (not against the rules the chunk claims),
executes the steps as their times pass, loses forward steps of the stage while
the axial load exceeds the stage's thrust (a stall), and maps the executed motor
positions onto the joints through the mechanism, with its backlash.

Every irregularity is a :class:`Violation` with a kind from :data:`VIOLATION_KINDS`;
nothing is absorbed silently:

``pulse_too_short``, ``steps_too_close``, ``dir_setup``, ``dir_hold``
    :func:`needle_core.timing.check_schedule` on each chunk, preceded by the
    motor's previous step so that chunk boundaries are checked too.
``deadline_miss``
    The chunk arrived after its first step was due.
``sequence_gap``
    A chunk number skipped or repeated within a trajectory, a trajectory that
    does not start at chunk 0, or a chunk of an older trajectory.
``position_mismatch``
    ``position_before`` differs from where the received steps left the motor,
    or ``position_after`` differs from ``position_before + sum(directions)``.
``rules_mismatch``
    The chunk was built for weaker timing rules than the profile's.
``abort_late``
    An abort arrived after its cut: steps due between the cut and its arrival
    were already executed (counted per motor as ``after_cut``).
``malformed``
    Offsets not finite, negative or decreasing, directions other than +1/-1,
    or as many directions as offsets not given: the chunk is dropped whole (a
    driver would not know what to emit).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .mechanism import BacklashState, BarMechanism
from .profiles import MotorProfile, RigProfile, TimingRules
from .steps import StepSchedule
from .timing import check_schedule

__all__ = [
    "MOTORS",
    "VIOLATION_KINDS",
    "ReceivedChunk",
    "Violation",
    "MotorCounters",
    "AbortResult",
    "JointSample",
    "HardwareModel",
    "stage_thrust_n",
]

MOTORS: tuple[str, str] = ("stage", "swim")
VIOLATION_KINDS: tuple[str, ...] = (
    "pulse_too_short",
    "steps_too_close",
    "dir_setup",
    "dir_hold",
    "deadline_miss",
    "sequence_gap",
    "position_mismatch",
    "rules_mismatch",
    "malformed",
    "abort_late",
)
# Executed steps are remembered this long, to count those an abort arrived too late to drop (s).
_EXECUTED_MEMORY_S = 1.0
_Add = Callable[[str, str], None]  # records one violation: (kind, message)
# Window over which the executed step rate is measured for the velocity (s).
VELOCITY_WINDOW_S = 0.02


class ReceivedChunk(NamedTuple):
    """A chunk as it arrives (the fields of ``StepPulseTrain``), times in s on the shared clock."""

    motor: str
    trajectory_id: int
    sequence: int
    last: bool
    start_time_s: float
    step_offsets_s: NDArray[np.float64]
    directions: NDArray[np.int8]
    position_before: int
    position_after: int
    pulse_width_s: float
    rules: TimingRules


class Violation(NamedTuple):
    """One broken rule: its kind, where, and a message naming the value and the limit."""

    kind: str
    motor: str
    trajectory_id: int
    sequence: int
    message: str


class MotorCounters(NamedTuple):
    """Per-motor counts since the model was built (steps)."""

    received: int
    executed_position: int
    executed: int
    lost: int
    aborted: int
    pending: int
    after_cut: int = 0


class AbortResult(NamedTuple):
    """What an abort did: queued steps dropped, steps already executed past the cut, and a message.

    ``late_net_steps`` gives, per motor in :data:`MOTORS` order, the net displacement
    (sum of directions) of the steps executed at or after the cut: where the motor
    stands relative to the commanded count the driver keeps after its own cut.
    """

    dropped: int
    late_steps: int
    message: str
    late_net_steps: tuple[int, int] = (0, 0)
    late_by_motor: tuple[int, int] = (0, 0)


class JointSample(NamedTuple):
    """Joint positions and velocities from the executed motor positions.

    Attributes
    ----------
    names : tuple of str
        ``insertion``, ``theta2``, ...
    position : ndarray, shape (n,)
        m for insertion, rad for the revolute joints.
    velocity : ndarray, shape (n,)
        m/s, rad/s; from the executed step rate over the last 20 ms.
    """

    names: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]


def stage_thrust_n(stage: MotorProfile, thrust_model: str | None) -> float:
    """The stage's thrust (N) under ``thrust_model`` (``torque`` | ``thesis_literal``; None: the profile's)."""
    if thrust_model is None:
        return stage.thrust_n
    from dataclasses import replace

    return replace(stage, thrust_model=thrust_model).thrust_n


def _malformed(chunk: ReceivedChunk) -> str:
    """Why the chunk cannot be executed at all ('' if it can)."""
    off = np.asarray(chunk.step_offsets_s, dtype=np.float64).reshape(-1)
    d = np.asarray(chunk.directions).reshape(-1)
    if off.shape != d.shape:
        return f"directions: {d.shape[0]} values for {off.shape[0]} step_offsets"
    if not np.isfinite(chunk.start_time_s):
        return f"start_time: got {chunk.start_time_s!r}, must be finite"
    if off.size and not np.all(np.isfinite(off)):
        k = int(np.flatnonzero(~np.isfinite(off))[0])
        return f"step_offsets[{k}]: got {float(off[k])!r}, must be finite"
    if off.size and off[0] < 0.0:
        return f"step_offsets[0]: got {float(off[0])!r} s, must be >= 0"
    if off.size > 1 and np.any(np.diff(off) < 0.0):
        k = int(np.flatnonzero(np.diff(off) < 0.0)[0]) + 1
        return f"step_offsets[{k}]: {float(off[k])!r} s before the previous {float(off[k - 1])!r} s; must not decrease"
    if d.size and not np.all((d == 1) | (d == -1)):
        k = int(np.flatnonzero((d != 1) & (d != -1))[0])
        return f"directions[{k}]: got {int(d[k])}, expected +1 or -1"
    return ""


@dataclass
class _Motor:
    profile: MotorProfile
    times: deque[float] = field(default_factory=deque)
    dirs: deque[int] = field(default_factory=deque)
    received: int = 0
    executed: int = 0
    lost: int = 0
    aborted: int = 0
    position: int = 0
    received_position: int = 0
    last_time_s: float | None = None
    last_dir: int = 0
    trajectory_id: int = -1
    sequence: int = -1
    abort_at_s: float | None = None
    abort_id: int = -1
    recent: deque[tuple[float, int]] = field(default_factory=deque)
    recent_sum: int = 0  # sum of the directions in ``recent`` (steps), kept with it
    executed_log: deque[tuple[float, int]] = field(default_factory=deque)
    after_cut: int = 0


class HardwareModel:
    """Two simulated step/dir drivers and their motors, the mechanism and the load.

    Parameters
    ----------
    profile : RigProfile
    thrust_model : str or None
        Overrides ``profile.stage.thrust_model`` (``torque`` | ``thesis_literal``).
    """

    def __init__(self, *, profile: RigProfile, thrust_model: str | None = None) -> None:
        self.profile = profile
        self.thrust_n = stage_thrust_n(profile.stage, thrust_model)
        self.load_force_n = 0.0
        self._motors = {"stage": _Motor(profile.stage), "swim": _Motor(profile.swim)}
        self._mechanism = BarMechanism.from_profile(profile)
        self._backlash = BacklashState(profile.mechanism.backlash_rad)
        self.violations: dict[str, int] = {k: 0 for k in VIOLATION_KINDS}
        self.stalled = False
        # The last joint sample and what it was computed from (positions and windowed
        # step sums of both motors): equal inputs give an equal sample, and the
        # backlash update is idempotent at an unchanged motor angle.
        self._sample_key: tuple[int, int, int, int] | None = None
        self._sample: JointSample | None = None

    # ---------------------------------------------------------------- input
    def set_load(self, force_n: float) -> None:
        """Axial load on the stage (N, positive opposes forward motion); non-finite is ignored."""
        if np.isfinite(force_n):
            self.load_force_n = float(force_n)

    def receive(self, chunk: ReceivedChunk, *, now_s: float) -> list[Violation]:
        """Check a chunk and queue its steps; returns (and counts) every violation found."""
        if chunk.motor not in self._motors:
            v = Violation("sequence_gap", chunk.motor, chunk.trajectory_id, chunk.sequence,
                          f"motor: got {chunk.motor!r}, expected one of {', '.join(MOTORS)}")
            self.violations[v.kind] += 1
            return [v]
        m = self._motors[chunk.motor]
        out: list[Violation] = []

        def add(kind: str, message: str) -> None:
            out.append(Violation(kind, chunk.motor, chunk.trajectory_id, chunk.sequence, message))

        self._check_sequence(m, chunk, add)
        problem = _malformed(chunk)
        if problem:
            add("malformed", problem)
            for v in out:
                self.violations[v.kind] += 1
            return out
        times = chunk.start_time_s + np.asarray(chunk.step_offsets_s, dtype=np.float64)
        dirs = np.asarray(chunk.directions, dtype=np.int8)
        if m.abort_at_s is not None and chunk.trajectory_id <= m.abort_id:
            keep = times < m.abort_at_s
            m.aborted += int((~keep).sum())
            times, dirs = times[keep], dirs[keep]
        else:
            if chunk.position_before != m.received_position:
                add("position_mismatch", f"position_before: got {chunk.position_before} steps, the received steps "
                    f"left {chunk.motor} at {m.received_position}")
            if chunk.position_after != chunk.position_before + int(dirs.astype(np.int64).sum()):
                add("position_mismatch", f"position_after: got {chunk.position_after} steps, position_before "
                    f"{chunk.position_before} + {int(dirs.astype(np.int64).sum())} steps in the chunk")
        rules = m.profile.timing
        for name in ("min_pulse_width_s", "min_step_spacing_s", "dir_setup_s", "dir_hold_s"):
            claimed, needed = getattr(chunk.rules, name), getattr(rules, name)
            if claimed < needed:
                add("rules_mismatch", f"{name.removesuffix('_s')}: chunk built for {claimed:.3g} s, the "
                    f"{m.profile.driver} needs {needed:.3g} s")
        if times.size:
            if now_s > times[0]:
                add("deadline_miss", f"chunk arrived at {now_s:.6f} s, {(now_s - times[0]) * 1e3:.3f} ms after its "
                    f"first step was due ({times[0]:.6f} s)")
            self._check_timing(m, times, dirs, chunk.pulse_width_s, add)
            m.times.extend(times.tolist())
            m.dirs.extend(dirs.astype(int).tolist())
            m.received += int(times.size)
            m.received_position += int(dirs.astype(np.int64).sum())
            m.last_time_s, m.last_dir = float(times[-1]), int(dirs[-1])
        for v in out:
            self.violations[v.kind] += 1
        return out

    def _check_sequence(self, m: _Motor, chunk: ReceivedChunk, add: _Add) -> None:
        if chunk.trajectory_id != m.trajectory_id:
            if chunk.trajectory_id < m.trajectory_id:
                add("sequence_gap", f"trajectory_id: got {chunk.trajectory_id}, older than the running {m.trajectory_id}")
                return
            if chunk.sequence != 0:
                add("sequence_gap", f"sequence: trajectory {chunk.trajectory_id} starts at chunk {chunk.sequence}, "
                    f"expected 0")
            m.trajectory_id, m.sequence = chunk.trajectory_id, chunk.sequence
            return
        if chunk.sequence != m.sequence + 1:
            add("sequence_gap", f"sequence: got {chunk.sequence}, expected {m.sequence + 1} "
                f"(trajectory {chunk.trajectory_id})")
        m.sequence = max(m.sequence, chunk.sequence)

    def _check_timing(self, m: _Motor, times: NDArray[np.float64], dirs: NDArray[np.int8],
                      pulse_width_s: float, add: _Add) -> None:
        # Prefix the previous step so the pair across the chunk boundary is checked;
        # drop findings that concern the prefix alone (it was checked with its own chunk).
        if m.last_time_s is not None:
            t = np.concatenate(([m.last_time_s], times))
            d = np.concatenate(([m.last_dir], dirs)).astype(np.int8)
            first = 1
        else:
            t, d, first = times, dirs, 0
        sched = StepSchedule(t, d, 0, int(d.astype(np.int64).sum()))
        for tv in check_schedule(sched, m.profile.timing, pulse_width_s=pulse_width_s):
            if tv.index < first:
                continue
            add(tv.kind.value, f"{m.profile.driver}: {tv.message()}")

    def new_session(self) -> None:
        """A new driver (a restarted process): forget the trajectory ids and aborts of the last one.

        Trajectory ids only increase within one driver's run; a restarted driver numbers
        its trajectories from 1 again, and its chunks must not be taken for late chunks
        of trajectories the old one aborted. Steps already queued still run.
        """
        for m in self._motors.values():
            m.trajectory_id, m.sequence = -1, -1
            m.abort_at_s, m.abort_id = None, -1

    def abort(self, *, at_s: float, trajectory_id: int) -> AbortResult:
        """Drop queued steps at or after ``at_s`` of trajectories up to ``trajectory_id``.

        Later chunks of those trajectories lose their steps at or after ``at_s``
        too (they were sent before the abort). Steps at or after ``at_s`` that
        were already executed (the abort arrived late) are counted, per motor,
        as ``after_cut`` and as one ``abort_late`` violation.
        """
        dropped = 0
        late = 0
        net: list[int] = []
        counts: list[int] = []
        for m in self._motors.values():
            past = [d for t, d in m.executed_log if t >= at_s]
            n_late = len(past)
            m.after_cut += n_late
            late += n_late
            net.append(sum(past))
            counts.append(n_late)
            keep_t: deque[float] = deque()
            keep_d: deque[int] = deque()
            for t, d in zip(m.times, m.dirs):
                if t < at_s:
                    keep_t.append(t)
                    keep_d.append(d)
                else:
                    dropped += 1
                    m.received_position -= d
            m.aborted += len(m.times) - len(keep_t)
            m.times, m.dirs = keep_t, keep_d
            m.abort_at_s, m.abort_id = at_s, max(m.abort_id, trajectory_id)
            if m.times:
                m.last_time_s, m.last_dir = m.times[-1], m.dirs[-1]
            elif m.executed_log:
                m.last_time_s, m.last_dir = m.executed_log[-1]
            else:
                m.last_time_s, m.last_dir = None, 0
        message = ""
        if late:
            self.violations["abort_late"] += 1
            message = f"abort for t >= {at_s:.6f} s arrived late: {late} step(s) at or after the cut already executed"
        return AbortResult(dropped, late, message, (net[0], net[1]), (counts[0], counts[1]))

    # ---------------------------------------------------------------- time
    def advance(self, now_s: float) -> None:
        """Execute every queued step due at or before ``now_s``."""
        stage = self._motors["stage"]
        self.stalled = self.load_force_n > self.thrust_n
        for name, m in self._motors.items():
            while m.times and m.times[0] <= now_s:
                t = m.times.popleft()
                d = m.dirs.popleft()
                if name == "stage" and d > 0 and self.stalled:
                    m.lost += 1
                    continue
                m.position += d
                m.executed += 1
                m.recent.append((t, d))
                m.recent_sum += d
                m.executed_log.append((t, d))
            while m.recent and m.recent[0][0] < now_s - VELOCITY_WINDOW_S:
                m.recent_sum -= m.recent.popleft()[1]
            while m.executed_log and m.executed_log[0][0] < now_s - _EXECUTED_MEMORY_S:
                m.executed_log.popleft()
        del stage

    # ---------------------------------------------------------------- output
    def counters(self, motor: str) -> MotorCounters:
        m = self._motors[motor]
        return MotorCounters(m.received, m.position, m.executed, m.lost, m.aborted, len(m.times), m.after_cut)

    def motor_rate_steps_per_s(self, motor: str) -> float:
        """Executed step rate over the last :data:`VELOCITY_WINDOW_S` (steps/s, signed)."""
        return float(self._motors[motor].recent_sum) / VELOCITY_WINDOW_S

    def executed_state(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """Per motor, in :data:`MOTORS` order: executed position (steps), rate (steps/s), steps lost.

        The values of :meth:`counters` and :meth:`motor_rate_steps_per_s`, as floats, in one call.
        """
        st, sw = self._motors["stage"], self._motors["swim"]
        return (
            (float(st.position), float(sw.position)),
            (float(st.recent_sum) / VELOCITY_WINDOW_S, float(sw.recent_sum) / VELOCITY_WINDOW_S),
            (float(st.lost), float(sw.lost)),
        )

    def joint_sample(self) -> JointSample:
        """Joint state from the executed motor positions, through the mechanism and its backlash.

        The sample is recomputed only when a motor position or a windowed step count
        changed since the last call; otherwise the last one (read-only arrays) is returned.
        """
        st, sw = self._motors["stage"], self._motors["swim"]
        key = (st.position, sw.position, st.recent_sum, sw.recent_sum)
        if key != self._sample_key or self._sample is None:
            self._sample = self._compute_joint_sample()
            self._sample_key = key
        return self._sample

    def _compute_joint_sample(self) -> JointSample:
        st, sw = self._motors["stage"], self._motors["swim"]
        p = self.profile
        insertion_m = st.position * p.stage.units_per_step
        phi_rad = sw.position * p.swim.units_per_step
        self._backlash = self._backlash.update(phi_rad)
        phi_eff = self._backlash.output_rad
        theta = np.asarray(self._mechanism.joint_angles(phi_eff), dtype=np.float64).reshape(-1)
        v_stage = self.motor_rate_steps_per_s("stage") * p.stage.units_per_step
        phi_dot = self.motor_rate_steps_per_s("swim") * p.swim.units_per_step
        # Inside the slack the output does not follow the motor.
        engaged = abs(phi_rad - phi_eff) >= 0.5 * self._backlash.backlash_rad - 1e-12
        dtheta = self._mechanism.joint_angles_derivative(phi_eff) if engaged else np.zeros(p.n_revolute)
        position = np.concatenate(([insertion_m], theta))
        velocity = np.concatenate(([v_stage], dtheta * phi_dot))
        position.setflags(write=False)
        velocity.setflags(write=False)
        return JointSample(p.joint_names, position, velocity)

    @property
    def total_violations(self) -> int:
        return int(sum(self.violations.values()))
