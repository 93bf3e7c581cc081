"""The driver's ROS-free core: trajectories in, validated step chunks out.

:class:`DriverCore` holds everything the driver decides; the lifecycle node only
feeds it messages, the clock and the publisher count, and publishes what it
returns. Times are seconds on the node clock (``use_sim_time`` follows
``/clock``).

Streaming (Klipper's queue-ahead): an accepted trajectory is planned into
exact step times (:func:`needle_core.actuation.plan_pulses`), cut into chunks
(:func:`needle_core.actuation.chunk_schedule`), and each chunk is handed to the
backend ``lead_s`` before it starts. A chunk once sent is committed; aborting
(e-stop, watchdog, deactivate) drops every step at or after
``now + ABORT_MARGIN_S`` on both sides (the backend and this core's books), so
the commanded positions stay exact.

Safety rules enforced here:

- nothing is sent that was not validated: the trajectory by
  :func:`~needle_core.actuation.validate_trajectory`, every motor's whole step
  schedule by :func:`~needle_core.timing.check_schedule` and the soft travel
  limits, every chunk by the backend's own check before it is sent;
- an e-stop latches: no chunk is sent and every trajectory is rejected until reset;
- the watchdog: when the trajectory source disappears (no publisher for
  ``watchdog_timeout_s``) the queued steps are aborted and the motors hold.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numpy.typing import NDArray

from needle_core.actuation import (
    JointTrajectoryData,
    PulseChunk,
    TrajectoryBounds,
    plan_pulses,
    to_actuator_tracks,
)
from needle_core.actuation_validate import as_arrays
from needle_core.chunking import ChunkCursor
from needle_core.errors import NeedleError
from needle_core.mechanism import BarMechanism
from needle_core.profiles import RigProfile, load_profile
from needle_core.steps import StepSchedule
from needle_core.timing import check_schedule

from .backends import MOTORS, OutgoingChunk, StepperBackend
from .config import (
    LIMIT_POLICIES,
    DriverConfig,
    DriverPhase,
    DriverStatus,
    MotorReading,
    StopReport,
    SubmitResult,
    soft_limits_steps,
)

__all__ = [
    "ABORT_MARGIN_S",
    "STOP_CONFIRM_TIMEOUT_S",
    "STOP_SETTLED_MARK",
    "StopReport",
    "LIMIT_POLICIES",
    "DriverConfig",
    "DriverPhase",
    "SubmitResult",
    "MotorReading",
    "DriverStatus",
    "DriverCore",
    "soft_limits_steps",
]

ABORT_MARGIN_S = 0.02
"""An abort takes effect this long after it is decided (s): the time the abort
message has to reach the backend before the first step it drops is due."""

STOP_CONFIRM_TIMEOUT_S = 0.5
"""After an abort, a backend whose hardware makes the cut (``confirms_stops``) has this
long to report what ran past it (s); until then no trajectory starts, after it the
commanded count is kept as it is."""

STOP_SETTLED_MARK = "stop settled:"
"""Every abort is followed by one event starting with this once the commanded count is
final: at once for a backend that cuts in this process, on the hardware's report (or its
timeout) for one that does not. A trajectory sent after it starts from the final count."""

SPLICE_HOLDOFF_S = 0.01
"""After a splice's cut is sent, the new chunks wait this long (s)."""

_RATE_WINDOW_S = 0.02  # commanded step rate is measured over this window (s)


@dataclass
class _MotorBook:
    """One motor's committed steps: what was sent, and what of it is already due."""

    sent_position: int = 0
    emitted_position: int = 0
    future: deque[tuple[float, int]] = field(default_factory=deque)
    recent: deque[tuple[float, int]] = field(default_factory=deque)
    last_sent_step_s: float = -math.inf
    pending: ChunkCursor = field(default_factory=lambda: _idle_cursor())  # of the running trajectory
    sequence: int = 0
    steps_commanded: int = 0


def _idle_cursor() -> ChunkCursor:
    """A cursor with no chunk left (no trajectory running)."""
    cursor = ChunkCursor(StepSchedule(np.zeros(0), np.zeros(0, dtype=np.int8), 0, 0), max_steps_per_chunk=1,
                         max_chunk_duration_s=1.0)
    cursor.clear()
    return cursor


def _arrays(traj: JointTrajectoryData) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                               NDArray[np.float64] | None]:
    """The arrays of a trajectory ``submit`` has already checked and put in profile order."""
    acc = None if traj.accelerations is None or len(traj.accelerations) == 0 else np.asarray(traj.accelerations)
    return (np.asarray(traj.t_s, dtype=np.float64), np.asarray(traj.positions, dtype=np.float64),
            np.asarray(traj.velocities, dtype=np.float64), acc)


