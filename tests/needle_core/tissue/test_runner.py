"""The node's ROS-free core: validation, interpolated stepping, determinism."""

from __future__ import annotations

import math

import pytest

from needle_core.errors import ConfigError, InputError
from needle_core.kinematics import forward_kinematics
from needle_core.tissue.runner import TissueNodeConfig, TissueRunner

NAMES = ["insertion", "theta2", "theta3"]


def _feed(r: TissueRunner, t_end: float, *, rate: float = 500.0, v: float = 0.003) -> None:
    for k in range(int(round(t_end * rate)) + 1):
        t = k / rate
        r.accept(t_s=t, names=NAMES, positions=[v * t, 0.0, 0.01 * math.sin(t)], velocities=[v, 0.0, 0.01 * math.cos(t)])


def test_physics_runs_at_rate_hz_between_joint_states() -> None:
    r = TissueRunner(TissueNodeConfig(rate_hz=1000.0))
    _feed(r, 1.0)
    # 1 initial step, then 1000 grid steps over 1 s of 500 Hz samples.
    assert r.steps == 1001
    assert r.latest.t_s == pytest.approx(1.0)
    # Interpolated joint state: the tip is where the last sample puts it.
    tip = forward_kinematics(r.rig.geometry.lengths_m, [0.003, 0.0, 0.01 * math.sin(1.0)]).tip
    assert r.latest.tip_rigid.x_m == pytest.approx(tip.x_m, abs=1e-12)
    assert r.latest.tip_rigid.y_m == pytest.approx(tip.y_m, abs=1e-12)


def test_joint_order_comes_from_the_names() -> None:
    r = TissueRunner(TissueNodeConfig())
    r.accept(t_s=0.0, names=["theta3", "insertion", "theta2"], positions=[0.0, 0.01, 0.0])
    assert r.latest.tip_rigid.x_m == pytest.approx(0.21)


@pytest.mark.parametrize(
    ("names", "pos", "vel", "field"),
    [
        (["insertion", "theta2", "bogus"], [0, 0, 0], [], "name"),
        (["insertion", "theta2"], [0, 0], [], "name"),
        (NAMES, [0, 0], [], "position"),
        (NAMES, [0, math.nan, 0], [], "position[1] (theta2)"),
        (NAMES, [0, 0, 0], [0, 0, math.inf], "velocity[2] (theta3)"),
        (NAMES, [0, 0, 0], [0, 0], "velocity"),
    ],
)
def test_bad_joint_states_are_rejected_naming_the_field(names, pos, vel, field) -> None:
    r = TissueRunner(TissueNodeConfig())
    with pytest.raises(InputError) as e:
        r.accept(t_s=0.0, names=names, positions=pos, velocities=vel)
    assert e.value.field == field
    assert r.latest is None and r.steps == 0


def test_time_backwards_is_rejected_and_changes_nothing() -> None:
    r = TissueRunner(TissueNodeConfig())
    _feed(r, 0.1)
    before = (r.steps, r.latest)
    with pytest.raises(InputError) as e:
        r.accept(t_s=0.05, names=NAMES, positions=[0, 0, 0])
    assert e.value.field == "header.stamp" and "backwards" in str(e.value)
    assert (r.steps, r.latest) == before


def test_same_messages_give_the_same_outputs() -> None:
    cfg = TissueNodeConfig(noise_sigma_m=1e-4, seed=3, latency_s=0.02)
    a, b = TissueRunner(cfg), TissueRunner(cfg)
    out_a, out_b = [], []
    for r, out in ((a, out_a), (b, out_b)):
        for k in range(0, 3000):
            t = k / 500.0
            r.accept(t_s=t, names=NAMES, positions=[0.003 * t, 0.0, 0.01 * math.sin(t)])
            if k % 5 == 0:
                out.append(r.measure())
    assert out_a == out_b
    assert out_a[0] is None and out_a[2] is not None


def test_config_ranges() -> None:
    with pytest.raises(ConfigError) as e:
        TissueNodeConfig(rate_hz=50.0)
    assert e.value.field == "rate_hz"
    with pytest.raises(ConfigError) as e:
        TissueNodeConfig(publish_rate_hz=2000.0, rate_hz=1000.0)
    assert e.value.field == "publish_rate_hz"
    with pytest.raises(ConfigError) as e:
        TissueNodeConfig(seed=-1)
    assert e.value.field == "seed"


def test_the_tissue_core_does_not_import_ros() -> None:
    import subprocess
    import sys

    code = "import sys, needle_core.tissue, needle_core.tissue.runner; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_outputs_are_due_once_per_publish_period_of_physics_time() -> None:
    r = TissueRunner(TissueNodeConfig(publish_rate_hz=50.0))
    due = []
    for k in range(0, 501):
        t = 10.0 + k / 500.0
        r.accept(t_s=t, names=NAMES, positions=[0.0, 0.0, 0.0])
        if r.publish_due():
            due.append(round(r.latest.t_s, 6))
    # 1 s of physics at 50 Hz: 10.00, 10.02, ..., 11.00.
    assert due == [round(10.0 + 0.02 * i, 6) for i in range(51)]


def _published(r: TissueRunner, stamps: list[float]) -> list[float]:
    """The physics times of the outputs published for these joint-state stamps."""
    out = []
    for t in stamps:
        r.accept(t_s=t, names=NAMES, positions=[0.0, 0.0, 0.0])
        if r.publish_due():
            out.append(round(r.latest.t_s, 6))
    return out


