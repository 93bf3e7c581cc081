"""One insertion, open or closed loop, from observations to trajectories (ROS-free).

The node calls :meth:`InsertionController.start` once, then
:meth:`InsertionController.step` at its control rate with the latest joint
state and tip pose; each call returns the trajectory to publish (if any), the
feedback and, at the end, the outcome. Times are seconds on one clock (the
node passes ROS time minus the goal's epoch, so they stay small and exact).

Splice rule (what a consumer of the published trajectories must do): every
trajectory starts at its own ``t0_s`` (the message's ``header.stamp``) with its
first knot at time 0; it replaces whatever runs from ``t0_s`` on, and its first
knot equals the running trajectory's position and velocity at ``t0_s``. The
controller always stamps ``t0_s = now + splice_lead_s``, so the running
trajectory keeps going until the replacement takes over.

Closed loop
    Every ``replan_period_s`` the model error ``e = tip_measured -
    fk(q_measured)`` corrects the goal: the actuators are re-aimed at
    ``target - e``. The correction is spliced in as the running actuator
    trajectory plus ``delta * sigma(u)``, ``sigma = 3u^2 - 2u^3`` from the splice
    time to the planned end (at least ``min_correction_s``), so position and
    velocity are continuous, the strategy's path shape is kept, and it ends at
    rest. A tip pose older than ``stale_pose_timeout_s`` stops the rig (phase
    ``holding``); fresh poses resume, ``max_hold_s`` of holding aborts. The
    resumed motion keeps the goal's pace (it takes the time the plan had left
    when the hold began) and the hard end moves by the time held. A pose already
    stale when the goal starts (none since a tracker or tissue_sim restarted)
    holds the start itself: nothing moves until a fresh pose arrives, then the
    whole plan runs from there.
Open loop
    Plans once and runs (the thesis's pre-planning); the outcome reports the
    final tip error as measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError, MechanismError, NeedleError, UnreachableError
from ..trajectory import HermiteTrajectory, Trajectory, splice
from .plan import Planner, violation_text
from .play import ObservedPlay, carry, engaging_motor_angle
from ..actuation_validate import TrajectoryBounds
from .splicing import blend, shift, stop_trajectory
from .strategies import PlannedTrajectory, joint_hermite, joint_hermite_sized

__all__ = [
    "Phase",
    "ControllerConfig",
    "Observation",
    "Feedback",
    "Outcome",
    "Published",
    "StepOutput",
    "InsertionController",
    "without_past",
    "nearest_reachable",
    "validate_controller_config",
]

F64 = NDArray[np.float64]

MIN_KNOT_GAP_S = TrajectoryBounds().min_interval_s
"""No two points of a correction closer than this (s): the driver refuses them (its minimum interval)."""

PLAY_SAMPLE_S = 0.002
"""The plan's motor path is sampled this often (s) to carry the links through the play."""


