"""Tip-pose measurement model: seeded noise and a delay line."""

from __future__ import annotations

import numpy as np
import pytest

from needle_core.errors import ConfigError
from needle_core.kinematics import TipPose
from needle_core.tissue.sensor import SensorConfig, TipSensor


def _poses(n: int) -> list[TipPose]:
    return [TipPose(0.2 + 1e-4 * k, 1e-5 * k, 0.0) for k in range(n)]


def test_latency_is_a_delay_of_whole_periods() -> None:
    s = TipSensor(SensorConfig(latency_periods=3))
    out = [s.measure(0.01 * k, p) for k, p in enumerate(_poses(10))]
    assert out[:3] == [None, None, None]
    for k in range(3, 10):
        stamp, pose = out[k]
        assert stamp == pytest.approx(0.01 * (k - 3))
        assert pose == _poses(10)[k - 3]


def test_noise_is_gaussian_seeded_and_repeatable() -> None:
    cfg = SensorConfig(noise_sigma_m=1e-4, seed=7)
    a = [TipSensor(cfg).measure(0.0, TipPose(0.2, 0.0, 0.0)) for _ in range(2)]
    assert a[0] == a[1]
    s = TipSensor(cfg)
    err = np.array([s.measure(k * 1e-3, TipPose(0.2, 0.0, 0.0))[1].y_m for k in range(4000)])
    assert abs(err.mean()) < 5 * 1e-4 / np.sqrt(4000)
    assert err.std() == pytest.approx(1e-4, rel=0.05)
    other = TipSensor(SensorConfig(noise_sigma_m=1e-4, seed=8)).measure(0.0, TipPose(0.2, 0.0, 0.0))
    assert other != a[0]


def test_latency_from_seconds_and_bad_config() -> None:
    assert SensorConfig.latency_from_seconds(0.05, 0.01) == 5
    with pytest.raises(ConfigError) as e:
        SensorConfig(noise_sigma_m=-1.0)
    assert e.value.field == "noise_sigma_m"
    with pytest.raises(ConfigError) as e:
        SensorConfig(latency_periods=-2)
    assert e.value.field == "latency_periods"
    with pytest.raises(ConfigError) as e:
        SensorConfig.latency_from_seconds(float("nan"), 0.01)
    assert e.value.field == "latency_s"
