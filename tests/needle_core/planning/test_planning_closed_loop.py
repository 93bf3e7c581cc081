"""The ROS-free insertion controller against an ideal rig (tests/needle_core/planning/planning_rig_sim.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planning_rig_sim import IdealRig

from needle_core.planning import Planner, PlannerConfig
from needle_core.planning.closed_loop import ControllerConfig, InsertionController, Phase
from needle_core.planning.splicing import blend, stop_trajectory
from needle_core.trajectory import check_limits, rest_to_rest

PROTO = Planner(config=PlannerConfig(profile="prototype"))
TARGET = np.array([0.21, 0.0015])
DT = 0.02


def run(closed: bool, *, offset=(0.0, 0.001), dropout=None, cancel_at=None, t_max=15.0, **cfg):
    rig = IdealRig(PROTO.profile.geometry.lengths_m, PROTO.home_q(), offset_m=offset)
    rig.tip_dropout_after_s = dropout
    ctrl = InsertionController(planner=PROTO, target_xy_m=TARGET, duration_s=2.0, strategy="",
                               config=ControllerConfig(closed_loop=closed, **cfg))
    t = 0.0
    outs = [ctrl.start(rig.observe(t))]
    rig.accept(outs[-1].publish)
    while outs[-1].outcome is None and t < t_max:
        t = round(t + DT, 10)
        outs.append(ctrl.cancel(rig.observe(t)) if cancel_at is not None and t >= cancel_at else ctrl.step(rig.observe(t)))
        rig.accept(outs[-1].publish)
    return rig, outs, t


def check_published(rig: IdealRig) -> None:
    """Every trajectory within limits; each replacement continuous in q and qd at its start."""
    lim, names = PROTO.profile.limits, PROTO.profile.joint_names
    for prev, cur in zip(rig.running, rig.running[1:]):
        s_old = prev.joints.sample(cur.t0_s - prev.t0_s)
        np.testing.assert_allclose(cur.joints.knot_q[0], s_old.q, atol=1e-12)
        np.testing.assert_allclose(cur.joints.knot_qd[0], s_old.qd, atol=1e-12)
    for p in rig.running:
        assert check_limits(p.joints, limits=lim, names=names) == []


def test_open_loop_is_off_by_the_offset() -> None:
    rig, outs, t = run(False)
    o = outs[-1].outcome
    assert o is not None and not o.success
    assert len(rig.running) == 1
    assert o.error_m == pytest.approx(0.001, abs=1e-9)  # FK lands on the target; the true tip is 1 mm off
    assert "open loop: tip error 0.001 m" in o.message


def test_closed_loop_corrects_the_offset() -> None:
    rig, outs, t = run(True)
    o = outs[-1].outcome
    assert o is not None and o.success, o.message
    true_tip = rig.true_tip(t)
    assert math.hypot(*(true_tip - TARGET)) < 1e-6
    assert len(rig.running) >= 2
    check_published(rig)
    phases = [x.feedback.phase for x in outs]
    assert phases[0] == Phase.INSERTING and phases[-1] == Phase.DONE
    prog = [x.feedback.progress for x in outs]
    assert all(b >= a for a, b in zip(prog, prog[1:])) and prog[-1] == 1.0


def test_stale_pose_holds_then_aborts() -> None:
    rig, outs, t = run(True, dropout=0.5, stale_pose_timeout_s=0.2, max_hold_s=0.6)
    phases = [x.feedback.phase for x in outs]
    assert Phase.HOLDING in phases
    o = outs[-1].outcome
    assert not o.success and "tip pose stale" in o.message and "max_hold_s 0.6 s" in o.message
    check_published(rig)
    stop = rig.running[-1]
    np.testing.assert_allclose(stop.joints.knot_qd[-1], 0.0, atol=1e-12)
    # aborted within the bounded hold: dropout + timeout + hold + a tick or two
    assert t <= 0.5 + 0.2 + 0.6 + 3 * DT + 1e-9


def test_pose_returning_resumes_and_reaches_target() -> None:
    rig = IdealRig(PROTO.profile.geometry.lengths_m, PROTO.home_q(), offset_m=(0.0, 0.001))
    ctrl = InsertionController(planner=PROTO, target_xy_m=TARGET, duration_s=2.0, strategy="",
                               config=ControllerConfig(closed_loop=True, stale_pose_timeout_s=0.2, max_hold_s=5.0))
    t = 0.0
    out = ctrl.start(rig.observe(t))
    rig.accept(out.publish)
    seen = set()
    while out.outcome is None and t < 20.0:
        t = round(t + DT, 10)
        rig.tip_dropout_after_s = 0.6 if t < 1.5 else None
        out = ctrl.step(rig.observe(t))
        rig.accept(out.publish)
        seen.add(out.feedback.phase)
    assert Phase.HOLDING in seen and out.outcome.success, out.outcome.message
    assert math.hypot(*(rig.true_tip(t) - TARGET)) < 1e-6
    check_published(rig)


def test_cancel_stops_at_rest_within_limits() -> None:
    rig, outs, t = run(True, cancel_at=0.8)
    o = outs[-1].outcome
    assert o.message == "cancelled" and not o.success
    check_published(rig)
    stop = rig.running[-1]
    assert stop.t0_s == pytest.approx(0.8 + ControllerConfig(closed_loop=True).splice_lead_s)
    np.testing.assert_allclose(stop.joints.knot_qd[-1], 0.0, atol=1e-12)
    assert abs(stop.joints.knot_qd[0, 0]) > 1e-4  # it was moving when cancelled


def test_blend_is_old_plus_smoothstep_delta() -> None:
    old = rest_to_rest(q0=[0.0, 0.0], qf=[0.02, 0.5], tf_s=2.0)
    delta = np.array([0.001, -0.05])
    b = blend(old, t_splice_s=0.7, t_end_s=2.5, delta=delta)
    t = np.linspace(0.7, 3.0, 401)
    u = np.clip((t - 0.7) / 1.8, 0.0, 1.0)
    want = old.sample(t).q + (u * u * (3 - 2 * u))[:, None] * delta
    np.testing.assert_allclose(b.sample(t).q, want, atol=1e-15)
    np.testing.assert_allclose(b.knot_qd[0], old.sample(0.7).qd, atol=1e-15)


def test_a_blend_leaves_no_interval_shorter_than_the_drivers_minimum() -> None:
    # Soak insertion #42 (this round): a correction spliced 0.34 ms from a knot of the running
    # plan had two points 0.34 ms apart, and the driver refused it (minimum interval 1 ms).
    from needle_core.trajectory import HermiteTrajectory

    rr = rest_to_rest(q0=[0.0, 0.0], qf=[0.02, 0.5], tf_s=2.0)
    t_old = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    old = HermiteTrajectory(t_old, rr.sample(t_old).q, rr.sample(t_old).qd)
    delta = np.array([0.001, -0.05])
    ts, te = 1.0 - 4e-4, 2.0 - 5e-4  # 0.4 ms before a breakpoint; ending 0.5 ms before the plan does
    assert np.min(np.diff(blend(old, t_splice_s=ts, t_end_s=te, delta=delta).knot_t_s)) < 1e-3  # the old cut
    b = blend(old, t_splice_s=ts, t_end_s=te, delta=delta, min_gap_s=1e-3)
    assert np.min(np.diff(b.knot_t_s)) >= 1e-3 and b.knot_t_s[0] == ts and b.knot_t_s[-1] == 2.0
    # The blend ends with the plan (te moved to 2.0): at the knots exactly old + smoothstep * delta,
    # between them within a nanometre / nanoradian (the dropped breakpoint at 1.0 s).
    u = np.clip((b.knot_t_s - ts) / (2.0 - ts), 0.0, 1.0)
    want = old.sample(b.knot_t_s).q + (u * u * (3 - 2 * u))[:, None] * delta
    np.testing.assert_allclose(b.knot_q, want, atol=1e-15)
    t = np.linspace(ts, 2.0, 2001)
    u = np.clip((t - ts) / (2.0 - ts), 0.0, 1.0)
    np.testing.assert_allclose(b.sample(t).q, old.sample(t).q + (u * u * (3 - 2 * u))[:, None] * delta, atol=1e-9)


@pytest.mark.parametrize("t_stop", [0.5, 2.0, 3.2, 3.7])
def test_stop_near_the_stroke_end_stays_within_limits(t_stop: float) -> None:
    from needle_core.planning.strategies import joint_hermite

    # Eq 3.7 to the end of the stroke in 3.8 s: peak speed 1.5 * 0.05 / 3.8 = 0.0197 m/s (limit 0.02)
    act = rest_to_rest(q0=[0.0, 0.0], qf=[0.05, 0.3], tf_s=3.8)
    stop = stop_trajectory(PROTO, act, t_s=t_stop)
    joints = joint_hermite(PROTO.actuation, stop, t0_s=t_stop, tf_s=stop.tf_s)
    assert check_limits(joints, limits=PROTO.profile.limits, names=PROTO.profile.joint_names) == []
    np.testing.assert_allclose(joints.knot_qd[-1], 0.0, atol=1e-15)
    np.testing.assert_allclose(stop.knot_q[0], act.sample(t_stop).q, atol=1e-15)


def test_without_past_keeps_the_plan_exact_from_the_cut_on() -> None:
    from needle_core.planning.closed_loop import without_past
    from needle_core.trajectory import HermiteTrajectory

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.01, 0.2, 60))
    traj = HermiteTrajectory(t, rng.normal(size=(60, 3)), rng.normal(size=(60, 3)))
    cut = float(t[20] + 0.3 * (t[21] - t[20]))
    short = without_past(traj, before_s=cut)
    assert short.knot_t_s[0] == t[20] and short.knot_t_s.shape[0] == 40  # the segment holding the cut stays
    probe = np.linspace(cut, t[-1], 500)
    a, b = traj.sample(probe), short.sample(probe)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.qd, b.qd)
    # before the first knot nothing goes; within the last segment, that segment stays
    assert without_past(traj, before_s=t[0] - 1.0) is traj
    assert without_past(traj, before_s=t[-1] - 1e-6).knot_t_s.tolist() == t[-2:].tolist()


def test_nearest_reachable_stops_at_the_workspace_edge() -> None:
    from needle_core.errors import UnreachableError
    from needle_core.planning.closed_loop import nearest_reachable

    def ik(xy: np.ndarray) -> np.ndarray:  # a workspace |y| <= 1
        if abs(xy[1]) > 1.0:
            raise UnreachableError(f"y {xy[1]} beyond 1")
        return xy * 2.0

    found = nearest_reachable(ik, np.array([0.0, 0.0]), np.array([0.0, 2.0]), halvings=10)
    assert found is not None
    p, a = found
    assert 1.0 - 2.0 / 2**10 <= p[1] <= 1.0 and p[0] == 0.0
    np.testing.assert_array_equal(a, 2.0 * p)
    assert nearest_reachable(ik, np.array([0.0, 1.5]), np.array([0.0, 2.0])) is None


def test_an_unreachable_corrected_aim_is_aimed_at_as_far_as_the_workspace_allows() -> None:
    from needle_core.planning import Planner, PlannerConfig
    from needle_core.planning.closed_loop import nearest_reachable

    planner = Planner(config=PlannerConfig(profile="prototype"))
    ik = planner.actuation.ik
    found = nearest_reachable(lambda xy: ik(xy), np.array([0.235, 0.002]), np.array([0.235, 0.0035]))
    assert found is not None
    p, a = found
    # on the workspace's edge (tip height reach 2.9 mm at this depth) to within 1.5 mm / 2**10
    assert 0.0029 - 1.6e-6 < p[1] < 0.0029
    np.testing.assert_allclose(planner.tip_xy(planner.actuation.to_joints(a[None, :], np.zeros((1, 2)))[0][0]), p,
                               atol=1e-9)


def test_the_height_bounds_give_the_same_edge_with_fewer_solves() -> None:
    from needle_core.errors import UnreachableError
    from needle_core.planning import Planner, PlannerConfig
    from needle_core.planning.closed_loop import nearest_reachable

    planner = Planner(config=PlannerConfig(profile="prototype"))
    act = planner.actuation
    bounds = act.height_bounds_m()
    assert bounds is not None and bounds[0] < -0.00289 and bounds[1] > 0.00289  # reach about 2.9 mm sideways
    calls = {"plain": 0, "bounded": 0}

    def counted(kind: str):
        def ik(xy: np.ndarray) -> np.ndarray:
            calls[kind] += 1
            return act.ik(xy)
        return ik

    for aim in (np.array([0.235, 0.0035]), np.array([0.21, -0.004]), np.array([0.24, 0.0031])):
        start = np.array([0.235, 0.002 * np.sign(aim[1])])
        plain = nearest_reachable(counted("plain"), start, aim)
        bounded = nearest_reachable(counted("bounded"), start, aim, height_bounds_m=bounds)
        assert plain is not None and bounded is not None
        np.testing.assert_array_equal(plain[0], bounded[0])
        np.testing.assert_array_equal(plain[1], bounded[1])
    assert calls["bounded"] < calls["plain"]
    # The bounds are safe: the full solver finds no solution beyond them, at any depth.
    for x in (0.2, 0.22, 0.24):
        for y in (bounds[1] + 1e-7, bounds[0] - 1e-7):
            with pytest.raises(UnreachableError):
                act.ik(np.array([x, y]))


def test_a_hint_from_the_previous_search_finds_the_same_edge_with_fewer_solves() -> None:
    """A closed loop's aims move little between corrections: given the fraction found last time,
    the edge is found to the same 2**-10 of the line in fewer solves (seeded, as the controller
    solves); a hint the edge has moved away from (either side) still finds it."""
    from needle_core.planning import Planner, PlannerConfig
    from needle_core.planning.closed_loop import nearest_reachable

    planner = Planner(config=PlannerConfig(profile="prototype"))
    act = planner.actuation
    bounds = act.height_bounds_m()
    start, aim = np.array([0.235, 0.002]), np.array([0.235, 0.0035])
    seed = act.ik(start)
    solves = [0]

    def ik(xy: np.ndarray) -> np.ndarray:
        solves[0] += 1
        return act.ik(xy, seed=seed)

    cold = nearest_reachable(ik, start, aim, height_bounds_m=bounds)
    cold_solves = solves[0]
    assert cold is not None
    f_edge = (cold[0][1] - start[1]) / (aim[1] - start[1])
    line = 2.0 ** -10  # of the way
    for hint in (f_edge, f_edge + 0.3 * line, f_edge - 0.01, f_edge + 0.2, 0.05, 0.97):
        solves[0] = 0
        warm = nearest_reachable(ik, start, aim, height_bounds_m=bounds, hint=hint)
        assert warm is not None
        f = (warm[0][1] - start[1]) / (aim[1] - start[1])
        assert f_edge - line <= f <= f_edge + line, (hint, f, f_edge)
        act.ik(warm[0])  # reachable
        if hint == f_edge:
            assert solves[0] < cold_solves, (solves[0], cold_solves)


def test_a_hint_on_an_unreachable_line_still_answers_none() -> None:
    from needle_core.errors import UnreachableError
    from needle_core.planning.closed_loop import nearest_reachable

    def ik(xy: np.ndarray) -> np.ndarray:  # a workspace |y| <= 1
        if abs(xy[1]) > 1.0:
            raise UnreachableError(f"y {xy[1]} beyond 1")
        return xy

    assert nearest_reachable(ik, np.array([0.0, 1.5]), np.array([0.0, 2.0]), hint=0.5) is None


def test_an_independent_rig_knows_no_height_bounds() -> None:
    from needle_core.planning.actuation import IndependentActuation

    assert IndependentActuation(PROTO.profile).height_bounds_m() is None


def _run_with_tip(tip_at, *, t_max: float = 20.0, **cfg):
    """Step at DT; ``tip_at(t, rig)`` gives the observation's (tip_xy_m, tip_t_s) at time t."""
    rig = IdealRig(PROTO.profile.geometry.lengths_m, PROTO.home_q(), offset_m=(0.0, 0.001))
    ctrl = InsertionController(planner=PROTO, target_xy_m=TARGET, duration_s=2.0, strategy="",
                               config=ControllerConfig(closed_loop=True, **cfg))

    def observe(t: float):
        q, _ = rig.state(t)
        tip, tip_t = tip_at(t, rig)
        return rig.observe(t)._replace(tip_xy_m=tip, tip_t_s=tip_t)

    t = 0.0
    outs = [ctrl.start(observe(t))]
    rig.accept(outs[-1].publish)
    while outs[-1].outcome is None and t < t_max:
        t = round(t + DT, 10)
        outs.append(ctrl.step(observe(t)))
        rig.accept(outs[-1].publish)
    return rig, outs, t