class Phase(str, Enum):
    PLANNING = "planning"
    INSERTING = "inserting"
    CORRECTING = "correcting"
    HOLDING = "holding"
    DONE = "done"


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of one insertion (s, m).

    Attributes
    ----------
    closed_loop : bool
    replan_period_s : float
        Closed loop: the period of corrections. They fall due on a fixed grid
        (a correction computed late does not delay the next), so the rate asked
        for is the rate kept while corrections can be computed that fast.
    goal_tolerance_m : float
        Success: final tip within this distance of the target.
    stale_pose_timeout_s : float
        Closed loop: a tip pose older than this holds the rig.
    splice_lead_s : float
        A new trajectory starts this long after it is computed.
    max_hold_s : float
        Holding longer than this aborts.
    settle_timeout_s : float
        Time after the planned end allowed to reach the tolerance (or, open
        loop, for a measurement at rest to arrive).
    min_correction_s : float
        Shortest blend of a correction.
    correction_deadband_m : float
        Goal changes smaller than this are not re-published.
    finish_fraction : float
        Closed loop, after the plan's own end: corrections go on while the measured
        tip is off by more than this fraction of ``goal_tolerance_m``, and the goal
        reports success before its hard end only once the tip, at rest, is within it.
    compensate_backlash : bool
        Coupled rigs whose joint states show the links: the plan's tip is taken with the
        links where the joint state shows them, carried through the swim motor's play, and
        each correction ends the motor half the play beyond the links' goal, on the side it
        pushes from; the play is the one seen, its half capped at the profile's whole
        ``mechanism.backlash_rad`` (``needle_core.planning.play``). False: the rigid
        mechanism throughout.
    """

    closed_loop: bool
    replan_period_s: float = 0.2
    goal_tolerance_m: float = 5e-4
    stale_pose_timeout_s: float = 0.5
    splice_lead_s: float = 0.05
    max_hold_s: float = 2.0
    settle_timeout_s: float = 3.0
    min_correction_s: float = 0.3
    correction_deadband_m: float = 1e-6
    finish_fraction: float = 0.25
    compensate_backlash: bool = True


class Observation(NamedTuple):
    """The latest measurements at controller time ``t_s`` (None: none yet)."""

    t_s: float
    q: F64 | None = None
    q_t_s: float | None = None
    tip_xy_m: F64 | None = None
    tip_t_s: float | None = None
    tip_rx_s: float | None = None  # when the tip pose was received (this clock); None: not known


class Feedback(NamedTuple):
    tip_xy_m: F64
    heading_rad: float
    distance_m: float
    phase: Phase
    progress: float


class Outcome(NamedTuple):
    success: bool
    message: str
    final_tip_xy_m: F64
    error_m: float
    duration_s: float


class Published(NamedTuple):
    """A joint trajectory to publish: knot times relative to ``t0_s`` (controller time)."""

    t0_s: float
    joints: HermiteTrajectory
    reason: str


class StepOutput(NamedTuple):
    publish: Published | None
    feedback: Feedback
    outcome: Outcome | None


class InsertionController:
    """Runs one insertion; see the module docstring.

    Parameters
    ----------
    planner : Planner
    target_xy_m : ndarray, shape (2,)
    duration_s : float
        0 = the planner's default.
    strategy : str
        "" = the planner's default.
    config : ControllerConfig
    """

    def __init__(self, *, planner: Planner, target_xy_m: F64, duration_s: float, strategy: str,
                 config: ControllerConfig) -> None:
        self.planner = planner
        self.target = np.asarray(target_xy_m, dtype=np.float64)
        self.duration_s = float(duration_s)
        self.strategy = strategy
        self.config = config
        self.phase = Phase.PLANNING
        self._act: Trajectory | None = None
        self._goal_a: F64 | None = None
        self._aim = self.target.copy()
        self._t_start = 0.0
        self._t_begin = 0.0
        self._end_s = 0.0
        self._deadline_s = math.inf
        self._goal_end_s = math.inf  # the plan's own end: corrections past it only to reach the tolerance
        self._next_replan_s = -math.inf  # when the next correction falls due (s)
        self._corrected_from_s = -math.inf  # the stamp of the tip pose the last correction used
        self._hold_since: float | None = None
        self._left_at_hold_s = 0.0
        self._pending: PlannedTrajectory | None = None
        self._note = ""
        self._last: Published | None = None
        self._edge_hint: float | None = None  # where the last unreachable aim's line met the workspace's edge
        self._knots_hint: int | None = None  # sub-intervals the last correction's joint knots predicted
        prof = planner.profile
        backlash = prof.mechanism.backlash_rad if prof.coupled else 0.0
        # The swim motor's play the joint states show (None: not followed).
        self._play = ObservedPlay(max_half_rad=backlash, min_half_rad=2.0 * prof.swim.units_per_step) \
            if config.compensate_backlash and backlash > 0.0 else None
        self._step_rad = prof.swim.units_per_step if prof.coupled else 0.0
        # The last joint state's time (s), links (as a motor angle, rad) and their gap from the motor (rad).
        self._links: tuple[float, float, float] | None = None

    # ------------------------------------------------------------------ helpers

    def _tip(self, obs: Observation) -> tuple[F64, float, str]:
        """Best tip estimate: measured pose, else FK of the joint state, else the plan."""
        if obs.tip_xy_m is not None:
            q = obs.q if obs.q is not None else self._planned_q(obs.t_s)
            return np.asarray(obs.tip_xy_m), float(np.sum(q[1:])), "measured"
        q = obs.q if obs.q is not None else self._planned_q(obs.t_s)
        return self.planner.tip_xy(q), float(np.sum(q[1:])), "fk" if obs.q is not None else "planned"

    def _planned_q(self, t_s: float) -> F64:
        if self._act is None:
            return self.planner.home_q()
        s = self._act.sample(t_s)
        q, _ = self.planner.actuation.to_joints(s.q[None, :], s.qd[None, :])
        return np.asarray(q[0], dtype=np.float64)

    def _feedback(self, obs: Observation) -> Feedback:
        tip, heading, _ = self._tip(obs)
        span = max(self._end_s - self._t_begin, 1e-9)
        prog = 1.0 if self.phase == Phase.DONE else min(max((obs.t_s - self._t_begin) / span, 0.0), 0.99)
        return Feedback(tip, heading, float(np.hypot(*(tip - self.target))), self.phase, prog)

    def _finish(self, obs: Observation, success: bool, message: str, publish: Published | None = None) -> StepOutput:
        tip, _, _ = self._tip(obs)
        self.phase = Phase.DONE
        err = float(np.hypot(*(tip - self.target)))
        out = Outcome(success, message, tip, err, obs.t_s - self._t_start)
        return StepOutput(publish, self._feedback(obs), out)

    def _publish(self, new_act: Trajectory, *, t_s: float, t_end_s: float, reason: str,
                 joints: HermiteTrajectory | None = None) -> Published:
        """Publish ``new_act`` from ``t_s``; ``joints``: its ``joint_hermite`` on [t_s, t_end_s], if already built."""
        if joints is None:
            joints = joint_hermite(self.planner.actuation, new_act, t0_s=t_s, tf_s=t_end_s)
        if self._last is not None:
            # Start exactly where the consumer's rebuild of the running trajectory is (it differs
            # from the exact mechanism map by < HERMITE_TOL in position, a little more in velocity).
            run = self._last.joints.sample(t_s - self._last.t0_s)
            joints = joints.with_first_knot(run.q, run.qd)
        if self._act is None:
            self._act = new_act
        else:
            # The plan is sampled in the past only as far back as a tip pose can be and still be
            # used (stale_pose_timeout_s): older knots go, so a correction's cost does not grow
            # with the corrections before it.
            self._act = without_past(splice(self._act, new_act, t_splice_s=t_s),
                                     before_s=t_s - self.config.stale_pose_timeout_s - PAST_MARGIN_S)
        self._end_s = t_end_s
        self._last = Published(t_s, joints, reason)
        return self._last

    def _stale(self, obs: Observation) -> float | None:
        """Age of the tip pose when it is stale (closed loop), else None."""
        if not self.config.closed_loop:
            return None
        ref = obs.tip_t_s if obs.tip_t_s is not None else self._t_start
        age = obs.t_s - ref
        return age if age > self.config.stale_pose_timeout_s else None

    def _aim_point(self, obs: Observation) -> F64:
        """The target moved against the error of the measured tip from the plan.

        The error is taken against the tip the running plan puts there at the
        measurement's own time, not against forward kinematics of the measured
        joints: the plan's tip is what the commands were meant to achieve, so the
        error holds everything between command and tip (the mechanism's
        backlash, lost steps, the tissue's deflection of the links, a tracker's
        bias), and the correction, measured against the corrected plan, settles.
        """
        if obs.tip_xy_m is None or obs.q is None:
            return self._aim
        t_meas = obs.tip_t_s if obs.tip_t_s is not None else obs.t_s
        model_error = np.asarray(obs.tip_xy_m) - self.planner.tip_xy(self._plan_q_through_play(t_meas, obs))
        return self.target - model_error

    def _motor_at(self, t_s: F64) -> F64:
        """The running plan's swim-motor angles (rad) at the times ``t_s`` (N,)."""
        assert self._act is not None
        return np.asarray(self._act.sample(t_s).q, dtype=np.float64).reshape(-1, 2)[:, 1]

    def _links_at(self, t_s: float) -> float | None:
        """The links (as a motor angle) at ``t_s``: the last joint state's, carried along the
        plan's motor path through the play seen; None when no play is seen."""
        half = self._half_play_rad()
        if half == 0.0 or self._links is None or self._act is None:
            return None  # no play seen: the rigid mechanism
        t_q, links, _ = self._links
        if t_s <= t_q:
            return links
        n = max(1, math.ceil((t_s - t_q) / PLAY_SAMPLE_S))
        return carry(links, self._motor_at(np.linspace(t_q, t_s, n + 1)[1:]), half)

    def _half_play_rad(self) -> float:
        """The half-play to carry the links with: the largest seen (capped at the profile's whole
        play), or the last joint state's gap if larger (a play beyond the cap is not cut short)."""
        if self._play is None or self._links is None:
            return 0.0
        half = self._play.half_rad
        return max(half, self._links[2]) if half > 0.0 else 0.0

    def _observe_links(self, obs: Observation) -> None:
        """Take the links' angle from the joint state (the play's followed only if it shows one)."""
        if self._play is None or obs.q is None or self._act is None:
            return
        t_q = obs.q_t_s if obs.q_t_s is not None else obs.t_s
        if self._links is not None and t_q <= self._links[0]:
            return
        try:
            links = float(self.planner.actuation.from_joints(obs.q)[1])
        except MechanismError:
            return
        motor = float(self._motor_at(np.array([t_q]))[0])
        self._play.observe(motor_rad=motor, links_rad=links)
        self._links = (t_q, links, abs(motor - links))

    def _plan_q_through_play(self, t_s: float, obs: Observation) -> F64:
        """The plan's joints at ``t_s``: its stage, and the links where the joint state shows
        them carried along its motor path (the rigid mechanism where no play is followed)."""
        self._observe_links(obs)
        links = self._links_at(t_s)
        if links is None or self._act is None:
            return self._planned_q(t_s)
        stage = float(self._act.sample(t_s).q[0])
        q, _ = self.planner.actuation.to_joints(np.array([[stage, links]]), np.zeros((1, 2)))
        return np.asarray(q[0], dtype=np.float64)

    def _engaged(self, goal: F64, ts: float) -> F64:
        """The actuator goal whose motor angle leaves the links at ``goal``'s through the play,
        judged from where the running plan puts the motor and the links at the splice ``ts``."""
        links = self._links_at(ts)
        half = self._half_play_rad()
        if links is None:
            return goal
        motor = float(self._motor_at(np.array([ts]))[0])
        m = engaging_motor_angle(float(goal[1]), motor_rad=motor, output_rad=links, half_rad=half,
                                 reverse_deadband_rad=self._step_rad)
        lim = self.planner.actuation.limits
        return np.array([goal[0], min(max(m, lim.position_min[1]), lim.position_max[1])])

    def _unchanged(self, aim: F64, goal: F64, ts: float) -> bool:
        """Nothing to correct: the aim moved less than ``correction_deadband_m`` and the motor
        need not end elsewhere for the play (by half a step or more) to reach the links' ``goal``."""
        if float(np.hypot(*(aim - self._aim))) >= self.config.correction_deadband_m:
            return False
        if self._play is None or self._act is None:
            return True
        end = float(self._act.sample(self._act.tf_s).q[1])
        return abs(float(self._engaged(goal, ts)[1]) - end) < 0.5 * self._step_rad

    def _retarget(self, obs: Observation, *, force: bool) -> Published | None:
        """Blend toward the actuators of the corrected aim point; None when nothing changes."""
        assert self._act is not None and self._goal_a is not None
        aim = self._aim_point(obs)
        ts = obs.t_s + self.config.splice_lead_s
        if not force and self._unchanged(aim, self._goal_a, ts):
            return None
        act = self.planner.actuation
        bounds = act.height_bounds_m()
        try:
            if bounds is not None and not bounds[0] <= float(aim[1]) <= bounds[1]:
                # No solve: it would fail, and a failed solve runs the full solver.
                raise UnreachableError(f"its height {aim[1]:.6g} m is beyond the tip heights "
                                       f"{bounds[0]:.6g}..{bounds[1]:.6g} m")
            goal = act.ik(aim, seed=self._goal_a)
            self._edge_hint = None
        except UnreachableError as exc:
            # Aim as far toward it as the workspace allows: the target itself is reachable (the
            # goal was planned to it), so the error left is only the part beyond the workspace.
            seed = self._goal_a
            found = nearest_reachable(lambda xy: act.ik(xy, seed=seed), self.target, aim,
                                      height_bounds_m=bounds, hint=self._edge_hint)
            self._note = f"corrected aim ({aim[0]:.6g}, {aim[1]:.6g}) m unreachable: {exc}"
            if found is None:
                self._edge_hint = None
                return None
            way = float(np.hypot(*(aim - self.target)))
            self._edge_hint = float(np.hypot(*(found[0] - self.target))) / way if way > 0.0 else None
            aim, goal = found
            self._note += f"; aiming at ({aim[0]:.6g}, {aim[1]:.6g}) m, the nearest reachable point toward it"
            if not force and self._unchanged(aim, goal, ts):
                return None
        # Forced (resuming after a hold): the rest takes the time the plan had left at the hold.
        rest_s = self._left_at_hold_s if force else 0.0
        te = max(self._end_s, ts + self.config.min_correction_s, ts + rest_s)
        delta = self._engaged(goal, ts) - np.asarray(self._act.sample(max(te, self._act.tf_s)).q)
        for _ in range(8):
            new = blend(self._act, t_splice_s=ts, t_end_s=te, delta=delta, min_gap_s=MIN_KNOT_GAP_S)
            # Sized as the previous correction's knots predicted: the first subdivision then
            # usually holds (it took a second pass in 9 of 10 corrections without).
            joints, self._knots_hint = joint_hermite_sized(self.planner.actuation, new, t0_s=ts, tf_s=new.tf_s,
                                                           n_hint=self._knots_hint)
            viol = self.planner.violations(joints, new, t0_s=ts)
            if not viol:
                break
            if any(v.kind == "position" for v in viol):
                self._note = violation_text(viol, prefix="correction blocked: ")
                return None
            ratio = max(abs(v.value / v.limit) if v.kind == "velocity" else math.sqrt(abs(v.value / v.limit)) for v in viol)
            te = ts + (te - ts) * ratio * 1.05
        else:
            self._note = violation_text(viol, prefix="correction blocked: ")
            return None
        self._aim, self._goal_a = aim, goal
        self._note = ""
        return self._publish(new, t_s=ts, t_end_s=new.tf_s, reason="correction", joints=joints)

    # ------------------------------------------------------------------ API

    def start(self, obs: Observation) -> StepOutput:
        """Plan from the observed joint state (home if none) and publish the first trajectory."""
        self._t_start = obs.t_s
        try:
            a0 = self.planner.start_actuators(obs.q)
            strategy = self.strategy or self.planner.config.default_strategy
            planned = self.planner.plan_from(a0=a0, target_xy_m=self.target, duration_s=self.duration_s, strategy=strategy)
        except NeedleError as exc:
            self._end_s = obs.t_s
            return self._finish(obs, False, str(exc))
        if self._stale(obs) is not None:
            # No fresh tip pose to close the loop with: hold the start, nothing moves yet.
            self._pending = planned
            self.phase = Phase.HOLDING
            self._hold_since = obs.t_s
            return StepOutput(None, self._feedback(obs), None)
        return self._begin(planned, obs)

    def _begin(self, planned: PlannedTrajectory, obs: Observation) -> StepOutput:
        """Publish the plan from ``obs.t_s`` (plus the splice lead)."""
        t0 = obs.t_s + self.config.splice_lead_s
        self._t_begin = t0
        # A hard end: corrections move the plan's end, but never past this (the
        # planned duration, then settle_timeout_s, then as long again to correct).
        self._deadline_s = t0 + 2.0 * planned.duration_s + self.config.settle_timeout_s
        self._goal_end_s = t0 + planned.duration_s
        self._goal_a = np.asarray(planned.actuator.sample(planned.duration_s).q)
        pub = self._publish(shift(planned.actuator, t0), t_s=t0, t_end_s=t0 + planned.duration_s, reason="plan")
        self._next_replan_s = obs.t_s + self.config.replan_period_s
        self.phase = Phase.INSERTING
        return StepOutput(pub, self._feedback(obs), None)

    @property
    def planned_end_s(self) -> float:
        """When the running plan ends (s, the observations' clock); corrections move it."""
        return self._end_s

    def correction_due(self, t_s: float) -> bool:
        """Closed loop and running: a step at ``t_s`` would compute a correction.

        A node that steps on every tip pose (so a correction follows the pose
        it is computed from at once) asks this first and skips the rest.
        """
        return (self.config.closed_loop and self.phase in (Phase.INSERTING, Phase.CORRECTING)
                and t_s >= self._next_replan_s)

    def _finish_error_m(self) -> float:
        return self.config.finish_fraction * self.config.goal_tolerance_m

    def _may_correct(self, obs: Observation) -> bool:
        """Corrections run until the plan's own end; after it, only while the tip is off by more
        than ``finish_fraction`` of ``goal_tolerance_m``.

        A correction needs at least ``min_correction_s`` from its splice, so near the end each
        one moves the plan's end later. Without a bound they chased it: the aim moves by more
        than the deadband at every correction while the tissue deflects the needle, so every
        closed-loop goal ran to its hard end (a 4 s insertion reported after 12 s).
        """
        if self.phase == Phase.INSERTING and obs.t_s < self._goal_end_s:
            return True
        tip, _, _ = self._tip(obs)
        return float(np.hypot(*(tip - self.target))) > self._finish_error_m()

    def _new_pose(self, obs: Observation) -> bool:
        """The tip pose is not one a correction was computed from before.

        The same pose gives the same aim: re-planning from it spends the planner's and the
        driver's time on nothing (with ``correction_deadband_m`` 0 it was published again, as
        a correction whose latency is the pose's age). A due correction waits for the next
        pose and is computed when it comes; a pose that stops coming is the stale-pose
        rule's. An observation without a tip stamp counts as new.
        """
        return obs.tip_t_s is None or obs.tip_t_s > self._corrected_from_s

    def _newer_pose_coming(self, obs: Observation) -> bool:
        """A due correction waits for the next pose: this one came before it fell due, less than
        a period ago.

        A node that also steps on every tip pose computes a due correction when the next pose
        comes, within a period when the poses come at least at the control rate. Computed
        now, it would start from a pose up to a pose interval old: 250 Hz poses for a 5 ms
        period aged 0-4 ms at the tick, and that age was in every correction's latency. A
        pose that came a period ago or more (slower poses, a gap) is corrected from at the
        tick. An observation without a reception time never waits.
        """
        rx = obs.tip_rx_s
        return rx is not None and rx < self._next_replan_s and obs.t_s - rx < self.config.replan_period_s

    def _replan_taken(self, t_s: float) -> None:
        """A correction is computed at ``t_s``: the next falls due one period after this one fell due.

        A fixed grid, as a controller manager's update loop keeps: counting the period from
        the moment a correction is computed would lose, at every correction, the time from
        its due instant to the pose that arrived after it (up to a pose interval, plus the
        wait for the CPU), so 200 Hz asked of 500 Hz poses ran at most at 167 Hz. Poses come
        unevenly: one that arrives after the next grid instant keeps the grid (the next pose
        then corrects at once; a period never holds more than two corrections). Restarting
        there instead lost a period at every long gap: 250 Hz poses, every other one 2 ms
        late, kept 125 of 200 corrections a second. Fallen more than a period behind (a
        stall), the grid restarts half a period from now: no burst to catch up.
        """
        period = self.config.replan_period_s
        nxt = self._next_replan_s + period
        self._next_replan_s = nxt if nxt > t_s - period else t_s + period / 2

    def step(self, obs: Observation) -> StepOutput:
        """Advance one control tick."""
        if self.phase == Phase.DONE or (self._act is None and self._pending is None):
            return self._finish(obs, False, "step after done")
        cfg = self.config
        age = self._stale(obs)
        if age is not None:
            if self.phase != Phase.HOLDING:
                assert self._act is not None  # a held start (no plan running) is HOLDING already
                self.phase = Phase.HOLDING
                self._hold_since = obs.t_s
                self._left_at_hold_s = max(self._end_s - obs.t_s, 0.0)
                ts = obs.t_s + cfg.splice_lead_s
                stop = stop_trajectory(self.planner, self._act, t_s=ts)
                held = self._publish(stop, t_s=ts, t_end_s=stop.tf_s, reason="hold: stale tip pose")
                return StepOutput(held, self._feedback(obs), None)
            assert self._hold_since is not None
            if obs.t_s - self._hold_since > cfg.max_hold_s:
                where = "; nothing moved (no fresh pose since the goal started)" if self._pending is not None else ""
                return self._finish(obs, False, (
                    f"tip pose stale: {age:.3g} s old (stale_pose_timeout_s {cfg.stale_pose_timeout_s:g} s); "
                    f"held {obs.t_s - self._hold_since:.3g} s, exceeding max_hold_s {cfg.max_hold_s:g} s{where}"))
            return StepOutput(None, self._feedback(obs), None)
        if self.phase == Phase.HOLDING:
            assert self._hold_since is not None
            held_s, self._hold_since = obs.t_s - self._hold_since, None
            if self._pending is not None:
                planned, self._pending = self._pending, None
                return self._begin(planned, obs)
            self._deadline_s += held_s  # the hold is not the plan's time
            self._goal_end_s += held_s
            self.phase = Phase.INSERTING
            resumed = self._retarget(obs, force=True)
            self._next_replan_s = obs.t_s + cfg.replan_period_s
            if obs.tip_t_s is not None:
                self._corrected_from_s = obs.tip_t_s
            return StepOutput(resumed, self._feedback(obs), None)
        pub: Published | None = None
        if cfg.closed_loop and obs.t_s >= self._next_replan_s and self._new_pose(obs) \
                and not self._newer_pose_coming(obs) and self._may_correct(obs):
            self._replan_taken(obs.t_s)
            if obs.tip_t_s is not None:
                self._corrected_from_s = obs.tip_t_s
            pub = self._retarget(obs, force=False)
        if obs.t_s >= self._deadline_s:
            return self._at_end(obs, force_late=True)
        if obs.t_s >= self._end_s and pub is None:
            return self._at_end(obs)
        return StepOutput(pub, self._feedback(obs), None)

    def _at_end(self, obs: Observation, *, force_late: bool = False) -> StepOutput:
        cfg = self.config
        meas_t = obs.tip_t_s if obs.tip_t_s is not None else obs.q_t_s
        settled = meas_t is not None and meas_t >= self._end_s
        late = force_late or obs.t_s - self._end_s > cfg.settle_timeout_s
        if not settled and not late:
            return StepOutput(None, self._feedback(obs), None)
        tip, _, source = self._tip(obs)
        err = float(np.hypot(*(tip - self.target)))
        loop = "closed loop" if cfg.closed_loop else "open loop"
        if cfg.closed_loop and not late and err > self._finish_error_m():
            # At rest but not yet as close as corrections get it: correct from rest, until the hard end.
            self.phase = Phase.CORRECTING
            return StepOutput(None, self._feedback(obs), None)
        if err <= cfg.goal_tolerance_m:
            return self._finish(obs, True, f"{loop}: reached the target, tip error {err:.3g} m ({source}) "
                                           f"within goal_tolerance_m {cfg.goal_tolerance_m:g} m")
        note = f"; {self._note}" if self._note else ""
        return self._finish(obs, False, f"{loop}: tip error {err:.3g} m ({source}) exceeds goal_tolerance_m "
                                        f"{cfg.goal_tolerance_m:g} m by {err - cfg.goal_tolerance_m:.3g} m{note}")

    def cancel(self, obs: Observation) -> StepOutput:
        """Stop to rest within the limits; the outcome says cancelled."""
        return self.abort(obs, "cancelled")

    def abort(self, obs: Observation, message: str) -> StepOutput:
        """Publish a stop trajectory (if anything runs) and finish with ``message``."""
        pub: Published | None = None
        if self._act is not None and self.phase != Phase.DONE:
            ts = obs.t_s + self.config.splice_lead_s
            stop = stop_trajectory(self.planner, self._act, t_s=ts)
            pub = self._publish(stop, t_s=ts, t_end_s=stop.tf_s, reason=message)
        return self._finish(obs, False, message, pub)


