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