def test_a_pose_stale_at_the_start_holds_the_start_then_runs_the_whole_plan() -> None:
    """The last pose is 5 s old (its tracker restarted) until t = 1 s: nothing moves before then;
    afterwards the plan runs with the goal's own duration (2 s) and reaches the target."""
    old = TARGET + 0.05

    def tip_at(t, rig):
        return (old, -5.0) if t < 1.0 else (rig.true_tip(t), t)

    rig, outs, t = _run_with_tip(tip_at, stale_pose_timeout_s=0.2, max_hold_s=2.0)
    assert outs[0].publish is None and outs[0].feedback.phase == Phase.HOLDING
    first = rig.running[0]
    assert first.t0_s >= 1.0 and first.reason == "plan"
    assert first.joints.knot_t_s[-1] == pytest.approx(2.0)  # the whole plan, at the goal's duration
    o = outs[-1].outcome
    assert o.success, o.message
    assert t <= 1.0 + 2.0 + 0.5  # fresh pose, the 2 s plan, a few ticks to settle
    check_published(rig)


def test_a_pose_that_never_comes_fresh_fails_the_goal_without_moving() -> None:
    rig, outs, t = _run_with_tip(lambda t, rig: (TARGET, -5.0), stale_pose_timeout_s=0.2, max_hold_s=0.6)
    o = outs[-1].outcome
    assert not o.success and "nothing moved" in o.message and "max_hold_s 0.6 s" in o.message
    assert rig.running == []