def nearest_reachable(ik: Callable[[F64], F64], reachable_xy_m: F64, aim_xy_m: F64, *,
                      halvings: int = 10, height_bounds_m: tuple[float, float] | None = None,
                      hint: float | None = None) -> tuple[F64, F64] | None:
    """The point furthest along the line ``reachable_xy_m -> aim_xy_m`` that ``ik`` reaches, and its solution.

    Bisection on the fraction of the way, to within ``2**-halvings`` of the line's
    length short of the workspace's edge. None if ``ik`` reaches no point of the line,
    ``reachable_xy_m`` included (solved only when nothing further is reached). A point
    whose height lies outside ``height_bounds_m`` (the actuation's ``height_bounds_m()``)
    counts as unreachable without calling ``ik``: the same answer, as a failed solve runs
    the full solver (in a closed loop aiming past the workspace's edge, 11 solves took
    about 5 ms a correction). ``hint``, the fraction the previous search found (a closed
    loop's aims move little from one correction to the next), brackets the edge first
    within ``2**-(halvings // 2)`` of it: two solves, then half the halvings, for the same
    precision. A bracket the edge has left falls back to bisecting what remains.
    """
    def solve(p: F64) -> F64:
        if height_bounds_m is not None and not height_bounds_m[0] <= float(p[1]) <= height_bounds_m[1]:
            raise UnreachableError(f"({p[0]:.6g}, {p[1]:.6g}) m is beyond the tip heights "
                                   f"{height_bounds_m[0]:.6g}..{height_bounds_m[1]:.6g} m")
        return ik(p)

    start, aim = np.asarray(reachable_xy_m, dtype=np.float64), np.asarray(aim_xy_m, dtype=np.float64)

    def reach(f: float) -> F64 | None:
        try:
            return solve(start + f * (aim - start))
        except UnreachableError:
            return None

    lo, hi = 0.0, 1.0
    best: tuple[float, F64] | None = None
    if hint is not None and 0.0 < hint < 1.0:
        step = 2.0 ** -(halvings // 2)
        q = reach(hint)
        if q is not None:
            best, lo = (hint, q), hint
            up = min(hint + step, 1.0)
            q = reach(up)
            if q is None:
                hi = up
            else:
                best, lo = (up, q), up
        else:
            hi = hint
            down = hint - step
            q = reach(down) if down > 0.0 else None
            if q is not None:
                best, lo = (down, q), down
            elif down > 0.0:
                hi = down
    tol = 2.0 ** -halvings * (1.0 + 1e-9)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        q = reach(mid)
        if q is None:
            hi = mid
        else:
            best, lo = (mid, q), mid
    if best is None:
        q = reach(0.0)
        return None if q is None else (start, q)
    return start + best[0] * (aim - start), best[1]


PAST_MARGIN_S = 1.0
"""The plan keeps this long (s) beyond the oldest usable tip pose."""


def without_past(traj: HermiteTrajectory, *, before_s: float) -> HermiteTrajectory:
    """``traj`` without the knots it needs for no time at or after ``before_s``.

    The segment holding ``before_s`` is kept whole, so at every time from
    ``before_s`` on the result equals ``traj`` exactly (a Hermite segment
    depends only on its two knots); before it, it holds its first knot.
    """
    k = int(np.searchsorted(traj.knot_t_s, before_s, side="right")) - 1
    if k <= 0 or k >= traj.knot_t_s.shape[0] - 1:
        return traj
    return traj.knots_from(k)


def validate_controller_config(cfg: ControllerConfig) -> None:
    """InputError naming the first out-of-range field."""
    for name in ("replan_period_s", "goal_tolerance_m", "stale_pose_timeout_s", "max_hold_s", "settle_timeout_s",
                 "min_correction_s"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v > 0.0):
            raise InputError(name, v, "must be finite and > 0")
    if not (math.isfinite(cfg.finish_fraction) and 0.0 < cfg.finish_fraction <= 1.0):
        raise InputError("finish_fraction", cfg.finish_fraction, "must be > 0 and <= 1")
    if not (math.isfinite(cfg.correction_deadband_m) and cfg.correction_deadband_m >= 0.0):
        raise InputError("correction_deadband_m", cfg.correction_deadband_m, "must be finite and >= 0 m")
    if not (math.isfinite(cfg.splice_lead_s) and cfg.splice_lead_s >= 0.0):
        raise InputError("splice_lead_s", cfg.splice_lead_s, "must be finite and >= 0 s")