class DriverCore:
    """The driver's state machine, e-stop latch, watchdog and chunk streaming.

    Parameters
    ----------
    config : DriverConfig
    backend : StepperBackend
        Already built; opened and started by :meth:`open` and :meth:`start`.
    profile : RigProfile, optional
        Defaults to ``load_profile(config.profile)``.
    initial_steps : mapping of motor to int, optional
        Where the motors are (steps) when the core is built: open-loop steppers
        hold their position while the driver is reconfigured. Default 0 (home).
    last_trajectory_id : int
        Trajectory ids continue from here, so a consumer never sees an id twice
        across a reconfiguration.
    """

    def __init__(self, *, config: DriverConfig, backend: StepperBackend, profile: RigProfile | None = None,
                 initial_steps: Mapping[str, int] | None = None, last_trajectory_id: int = 0) -> None:
        self.config = config
        self.backend = backend
        self.profile = profile if profile is not None else load_profile(config.profile)
        self.mechanism = BarMechanism.from_profile(self.profile) if self.profile.coupled else None
        self.limits_steps = soft_limits_steps(self.profile, self.mechanism)
        start = dict(initial_steps or {})
        self._books = {m: _MotorBook(sent_position=int(start.get(m, 0)), emitted_position=int(start.get(m, 0)))
                       for m in MOTORS}
        self._streaming = False
        self._latched = False
        self._trajectory_id = int(last_trajectory_id)
        self._t0_s = 0.0
        self._accepted = 0
        self._rejected = 0
        self._last_rejection = ""
        self._time_scale = 1.0
        self._chunks_sent = 0
        self._watchdog_trips = 0
        self._late_chunks = 0
        self._no_source_since: float | None = None
        self._running = False
        self._t_end_s = -math.inf
        self._hold_until_s = -math.inf
        # The first abort whose report the hardware still owes: (cut, trajectory id, when sent);
        # and the cuts of later aborts sent while waiting, whose reports it covers (see confirm_stop).
        self._awaiting_stop: tuple[float, int, float] | None = None
        self._covered_stops: list[tuple[float, int]] = []
        self._rules = {"stage": self.profile.stage.timing, "swim": self.profile.swim.timing}
        self._motor_profiles = {"stage": self.profile.stage, "swim": self.profile.swim}

    # ---------------------------------------------------------------- lifecycle
    def open(self) -> None:
        """Acquire the backend's device (BackendError says what is missing)."""
        self.backend.open()

    def start(self, now_s: float) -> None:
        """Begin streaming (lifecycle activate)."""
        self.backend.start(now_s)
        self._streaming = True

    def stop(self, now_s: float) -> list[str]:
        """Bring the motors to rest and stop streaming (lifecycle deactivate)."""
        events = self._abort(now_s, reason="deactivate") if self._running else []
        self.backend.stop()
        self._streaming = False
        return events

    def close(self) -> None:
        """Release the backend (lifecycle cleanup)."""
        self.backend.close()

    # ---------------------------------------------------------------- commanded state
    def at_rest(self, now_s: float) -> bool:
        """No motion runs or is due: the next trajectory would start from rest, not splice."""
        return not self._running and now_s >= self._t_end_s

    def splice_due(self, now_s: float, start_s: float, *, next_tick_s: float) -> bool:
        """Whether a splice at ``start_s``, held until ``next_tick_s``, would run differently
        from one made now (needle_driver.supersede).

        A splice joins at the latest of ``start_s``, ``now + ABORT_MARGIN_S`` and the last
        committed step (``_splice``). The join moves when this tick sends a chunk, or when
        waiting would take ``now + ABORT_MARGIN_S`` past ``start_s``; with nothing running, or
        nothing left to send, the splice is due at once.
        """
        if self._latched or not self._running or start_s < next_tick_s + ABORT_MARGIN_S:
            return True
        pending = [b.pending for b in self._books.values() if b.pending]
        horizon = now_s + self.config.lead_s
        return not pending or any(self._t0_s + c.next_start_s <= horizon for c in pending)

    def positions_steps(self) -> dict[str, int]:
        """Commanded motor positions at the end of everything sent (steps)."""
        return {m: b.sent_position for m, b in self._books.items()}

    def commanded_q(self) -> NDArray[np.float64]:
        """Joint position at the end of everything sent (m, rad): where a new trajectory starts."""
        return self._q_of_steps(self.positions_steps())

    def reading(self, motor: str, now_s: float) -> MotorReading:
        """Steps emitted by ``now_s`` and their rate over the last 20 ms."""
        b = self._books[motor]
        self._settle(b, now_s)
        rate = float(sum(d for t, d in b.recent if t > now_s - _RATE_WINDOW_S)) / _RATE_WINDOW_S
        return MotorReading(b.emitted_position, rate)

    def _settle(self, b: _MotorBook, now_s: float) -> None:
        while b.future and b.future[0][0] <= now_s:
            t, d = b.future.popleft()
            b.emitted_position += d
            b.recent.append((t, d))
        while b.recent and b.recent[0][0] <= now_s - _RATE_WINDOW_S:
            b.recent.popleft()

    # ---------------------------------------------------------------- trajectories
    def _reject(self, message: str) -> SubmitResult:
        self._rejected += 1
        self._last_rejection = message
        return SubmitResult(False, message, self._trajectory_id, self._time_scale)

    def submit(self, traj: JointTrajectoryData, *, now_s: float, start_s: float | None = None) -> SubmitResult:
        """Validate and plan a trajectory; on success it replaces the running one.

        It starts from the commanded position (the end of everything already
        sent), no earlier than ``now_s + lead_s``, nor than ``start_s`` if given.
        """
        if self._latched:
            return self._reject("rejected: e-stop latched; call /needle/reset first")
        if not self._streaming:
            return self._reject("rejected: driver is not active (lifecycle state must be 'active')")
        not_ready = self.backend.ready()
        if not_ready:
            return self._reject(f"rejected: {not_ready}")
        if self._awaiting_stop is not None:
            at, _, sent = self._awaiting_stop
            return self._reject(
                f"rejected: waiting for the hardware to report where the stop at t = {at:.3f} s left the motors "
                f"(asked {(now_s - sent) * 1e3:.0f} ms ago; STOP_CONFIRM_TIMEOUT_S {STOP_CONFIRM_TIMEOUT_S:g} s); "
                f"send again after the driver's '{STOP_SETTLED_MARK}' event")
        # A moving start continues the running trajectory; "running" lasts to its
        # nominal end, which can come after its last step (the final approach may
        # cross no step boundary).
        in_motion = self._running or now_s < self._t_end_s
        try:
            # The structure first (names, counts, ragged rows, non-finite values): every later
            # step may index it, and a malformed message is refused naming its field. From here
            # on the trajectory is in profile order as arrays (see _arrays).
            t, pos, vel, acc = as_arrays(traj, profile=self.profile)
        except NeedleError as exc:
            return self._reject(f"rejected: {exc}")
        traj = JointTrajectoryData(self.profile.joint_names, t, pos, vel, acc)
        # A trajectory that starts moving continues the running one; so does one stamped at or
        # after the running one's end (it starts at rest where that one ends: a correction sent
        # as an insertion finishes). Taken from rest instead, it would start from the steps sent
        # so far, dropping the unsent rest of the running one, and its first point snapped back
        # onto them made an acceleration spike over its first segment.
        if in_motion and (np.any(vel[0] != 0.0) or (start_s is not None and start_s >= self._t_end_s)):
            return self._splice(traj, now_s=now_s, start_s=start_s)
        current = self.commanded_q()
        traj = self._snap_start(traj, current, at_rest=True)
        policy = self.config.limit_policy
        try:
            # plan_pulses runs validate_trajectory (shape, limits, mechanism, start) before and after scaling.
            plan = plan_pulses(traj, profile=self.profile, mechanism=self.mechanism, policy=policy, current_q=current,
                               start_tolerance=self.config.start_tolerance,
                               pulse_width_s={m: self.config.pulse_width_s for m in MOTORS})
        except NeedleError as exc:
            return self._reject(f"rejected: {exc}")
        schedules = {m: plan.schedules.get(m, self._hold(m)) for m in MOTORS}
        for motor, sched in schedules.items():
            b = self._books[motor]
            if sched.start_position_steps != b.sent_position:
                return self._reject(
                    f"rejected: {motor}: the plan starts at {sched.start_position_steps} steps, the commanded "
                    f"position is {b.sent_position} steps"
                )
            problem = self._check_motor(motor, sched.times_s, sched.directions, sched.start_position_steps)
            if problem:
                return self._reject(f"rejected: {problem}")
        # Committed steps of the old trajectory still run; the new one begins after them.
        guard = max(self.config.pulse_width_s + r.dir_hold_s + r.dir_setup_s + r.min_step_spacing_s
                    for r in self._rules.values())
        last_sent = max(b.last_sent_step_s for b in self._books.values())
        # A stamped trajectory starts exactly at its stamp (the planner's clock and
        # ours then agree on where the rig is at any later splice), provided the
        # first chunk can still reach the backend; an unstamped one after lead_s.
        earliest = now_s + (ABORT_MARGIN_S if start_s is not None else self.config.lead_s)
        t0 = max(earliest, last_sent + guard, start_s if start_s is not None else -math.inf)
        self._trajectory_id += 1
        self._t0_s = t0
        self._t_end_s = t0 + float(plan.duration_s)
        for motor, sched in schedules.items():
            b = self._books[motor]
            b.pending = ChunkCursor(sched, max_steps_per_chunk=self.config.max_steps_per_chunk,
                                    max_chunk_duration_s=self.config.chunk_duration_s)
            b.sequence = 0
        self._running = True
        self._no_source_since = None
        self._accepted += 1
        self._time_scale = float(plan.time_scale)
        msg = f"accepted trajectory {self._trajectory_id}: {len(schedules['stage'].times_s)} stage and " \
              f"{len(schedules['swim'].times_s)} swim steps from t = {t0:.3f} s"
        if self._time_scale != 1.0:
            msg += f"; time-scaled by {self._time_scale:.3f} to respect the motor limits"
        return SubmitResult(True, msg, self._trajectory_id, self._time_scale)

    def _snap_start(self, traj: JointTrajectoryData, q_now: NDArray[np.float64], *,
                    at_rest: bool) -> JointTrajectoryData:
        """The trajectory started exactly where the motors are.

        A first point within ``start_tolerance`` of the commanded position (and,
        from rest, moving slower than 1 % of each joint's speed limit) is moved
        onto it, so the step counts join without a jump; anything further off is
        left for validation to reject with its reason.
        """
        t, pos, vel, acc = _arrays(traj)
        tol = self.config.start_tolerance if self.config.start_tolerance is not None else 1e-3
        if float(np.max(np.abs(pos[0] - q_now))) > tol:
            return traj
        pos = pos.copy()
        vel = vel.copy()
        pos[0] = q_now
        if at_rest:
            vmax = self.profile.limits.as_arrays()[2]
            if np.all(np.abs(vel[0]) <= 0.01 * vmax):
                vel[0] = 0.0
        return JointTrajectoryData(self.profile.joint_names, t, pos, vel, acc)

    def _shift_to_counts(self, traj: JointTrajectoryData, counts: Mapping[str, int]) -> tuple[JointTrajectoryData, str]:
        """The replacement moved, in actuator space, by the whole steps that put its
        start within half a step of the motors' counts at the cut.

        The planner and this driver sample the running trajectory on two clocks,
        so on a busy machine the replacement can start a few steps from where the
        motors are at the cut; the closed loop removes the offset with its next
        correction. An offset beyond ``start_tolerance`` is left for validation
        to reject. Returns the trajectory and a note of the shift ('' if none).
        """
        t, pos, vel, acc = _arrays(traj)
        # Usually no shift is needed: the first point alone says so, without the whole tracks.
        first = {"stage": float(pos[0, 0]) / self.profile.stage.units_per_step}
        if self.mechanism is not None:
            phi0, _ = self.mechanism.motor_angle(pos[0, 1:])
            first["swim"] = phi0 / self.profile.swim.units_per_step
        if all(abs(float(counts[m]) - p0) <= 0.5 for m, p0 in first.items()):
            return traj, ""
        try:
            tracks = to_actuator_tracks(traj, profile=self.profile, mechanism=self.mechanism)
        except NeedleError:
            return traj, ""  # beyond the mechanism: validation refuses it with the reason
        pos = pos.copy()
        vel = vel.copy()
        notes = []
        for motor, track in tracks.items():
            off = float(counts[motor]) - float(track.pos_steps[0])
            if abs(off) <= 0.5:
                continue
            shift = float(round(off))
            notes.append(f"{motor} {shift:+.0f} steps")
            if motor == "stage":
                pos[:, 0] += shift * self.profile.stage.units_per_step
            else:
                assert self.mechanism is not None
                unit = self.profile.swim.units_per_step
                phi = track.pos_steps * unit + shift * unit
                phid = track.vel_steps_per_s * unit
                pos[:, 1:] = self.mechanism.joint_angles_array(phi)
                vel[:, 1:] = self.mechanism.joint_angles_derivative_array(phi) * phid[:, None]
        if not notes:
            return traj, ""
        return JointTrajectoryData(self.profile.joint_names, t, pos, vel, acc), "shifted " + ", ".join(notes)

    def _late_join(self, traj: JointTrajectoryData, *, start_s: float, at_s: float) -> JointTrajectoryData:
        """The part of a stamped trajectory from ``at_s`` on (its stamp already passed)."""
        from needle_core.trajectory import HermiteTrajectory

        t, pos, vel, _ = _arrays(traj)
        tau = at_s - start_s
        if tau <= 0.0:
            return traj
        if tau >= t[-1] - 1e-3:
            raise NeedleError(f"splice: the trajectory stamped {start_s:.3f} s ends before it can join at {at_s:.3f} s")
        herm = HermiteTrajectory(t, pos, vel)
        first = herm.sample(np.array([tau]))
        keep = t > tau + 1e-3
        t_new = np.concatenate(([0.0], t[keep] - tau))
        return JointTrajectoryData(self.profile.joint_names, t_new, np.vstack((first.q, pos[keep])),
                                   np.vstack((first.qd, vel[keep])), None)

    def _q_of_steps(self, steps: Mapping[str, int]) -> NDArray[np.float64]:
        """Joint position (m, rad) of motor counts; independent joints have no
        actuator on this rig, so they stay straight."""
        st = steps["stage"] * self.profile.stage.units_per_step
        if self.mechanism is None:
            return np.concatenate(([st], np.zeros(self.profile.n_revolute)))
        phi = steps["swim"] * self.profile.swim.units_per_step
        theta = np.asarray(self.mechanism.joint_angles(phi), dtype=np.float64).reshape(-1)
        return np.concatenate(([st], theta))

    def _splice(self, traj: JointTrajectoryData, *, now_s: float, start_s: float | None) -> SubmitResult:
        """Replace the running trajectory from ``start_s`` with one that continues it.

        The rule (the README's splice rule): the replacement's first point is the
        running trajectory's state at its ``header.stamp`` (the splice time), which
        must be at least ``ABORT_MARGIN_S`` ahead. Steps of the running trajectory
        before the splice time still run (sent or not yet sent); those at or after
        it are dropped (the backend is told to cut them); the replacement's steps
        follow, and the whole joined schedule is checked against the timing rules
        and soft limits before anything is committed.
        """
        if start_s is None:
            return self._reject("rejected: a trajectory that starts moving replaces the running one and needs "
                                "header.stamp (the splice time); got none")
        # Steps already sent are committed (as in Klipper's queue): the
        # replacement joins after the last of them, so no cut has to race the
        # chunks to the hardware. A join later than the stamp takes the
        # replacement where it is at the join, as the planner's splice rule says.
        guard = max(self.config.pulse_width_s + r.dir_hold_s + r.dir_setup_s + r.min_step_spacing_s
                    for r in self._rules.values())
        last_sent = max(b.last_sent_step_s for b in self._books.values())
        at = max(float(start_s), now_s + ABORT_MARGIN_S, last_sent + guard)
        if at > float(start_s):
            try:
                traj = self._late_join(traj, start_s=float(start_s), at_s=at)
            except NeedleError as exc:
                # All of it lies before the earliest join: the motion it asked for (a stop, the
                # end of an insertion) should be over by then, so the running one stops there.
                events = self._abort(now_s, reason="late stop")
                return self._reject(f"rejected: {exc}; stopped at once instead ({'; '.join(events)})")
        prefix: dict[str, tuple[NDArray[np.float64], NDArray[np.int8]]] = {}
        at_steps: dict[str, int] = {}
        kept_sent: dict[str, int] = {}
        for motor, b in self._books.items():
            dropped = sum(d for t, d in b.future if t >= at)
            # the unsent steps of the running trajectory before the splice time, on the clock
            untaken_t, untaken_d = b.pending.untaken_before(at - self._t0_s)
            kept_sent[motor] = b.sent_position - dropped
            prefix[motor] = (untaken_t + self._t0_s, untaken_d)
            at_steps[motor] = kept_sent[motor] + int(untaken_d.sum(dtype=np.int64))
        traj, shift_note = self._shift_to_counts(traj, at_steps)
        # No snapping here: the replacement's first point is the running
        # trajectory's state at the cut, so it lies within half a step of the
        # count there, and moving it by that half step over a short first
        # segment would make an acceleration spike.
        bounds = TrajectoryBounds(moving_start=True)
        try:
            plan = plan_pulses(traj, profile=self.profile, mechanism=self.mechanism, policy="reject",
                               current_q=self._q_of_steps(at_steps), start_tolerance=self.config.start_tolerance,
                               bounds=bounds, start_positions_steps=at_steps,
                               pulse_width_s={m: self.config.pulse_width_s for m in MOTORS},
                               check_timing=False)  # the joined schedule is checked below, these steps in it
        except NeedleError as exc:
            return self._reject(f"rejected (splice at t = {at:.3f} s): {exc}")
        joined: dict[str, StepSchedule] = {}
        for motor in MOTORS:
            times, dirs = prefix[motor]
            new = plan.schedules.get(motor)
            new_t = np.zeros(0) if new is None else np.asarray(new.times_s, dtype=np.float64)
            new_d = np.zeros(0, dtype=np.int8) if new is None else np.asarray(new.directions, dtype=np.int8)
            # the joined schedule's time zero is the splice time
            all_t = np.concatenate((times - at, new_t))
            all_d = np.concatenate((dirs, new_d)).astype(np.int8)
            start = kept_sent[motor]
            joined[motor] = StepSchedule(all_t, all_d, start, start + int(all_d.astype(np.int64).sum()))
            # Check the junction too: include the last sent step that is kept.
            kept = [(t, d) for t, d in self._books[motor].future if t < at]
            if kept and all_t.size:
                t_k, d_k = kept[-1]
                check_t = np.concatenate(([t_k - at], all_t))
                check_d = np.concatenate(([d_k], all_d)).astype(np.int8)
                problem = self._check_motor(motor, check_t, check_d, start - d_k)
            else:
                problem = self._check_motor(motor, all_t, all_d, start)
            if problem:
                return self._reject(f"rejected (splice at t = {at:.3f} s): {problem}")
        # Commit: cut the running trajectory's sent steps at the splice time. The
        # cut and the chunks travel on different topics: hold the new chunks back
        # for SPLICE_HOLDOFF_S so the backend has the cut first (the earliest
        # unsent step is about lead_s away, so nothing is late for it).
        if any(t >= at for b in self._books.values() for t, _ in b.future):  # not by construction; kept as a guard
            self.backend.abort(at, self._trajectory_id)
            self._hold_until_s = now_s + SPLICE_HOLDOFF_S
        for motor, b in self._books.items():
            for t, d in b.future:
                if t >= at:
                    b.sent_position -= d
                    b.steps_commanded -= 1
            b.future = deque((t, d) for t, d in b.future if t < at)
            b.last_sent_step_s = b.future[-1][0] if b.future else min(b.last_sent_step_s, at)
        self._trajectory_id += 1
        self._t0_s = at
        self._t_end_s = at + float(plan.duration_s)
        for motor, sched in joined.items():
            b = self._books[motor]
            b.pending = ChunkCursor(sched, max_steps_per_chunk=self.config.max_steps_per_chunk,
                                    max_chunk_duration_s=self.config.chunk_duration_s)
            b.sequence = 0
        self._running = True
        self._no_source_since = None
        self._accepted += 1
        self._time_scale = 1.0
        return SubmitResult(True, f"accepted trajectory {self._trajectory_id}: spliced at t = {at:.3f} s "
                                  f"({len(joined['stage'].times_s)} stage and {len(joined['swim'].times_s)} swim steps"
                                  f"{'; ' + shift_note if shift_note else ''})",
                            self._trajectory_id, 1.0, spliced=True)

    def _hold(self, motor: str) -> "StepSchedule":
        """No steps: a motor the profile does not drive (the swim motor of an independent-joint rig)."""
        p = self._books[motor].sent_position
        return StepSchedule(np.zeros(0), np.zeros(0, dtype=np.int8), p, p)

    def _check_motor(self, motor: str, times: NDArray[np.float64], dirs: NDArray[np.int8], start: int) -> str:
        """Timing rules, soft limits and the backend's own bound over a whole schedule ('' if fine)."""
        d = np.asarray(dirs, dtype=np.int64)
        sched = StepSchedule(np.asarray(times, dtype=np.float64), np.asarray(dirs, dtype=np.int8), start,
                             start + int(d.sum()))
        found = check_schedule(sched, self._rules[motor], pulse_width_s=self.config.pulse_width_s)
        if found:
            return f"{motor}: {found[0].message()} ({len(found)} timing violation(s))"
        lo, hi = self.limits_steps[motor]
        if d.size:
            path = start + np.cumsum(d)
            if path.min() < lo or path.max() > hi:
                k = int(np.argmax((path < lo) | (path > hi)))
                return (f"{motor}: step {k} reaches {int(path[k])} steps, outside the soft travel limits "
                        f"[{lo}, {hi}] steps")
        bound = float(self.backend.min_step_spacing_s)
        if bound > 0.0 and times.size > 1 and float(np.diff(times).min()) < bound:
            k = int(np.argmin(np.diff(times))) + 1
            return (f"{motor}: step {k} is {float(np.diff(times)[k - 1]) * 1e6:.1f} us after the previous one; "
                    f"backend '{self.backend.name}' needs >= {bound * 1e6:.0f} us")
        return ""

    # ---------------------------------------------------------------- streaming
    def tick(self, now_s: float) -> list[str]:
        """Hand every chunk due within ``lead_s`` to the backend; returns event messages."""
        events: list[str] = []
        if self._awaiting_stop is not None and not 0.0 <= now_s - self._awaiting_stop[2] < STOP_CONFIRM_TIMEOUT_S:
            at = self._awaiting_stop[0]
            self._awaiting_stop, self._covered_stops = None, []
            events.append(f"{STOP_SETTLED_MARK} no report from the hardware within {STOP_CONFIRM_TIMEOUT_S:g} s of the "
                          f"stop at t = {at:.3f} s; the commanded count is kept (is hardware_sim running?)")
        if not self._streaming:
            return events
        self.backend.service(now_s)
        if self._latched or not self._running or now_s < self._hold_until_s:
            return events
        horizon = now_s + self.config.lead_s
        for motor in MOTORS:
            b = self._books[motor]
            while b.pending and self._t0_s + b.pending.next_start_s <= horizon:
                pc = b.pending.take()
                chunk = self._outgoing(motor, pc, b)
                try:
                    if chunk.position_before != b.sent_position:
                        raise NeedleError(f"{motor} chunk {chunk.sequence} starts at {chunk.position_before} steps, "
                                          f"the commanded position is {b.sent_position}")
                    self.backend.check(chunk)
                except NeedleError as exc:
                    events += self._abort(now_s, reason=f"chunk refused: {exc}")
                    return events
                self.backend.send(chunk)
                self._chunks_sent += 1
                b.sequence += 1
                b.sent_position = chunk.position_after
                times = chunk.step_times_s
                b.future.extend(zip(times.tolist(), chunk.directions.astype(int).tolist()))
                b.steps_commanded += int(times.size)
                if times.size:
                    b.last_sent_step_s = float(times[-1])
                    if times[0] < now_s:
                        # The node ran late by more than lead_s: the hardware sees a deadline miss.
                        self._late_chunks += 1
        if all(not b.pending for b in self._books.values()):
            last = max(b.last_sent_step_s for b in self._books.values())
            if now_s >= last:
                self._running = False
                events.append(f"trajectory {self._trajectory_id} complete; holding position")
        return events

    def _outgoing(self, motor: str, pc: PulseChunk, b: _MotorBook) -> OutgoingChunk:
        return OutgoingChunk(
            motor=motor,
            trajectory_id=self._trajectory_id,
            sequence=b.sequence,
            last=bool(pc.last),
            start_time_s=self._t0_s + float(pc.start_time_s),
            step_offsets_s=np.asarray(pc.step_offsets_s, dtype=np.float64),
            directions=np.asarray(pc.directions, dtype=np.int8),
            position_before=int(pc.position_before),
            position_after=int(pc.position_after),
            pulse_width_s=self.config.pulse_width_s,
            rules=self._rules[motor],
        )

    def _abort(self, now_s: float, *, reason: str) -> list[str]:
        at = now_s + ABORT_MARGIN_S
        self.backend.abort(at, self._trajectory_id)
        dropped = 0
        for b in self._books.values():
            b.pending.clear()
            keep = deque((t, d) for t, d in b.future if t < at)
            for t, d in b.future:
                if t >= at:
                    b.sent_position -= d
                    b.steps_commanded -= 1
                    dropped += 1
            b.future = keep
            b.last_sent_step_s = keep[-1][0] if keep else min(b.last_sent_step_s, at)
        self._running = False
        self._t_end_s = -math.inf
        events = [f"{reason}: trajectory {self._trajectory_id} stopped at t = {at:.3f} s, {dropped} queued step(s) "
                  f"dropped; holding position"]
        if not self.backend.confirms_stops:
            events.append(f"{STOP_SETTLED_MARK} backend '{self.backend.name}' made the cut at t = {at:.3f} s itself")
        elif self._awaiting_stop is None:
            self._awaiting_stop = (at, self._trajectory_id, now_s)
        else:
            # The hardware's report of the first cut covers every step at or after this later one.
            self._covered_stops.append((at, self._trajectory_id))
        return events

    def confirm_stop(self, report: StopReport) -> list[str]:
        """The hardware's report of an abort; returns event messages.

        Steps it executed at or after the cut (the abort reached it late) are real
        motion: they join the commanded count, so the next trajectory starts where
        the motors are and the count equals the steps executed (no drift). This is
        a host reading the controller's step counter after a stop.
        """
        def same(cut: tuple[float, int]) -> bool:
            return report.trajectory_id == cut[1] and abs(report.at_s - cut[0]) < 1e-6

        late = {m: int(report.late_net_steps.get(m, 0)) for m in MOTORS}
        count = {m: int(report.late_steps.get(m, 0)) for m in MOTORS}
        waiting = self._awaiting_stop
        if waiting is None or not same((waiting[0], waiting[1])):
            if any(same(c) for c in self._covered_stops):
                self._covered_stops = [c for c in self._covered_stops if not same(c)]
                return []
            if any(count.values()):
                return [f"the hardware executed {count['stage']} stage and {count['swim']} swim step(s) past the "
                        f"cut at t = {report.at_s:.3f} s (trajectory {report.trajectory_id}), a stop this driver does "
                        f"not wait for; the commanded count is kept"]
            return []
        self._awaiting_stop = None
        if not any(count.values()):
            return [f"{STOP_SETTLED_MARK} the hardware stopped at the cut at t = {report.at_s:.3f} s"]
        for motor, b in self._books.items():
            b.sent_position += late[motor]
            b.emitted_position += late[motor]
            b.steps_commanded += count[motor]
        pos = self.positions_steps()
        return [f"{STOP_SETTLED_MARK} the abort reached the hardware late: it executed {count['stage']} stage and "
                f"{count['swim']} swim step(s) past the cut at t = {report.at_s:.3f} s; the commanded position "
                f"follows them (stage {pos['stage']}, swim {pos['swim']} steps)"]

    # ---------------------------------------------------------------- safety
    def fault(self, now_s: float, *, reason: str) -> list[str]:
        """Abort the running trajectory for ``reason`` (no latch); nothing if idle."""
        return self._abort(now_s, reason=reason) if self._running else []

    def estop(self, now_s: float) -> list[str]:
        """Stop all pulses (abort the queue) and latch."""
        events = self._abort(now_s, reason="e-stop")
        self._latched = True
        return events

    def reset(self) -> str:
        """Clear the e-stop latch."""
        was = self._latched
        self._latched = False
        return "e-stop latch cleared" if was else "e-stop was not latched"

    def source_count(self, publishers: int, now_s: float) -> list[str]:
        """Watchdog: the trajectory topic's publisher count, sampled at ``now_s``."""
        if not self._running or publishers > 0:
            self._no_source_since = None
            return []
        if self._no_source_since is None:
            self._no_source_since = now_s
        if now_s - self._no_source_since >= self.config.watchdog_timeout_s:
            self._watchdog_trips += 1
            self._no_source_since = None
            return self._abort(now_s, reason="watchdog: the trajectory publisher disappeared")
        return []

    def source_lost(self, now_s: float, *, reason: str) -> list[str]:
        """Watchdog, confirmed loss (a liveliness lease expired): trip at once if running."""
        if not self._running:
            return []
        self._watchdog_trips += 1
        self._no_source_since = None
        return self._abort(now_s, reason=f"watchdog: {reason}")

    # ---------------------------------------------------------------- status
    @property
    def estop_latched(self) -> bool:
        return self._latched

    @property
    def phase(self) -> DriverPhase:
        if not self._streaming:
            return DriverPhase.STOPPED
        return DriverPhase.RUNNING if self._running else DriverPhase.IDLE

    def status(self) -> DriverStatus:
        return DriverStatus(
            phase=self.phase,
            estop_latched=self._latched,
            accepted=self._accepted,
            rejected=self._rejected,
            last_rejection=self._last_rejection,
            time_scale=self._time_scale,
            trajectory_id=self._trajectory_id,
            steps_commanded={m: b.steps_commanded for m, b in self._books.items()},
            chunks_sent=self._chunks_sent,
            watchdog_trips=self._watchdog_trips,
            late_chunks=self._late_chunks,
        )

    def note_rejection(self, message: str) -> None:
        """Count a trajectory the node could not even convert (malformed message)."""
        self._rejected += 1
        self._last_rejection = message