def _dropout(t0: float, t1: float):
    return lambda t, rig: (None, None) if t0 < t < t1 else (rig.true_tip(t), t)


def test_resuming_after_a_hold_keeps_the_goals_pace() -> None:
    """Poses lost from 0.6 to 1.5 s of a 2 s insertion: held from 0.8 s (0.6 + stale_pose_timeout_s),
    with 2.05 - 0.8 = 1.25 s of the plan left. Resumed at 1.5 s, it ends by 1.5 + 1.25 + settling,
    not at the planner's default speed (3 mm/s over the ~20 mm left: ~6 s)."""
    rig, outs, t = _run_with_tip(_dropout(0.6, 1.5), stale_pose_timeout_s=0.2, max_hold_s=5.0)
    o = outs[-1].outcome
    assert Phase.HOLDING in {x.feedback.phase for x in outs} and o.success, o.message
    assert t <= 1.5 + 1.25 + 0.6
    check_published(rig)


def test_the_hard_end_moves_by_the_time_held() -> None:
    """Held 5.7 s (0.8 to 6.5 s) of a 2 s insertion: the resumed rest ends near 7.8 s, after the
    unmoved hard end (0.05 + 2 x 2 + settle_timeout_s 3 = 7.05 s); it must still reach the target."""
    rig, outs, t = _run_with_tip(_dropout(0.6, 6.5), stale_pose_timeout_s=0.2, max_hold_s=6.0)
    o = outs[-1].outcome
    assert o.success, o.message
    assert t > 7.05
    check_published(rig)


