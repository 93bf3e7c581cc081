"""Measurement model of the published tip pose: Gaussian noise and a fixed latency.

Noise is drawn from a seeded ``numpy.random.Generator``, so a run is repeatable
sample for sample; the latency is a delay line of whole control periods.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..kinematics import TipPose

__all__ = ["SensorConfig", "TipSensor"]


@dataclass(frozen=True)
class SensorConfig:
    """noise_sigma_m: standard deviation of x and y noise (m); heading_sigma_rad likewise;
    latency_periods: delay in publish periods; seed: the generator's seed."""

    noise_sigma_m: float = 0.0
    heading_sigma_rad: float = 0.0
    latency_periods: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_sigma_m) and 0.0 <= self.noise_sigma_m <= 0.1):
            raise ConfigError("noise_sigma_m", self.noise_sigma_m, "a length in m >= 0 and <= 0.1")
        if not (math.isfinite(self.heading_sigma_rad) and 0.0 <= self.heading_sigma_rad <= 1.0):
            raise ConfigError("heading_sigma_rad", self.heading_sigma_rad, "an angle in rad >= 0 and <= 1")
        if isinstance(self.latency_periods, bool) or not isinstance(self.latency_periods, int) or not (
            0 <= self.latency_periods <= 100000
        ):
            raise ConfigError("latency_periods", self.latency_periods, "an integer >= 0 and <= 100000")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("seed", self.seed, "an integer >= 0")

    @staticmethod
    def latency_from_seconds(latency_s: float, period_s: float) -> int:
        """Whole periods of delay nearest to ``latency_s`` (s) at ``period_s`` (s)."""
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ConfigError("latency_s", latency_s, "a time in s >= 0")
        return int(round(latency_s / period_s))


class TipSensor:
    """Applies noise then latency to a stream of tip poses, one call per control period."""

    def __init__(self, config: SensorConfig) -> None:
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        self._line: deque[tuple[float, TipPose]] = deque()

    def measure(self, t_s: float, pose: TipPose) -> tuple[float, TipPose] | None:
        """Push the true pose at ``t_s``; return the (stamp, noisy pose) due now.

        Returns None while the delay line fills (nothing to publish yet). The stamp
        is the time the returned pose was true, so a consumer sees the latency.
        """
        c = self.config
        noise = self._rng.normal(0.0, 1.0, 3)
        noisy = TipPose(
            pose.x_m + c.noise_sigma_m * float(noise[0]),
            pose.y_m + c.noise_sigma_m * float(noise[1]),
            pose.heading_rad + c.heading_sigma_rad * float(noise[2]),
        )
        self._line.append((t_s, noisy))
        if len(self._line) <= c.latency_periods:
            return None
        return self._line.popleft()