def test_joint_states_at_the_publish_rate_each_give_a_pose_whatever_their_phase() -> None:
    # hardware_sim's timer and tissue_sim both at 250 Hz (bench_graph's loop): stamps 4 ms
    # apart with up to 0.3 ms of jitter, physics on its 1 ms grid. Every phase against the
    # multiples of 4 ms: one pose per joint state, 300 of 300 (a fixed grid of intervals
    # [4k, 4k + 4) ms gives 75-90 % where the phase lies near a multiple).
    import random

    rnd = random.Random(7)
    for phase_ms in [0.3 * i for i in range(14)]:
        r = TissueRunner(TissueNodeConfig(publish_rate_hz=250.0))
        stamps = [10.0 + (4.0 * k + phase_ms + rnd.uniform(-0.3, 0.3)) * 1e-3 for k in range(300)]
        assert len(_published(r, stamps)) == 300, phase_ms


def test_a_late_joint_state_and_the_next_on_time_give_a_pose_each_and_gaps_are_not_made_up() -> None:
    r = TissueRunner(TissueNodeConfig(publish_rate_hz=250.0))
    # The tick due at 10.004 s ran 3 ms late; the one due at 10.008 s on time.
    assert _published(r, [10.000, 10.007, 10.008, 10.012, 10.016]) == [10.0, 10.007, 10.008, 10.012, 10.016]
    # Joint states at 1 kHz, publishing at 250 Hz: on the multiples of 4 ms. After 20 ms
    # without a sample the first one is published, then the multiples again, the ones the
    # gap spanned left out.
    r = TissueRunner(TissueNodeConfig(publish_rate_hz=250.0))
    stamps = [round(10.0 + k * 1e-3, 6) for k in range(0, 101)] + [round(10.0 + k * 1e-3, 6) for k in range(121, 141)]
    assert _published(r, stamps) == [round(10.0 + 0.004 * i, 6) for i in range(26)] + [10.121, 10.124, 10.128,
                                                                                          10.132, 10.136, 10.14]


def test_no_span_of_joint_states_gives_more_than_one_pose_per_period_and_one_and_a_half_more() -> None:
    import random

    rnd = random.Random(3)
    r = TissueRunner(TissueNodeConfig(publish_rate_hz=250.0))
    t, stamps = 10.0, []
    for _ in range(3000):  # 0.1-9 ms apart: denser and sparser than the 4 ms period, in runs
        t += rnd.choice([0.1e-3, 1e-3, 3e-3, 4e-3, 5e-3, 9e-3])
        stamps.append(t)
    pub = _published(r, stamps)
    for i in range(len(pub)):
        for j in range(i + 1, min(i + 40, len(pub))):
            # each multiple of 4 ms published at most once, and at most half a period early
            assert j - i <= (pub[j] - pub[i]) / 0.004 + 1.5 + 1e-6


def test_joint_order_is_rechecked_whenever_the_names_change() -> None:
    # The runner keeps the order of the last valid names; a new list must be checked and reordered again.
    r = TissueRunner(TissueNodeConfig())
    r.accept(t_s=0.0, names=NAMES, positions=[0.01, 0.0, 0.0])
    assert r.latest.tip_rigid.x_m == pytest.approx(0.21)
    with pytest.raises(InputError) as e:
        r.accept(t_s=0.001, names=["insertion", "theta2", "theta3", "theta2"], positions=[0.0] * 4)
    assert e.value.field == "name" and "joint(s) (repeat);" in str(e.value)
    with pytest.raises(InputError) as e:
        r.accept(t_s=0.001, names=["insertion", "theta2", "bogus"], positions=[0.0, 0.0, 0.0])
    assert str(e.value).startswith("name: got ['insertion', 'theta2', 'bogus'], unknown joint(s) 'bogus'")
    # Reordered names: insertion 0.02 m is now the middle value.
    r.accept(t_s=0.001, names=["theta3", "insertion", "theta2"], positions=[0.0, 0.02, 0.0])
    assert r.latest.tip_rigid.x_m == pytest.approx(0.22)
    r.accept(t_s=0.002, names=NAMES, positions=[0.03, 0.0, 0.0])
    assert r.latest.tip_rigid.x_m == pytest.approx(0.23)
    with pytest.raises(InputError) as e:
        r.accept(t_s=0.003, names=NAMES, positions=[0.0, math.nan, 0.0])
    assert str(e.value) == "position[1] (theta2): got np.float64(nan), must be finite"


def test_the_state_topics_go_out_with_every_nth_tip_pose_the_first_included() -> None:
    r = TissueRunner(TissueNodeConfig(publish_rate_hz=500.0, state_decimation=5))
    poses, states = [], []
    for k in range(0, 501):
        t = 10.0 + k / 1000.0  # joint states at 1 kHz, publishing at 500 Hz: 0.5 s, 251 poses
        r.accept(t_s=t, names=NAMES, positions=[0.0, 0.0, 0.0])
        if r.publish_due():
            poses.append(round(r.latest.t_s, 6))
            if r.state_due():
                states.append(round(r.latest.t_s, 6))
    assert len(poses) == 251
    # every 5th pose from the first: 10.000, 10.010, ..., 10.500 (100 Hz)
    assert states == [round(10.0 + 0.01 * i, 6) for i in range(51)]


def test_a_state_decimation_out_of_range_names_the_limit() -> None:
    for bad in (0, 1001, 2.5, True):
        with pytest.raises(ConfigError) as e:
            TissueNodeConfig(state_decimation=bad)
        assert "state_decimation" in str(e.value) and "1000" in str(e.value)