def _corrections_at(pose_dt_s: float, period_s: float, *, span_s: float = 1.0, stall=None,
                    jitter_s=None) -> list[float]:
    """Times at which a controller stepped on every tip pose (every ``pose_dt_s``, each late by
    ``jitter_s(k)`` if given) computes a correction."""
    ctrl = InsertionController(planner=PROTO, target_xy_m=TARGET, duration_s=2.0, strategy="",
                               config=ControllerConfig(closed_loop=True, replan_period_s=period_s))
    rig = IdealRig(PROTO.profile.geometry.lengths_m, PROTO.home_q(), offset_m=(0.0, 0.0))
    ctrl.start(rig.observe(0.0))
    taken = []
    for k in range(1, int(round(span_s / pose_dt_s)) + 1):
        t = k * pose_dt_s + (jitter_s(k) if jitter_s is not None else 0.0)
        if stall is not None and stall[0] < t < stall[1]:
            continue  # no pose arrives (the machine stalled)
        if ctrl.correction_due(t):
            taken.append(t)
            ctrl._replan_taken(t)
    return taken


def test_corrections_fall_due_on_a_fixed_grid_so_the_rate_asked_is_kept() -> None:
    # Poses every 2 ms over 0.998 s, a correction every 5 ms asked for: due at 5, 10, ..., 995 ms,
    # each taken at the first pose at or after it: 199 corrections, 200 Hz.
    taken = _corrections_at(0.002, 0.005, span_s=0.998)
    assert len(taken) == 199
    # Every one is within a pose interval of its grid instant, and none is early.
    for k, t in enumerate(taken, start=1):
        assert 0.0 <= t - 0.005 * k < 0.002 + 1e-12
    # Counting the period from the pose a correction was taken on would give 6 ms intervals.
    assert len(taken) > 0.998 / 0.006 + 30


def test_poses_that_arrive_unevenly_keep_the_rate_asked() -> None:
    # 250 Hz poses for a 200 Hz loop, every other one 2 ms late (a busy machine delivers them
    # so): the gaps alternate 6 and 2 ms, longer than the period half the time. Restarting the
    # grid whenever a pose came after the next grid instant kept 125 of the 200 asked; a pose
    # up to a period late keeps the grid, so every period gets its correction.
    taken = _corrections_at(0.004, 0.005, span_s=1.0, jitter_s=lambda k: 0.002 if k % 2 == 0 else 0.0)
    assert len(taken) >= 199
    # Never more than two in one period (the one that was late and the one on time).
    assert all(c - a >= 0.005 - 1e-12 for a, c in zip(taken, taken[2:]))


def test_after_a_stall_the_grid_restarts_without_a_burst() -> None:
    # No pose for 50 ms (10 periods): the first pose after it corrects, and the next correction
    # comes no sooner than half a period later, not once per missed period.
    taken = _corrections_at(0.001, 0.005, span_s=0.2, stall=(0.0505, 0.1005))
    after = [t for t in taken if t > 0.1]
    assert after[0] == pytest.approx(0.101)
    assert all(b - a >= 0.0025 - 1e-12 for a, b in zip(taken, taken[1:]))


def test_a_due_correction_waits_for_a_pose_it_has_not_corrected_from() -> None:
    # Ticks every 20 ms, a correction due at every one (deadband 0), a tip pose only every 70 ms
    # (the tracker is slower than the loop). The same pose gives the same aim: a correction
    # from it again is work for nothing, so each pose is corrected from once.
    def every_70ms(t: float, rig: IdealRig):
        t_pose = math.floor(t / 0.07 + 1e-9) * 0.07
        return rig.true_tip(t_pose), t_pose

    rig, outs, t = _run_with_tip(every_70ms, replan_period_s=DT, correction_deadband_m=0.0)
    o = outs[-1].outcome
    assert o is not None and o.success, o.message
    ticks = [k * DT for k in range(len(outs))]
    corrected = [tk for tk, out in zip(ticks, outs) if out.publish is not None and out.publish.reason == "correction"]
    poses = {round(math.floor(tk / 0.07 + 1e-9) * 0.07, 9) for tk in corrected}
    # One correction per pose, at the first tick that sees it (the next tick after a pose is
    # at most DT later), and many of them: the loop still closes.
    assert len(corrected) == len(poses) > 20
    for tk in corrected:
        assert tk - math.floor(tk / 0.07 + 1e-9) * 0.07 < DT + 1e-9
    check_published(rig)


def _two_paths(pose_times: list[float], *, period_s: float, span_s: float, with_rx: bool = True):
    """A node's two ways of stepping: on every tip pose (only when a correction is due) and
    on its control tick every ``period_s``. Returns (when, from which pose) per correction."""
    ctrl = InsertionController(planner=PROTO, target_xy_m=TARGET, duration_s=2.0, strategy="",
                               config=ControllerConfig(closed_loop=True, replan_period_s=period_s,
                                                       correction_deadband_m=0.0))
    rig = IdealRig(PROTO.profile.geometry.lengths_m, PROTO.home_q(), offset_m=(0.0, 0.001))
    rig.accept(ctrl.start(rig.observe(0.0)).publish)
    ticks = [k * period_s + 1e-9 for k in range(1, int(round(span_s / period_s)) + 1)]  # a timer runs just after
    events = sorted([(t, "pose") for t in pose_times if t <= span_s] + [(t, "tick") for t in ticks])
    newest: float | None = None
    taken = []
    for t, kind in events:
        if kind == "pose":
            newest = t
        if newest is None or (kind == "pose" and not ctrl.correction_due(t)):
            continue
        obs = rig.observe(t)._replace(tip_xy_m=rig.true_tip(newest), tip_t_s=newest,
                                      tip_rx_s=newest if with_rx else None)
        out = ctrl.step(obs)
        rig.accept(out.publish)
        if out.publish is not None and out.publish.reason == "correction":
            taken.append((t, newest))
    return taken


def test_a_due_correction_at_the_tick_waits_for_the_pose_that_comes_next() -> None:
    # 250 Hz poses, a 5 ms period, stepped on every pose and on every tick. A pose that came
    # before its correction fell due is 0-4 ms old at the tick; the next pose comes within a
    # period, so every correction is computed at the arrival of the pose it uses, and none
    # of the 200 a second is lost.
    poses = [0.0005 + 0.004 * k for k in range(1, 400)]
    taken = _two_paths(poses, period_s=0.005, span_s=1.0)
    assert len(taken) >= 198
    assert all(t == pose for t, pose in taken)
    # Without the reception time (the rule off), most are computed at a tick from an older pose.
    old = _two_paths(poses, period_s=0.005, span_s=1.0, with_rx=False)
    ages = [t - pose for t, pose in old]
    assert sum(a > 0.001 for a in ages) > len(old) / 2 and max(ages) > 0.003


def test_a_pose_that_came_early_is_corrected_from_at_the_tick_once_it_is_a_period_old() -> None:
    # Poses every 5 ms, each corrected from at its arrival (2.5 ms after its grid instant);
    # then one more 1 ms after the last (before the next correction falls due) and none after
    # it (the tracker stalled). The tick does not wait for a pose that never comes: it
    # corrects from that one at the first tick a period after it came.
    poses = [0.0025 + 0.005 * k for k in range(1, 21)]
    poses.append(poses[-1] + 0.001)
    taken = _two_paths(poses, period_s=0.005, span_s=0.2)
    assert taken[-2] == (poses[-2], poses[-2])
    assert taken[-1][1] == poses[-1]
    assert taken[-1][0] == pytest.approx(0.110, abs=1e-6)  # the tick at 105 ms waited (1.5 ms old)


def test_a_tip_that_keeps_drifting_ends_the_goal_at_its_planned_end_not_at_the_deadline() -> None:
    # A measured tip that drifts 0.1 mm/s off the model (tissue deflection growing as the
    # needle goes in): every correction moves the aim by 2 um, over the 1 um deadband. The
    # corrections near the end each need min_correction_s, so each moved the plan's end
    # again, and the goal ran to its hard end (2 * 2 s + settle 3 s) before it reported.
    def drifting(t: float, rig: IdealRig):
        return rig.true_tip(t) + np.array([0.0, 1e-4 * t]), t

    cfg = ControllerConfig(closed_loop=True, replan_period_s=DT)
    rig, outs, t = _run_with_tip(drifting, replan_period_s=DT)
    o = outs[-1].outcome
    assert o is not None and o.success, o.message
    # The plan starts splice_lead_s after the goal and runs 2 s; corrections until its end,
    # the last one ending at most splice_lead_s + min_correction_s after it; then a step or
    # two to see the tip settled there.
    assert o.duration_s <= 2 * cfg.splice_lead_s + 2.0 + cfg.min_correction_s + 2 * DT + 1e-9
    assert math.hypot(*(rig.true_tip(t) + np.array([0.0, 1e-4 * t]) - TARGET)) < cfg.goal_tolerance_m
    check_published(rig)


def test_the_new_settings_are_validated_naming_the_field_and_the_limit() -> None:
    from needle_core.errors import InputError
    from needle_core.planning.closed_loop import validate_controller_config

    for field, bad, limit in (("finish_fraction", 0.0, "> 0 and <= 1"), ("finish_fraction", 1.5, "> 0 and <= 1"),
                              ("correction_deadband_m", -1e-6, ">= 0 m"),
                              ("correction_deadband_m", float("nan"), ">= 0 m")):
        with pytest.raises(InputError) as e:
            validate_controller_config(ControllerConfig(closed_loop=True, **{field: bad}))
        assert field in str(e.value) and limit in str(e.value)
    validate_controller_config(ControllerConfig(closed_loop=True, correction_deadband_m=0.0, finish_fraction=1.0))


def test_a_tip_measured_beyond_the_workspace_aims_at_its_edge_and_each_search_starts_from_the_last(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The tracker sees the tip 3 mm below where it is: the corrected aim (0.21, 0.0035) m lies
    above the tip heights the swim motor reaches (2.9 mm), so no solve is tried for it; the
    corrections aim at the workspace's edge, each search given the fraction of the way the
    previous one found; the goal fails naming both points."""
    from needle_core.planning import closed_loop

    hints: list[float | None] = []
    found: list[float] = []
    real = closed_loop.nearest_reachable

    def spy(ik, start, aim, **kw):
        hints.append(kw.get("hint"))
        out = real(ik, start, aim, **kw)
        assert out is not None
        found.append(float(np.hypot(*(out[0] - start)) / np.hypot(*(aim - start))))
        return out

    monkeypatch.setattr(closed_loop, "nearest_reachable", spy)
    rig, outs, t = _run_with_tip(lambda tm, rig: (rig.true_tip(tm) - np.array([0.0, 0.003]), tm), replan_period_s=0.05)
    o = outs[-1].outcome
    bounds = PROTO.actuation.height_bounds_m()
    assert not o.success
    assert "corrected aim (0.21, 0.0035) m unreachable: its height 0.0035 m is beyond the tip heights" in o.message
    assert "the nearest reachable point toward it" in o.message
    assert len(hints) >= 5 and hints[0] is None
    # every later search started from the fraction the one before it found (the aim barely moves)
    assert hints[1:] == pytest.approx(found[:-1], abs=1e-12)
    edge = (bounds[1] - TARGET[1]) / (0.0035 - TARGET[1])
    assert all(edge - 2.0 ** -10 <= f <= edge for f in found)
    check_published(rig)


def test_each_correction_sizes_its_joint_knots_as_the_previous_one_predicted(monkeypatch: pytest.MonkeyPatch) -> None:
    """Corrections 5 ms apart map nearly the same motion: sized by the previous correction's
    prediction, the joint knots of almost every correction are right at the first subdivision
    (without it, 9 in 10 took a second pass), and every published trajectory stays within
    HERMITE_TOL of the mechanism (check_published)."""
    from needle_core.planning import strategies

    passes: list[int] = [0]
    real = strategies._subdivide

    def counted(*args, **kwargs):
        passes[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(strategies, "_subdivide", counted)
    per_step: list[int] = []

    def tip_at(t, rig):
        per_step.append(passes[0])
        passes[0] = 0
        return rig.true_tip(t) + np.array([0.0, 1e-4 * np.sin(t * 20.0)]), t

    rig, outs, t = _run_with_tip(tip_at, replan_period_s=0.02, correction_deadband_m=0.0)
    assert outs[-1].outcome.success, outs[-1].outcome.message
    corrections = [n for n in per_step[2:] if n > 0]
    assert len(corrections) >= 50
    assert sum(n == 1 for n in corrections) >= 0.9 * len(corrections), corrections
    check_published(rig)


# ----------------------------------------------------------------------------- the swim motor's play

BACKLASH_RAD = PROTO.profile.mechanism.backlash_rad


def run_with_play(scale: float, *, compensate: bool, target: np.ndarray = TARGET):
    """A 2 s closed-loop goal on a rig whose links follow the swim motor through ``scale`` times
    the profile's play (as hardware_sim's do), corrections every 20 ms; the true tip's heights."""
    rig = IdealRig(PROTO.profile.geometry.lengths_m, PROTO.home_q(), actuation=PROTO.actuation,
                   backlash_rad=scale * BACKLASH_RAD)
    ctrl = InsertionController(planner=PROTO, target_xy_m=target, duration_s=2.0, strategy="",
                               config=ControllerConfig(closed_loop=True, replan_period_s=0.02,
                                                       compensate_backlash=compensate))
    t, heights = 0.0, []
    outs = [ctrl.start(rig.observe(t))]
    rig.accept(outs[-1].publish)
    while outs[-1].outcome is None and t < 20.0:
        t = round(t + DT, 10)
        outs.append(ctrl.step(rig.observe(t)))
        rig.accept(outs[-1].publish)
        heights.append(float(rig.true_tip(t)[1]))
    return rig, outs[-1].outcome, np.array(heights), t


@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0])
def test_with_the_swim_motors_play_the_goal_ends_with_its_plan_and_never_overshoots(scale: float) -> None:
    # Rigid model: the dead band reads as an error each correction adds to the aim again, so the
    # tip overshoots once the slack is taken up and the goal ends well after its 2 s plan.
    rig, o, heights, t = run_with_play(scale, compensate=True)
    _, o_rigid, heights_rigid, _ = run_with_play(scale, compensate=False)
    assert o is not None and o.success and o_rigid is not None and o_rigid.success, (o, o_rigid)
    assert np.hypot(*(rig.true_tip(t) - TARGET)) < 0.1 * ControllerConfig(closed_loop=True).goal_tolerance_m
    assert o.duration_s <= 2.0 + 0.1  # the plan's 2 s, plus the first splice and a tick
    assert o_rigid.duration_s >= o.duration_s + 0.3
    assert heights.max() <= TARGET[1] + 1e-6  # approached from below, not passed
    check_published(rig)


def test_joint_states_without_play_give_the_same_corrections_either_way() -> None:
    # The rig's joint states are the commands (no play shown): nothing to compensate, so the
    # trajectories are those of the rigid model, with the tip offset corrected as before.
    runs = []
    for compensate in (True, False):
        rig = IdealRig(PROTO.profile.geometry.lengths_m, PROTO.home_q(), offset_m=(0.0, 0.001))
        ctrl = InsertionController(planner=PROTO, target_xy_m=TARGET, duration_s=2.0, strategy="",
                                   config=ControllerConfig(closed_loop=True, compensate_backlash=compensate))
        t, out = 0.0, ctrl.start(rig.observe(0.0))
        rig.accept(out.publish)
        while out.outcome is None and t < 15.0:
            t = round(t + DT, 10)
            out = ctrl.step(rig.observe(t))
            rig.accept(out.publish)
        runs.append(rig.running)
    assert len(runs[0]) == len(runs[1]) > 1
    for a, b in zip(*runs):
        assert a.t0_s == b.t0_s
        np.testing.assert_array_equal(a.joints.knot_q, b.joints.knot_q)
