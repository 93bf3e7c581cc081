"""The ROS-free core of the ``tissue_sim`` node: joint states in, physics stepped, outputs due.

Joint-state samples arrive at their own rate (hardware_sim: 500 Hz). The physics
runs on a fixed grid of ``1 / rate_hz`` from the first sample's time, and every
new sample steps it over the grid points up to the sample's stamp, interpolating
q and qd linearly between the previous sample and this one. Stepping on the
samples' stamps (not on wall time) makes a run with ``use_sim_time`` a pure
function of the messages: deterministic, and replayable from a bag.

Outputs are due once per publish period of physics time (``publish_due``), on the
sample nearest each multiple of the period, so joint states that come at the
publish rate with jitter each give one; the tip pose then goes through the
sensor model (noise, latency in publish periods).

A sample is validated whole before any of it is used: unknown or missing joint
names, a length mismatch, a non-finite value or a stamp before the last accepted
one raise :class:`InputError` naming the field, and change nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, InputError
from ..kinematics import TipPose
from ..profiles import RigProfile, load_profile
from .profile import TissueProfile, load_tissue_profile
from .sensor import SensorConfig, TipSensor
from .simulator import SimConfig, TissueOutput, TissueSimulator

__all__ = ["TissueNodeConfig", "PARAMETER_RANGES", "JointSample", "TissueRunner"]

_F64 = NDArray[np.float64]

# name: (minimum, maximum, unit) of every numeric parameter of the node.
PARAMETER_RANGES: dict[str, tuple[float, float, str]] = {
    "rate_hz": (100.0, 20000.0, "Hz"),
    "publish_rate_hz": (1.0, 1000.0, "Hz"),
    "noise_sigma_m": (0.0, 0.01, "m"),
    "latency_s": (0.0, 1.0, "s"),
    "seed": (0, 2**31 - 1, ""),
    "state_decimation": (1, 1000, ""),
}
_INTEGERS = ("seed", "state_decimation")


@dataclass(frozen=True)
class TissueNodeConfig:
    """Validated parameters of the tissue simulation node (see TissueSimNode)."""

    profile: str = "prototype"
    tissue_profile: str = "liver"
    rate_hz: float = 1000.0
    publish_rate_hz: float = 100.0
    noise_sigma_m: float = 0.0
    latency_s: float = 0.0
    seed: int = 0
    state_decimation: int = 1

    def __post_init__(self) -> None:
        for name in ("profile", "tissue_profile"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v:
                raise ConfigError(name, v, "a profile name or .yaml path")
        for name, (lo, hi, unit) in PARAMETER_RANGES.items():
            v = getattr(self, name)
            is_int = name in _INTEGERS
            ok_type = isinstance(v, int) if is_int else isinstance(v, (int, float))
            if isinstance(v, bool) or not ok_type or not math.isfinite(float(v)) or not lo <= v <= hi:
                kind = "an integer" if is_int else f"a number in {unit}"
                raise ConfigError(name, v, f"{kind} >= {lo:g} and <= {hi:g}")
        if self.publish_rate_hz > self.rate_hz:
            raise ConfigError("publish_rate_hz", self.publish_rate_hz, f"<= rate_hz = {self.rate_hz:g} Hz")


class JointSample(NamedTuple):
    """One accepted joint state: time (s), q (n+1,), qd (n+1,)."""

    t_s: float
    q: _F64
    qd: _F64


class TissueRunner:
    """Steps a TissueSimulator from joint-state samples and applies the sensor model.

    Parameters
    ----------
    config : TissueNodeConfig
    rig, tissue : optional
        Already-loaded profiles (else loaded from the config's names).
    max_gap_s : float
        A gap between samples longer than this is crossed in one step (and the
        grid restarts) instead of thousands of grid steps.
    """

    def __init__(
        self,
        config: TissueNodeConfig,
        *,
        rig: RigProfile | None = None,
        tissue: TissueProfile | None = None,
        max_gap_s: float = 2.0,
    ) -> None:
        self.config = config
        self.rig = rig if rig is not None else load_profile(config.profile)
        self.tissue = tissue if tissue is not None else load_tissue_profile(config.tissue_profile)
        self.sim = TissueSimulator(rig=self.rig, tissue=self.tissue, config=SimConfig(rate_hz=config.rate_hz))
        latency = SensorConfig.latency_from_seconds(config.latency_s, 1.0 / config.publish_rate_hz)
        self.sensor = TipSensor(SensorConfig(noise_sigma_m=config.noise_sigma_m, latency_periods=latency,
                                             seed=config.seed))
        self.max_gap_s = max_gap_s
        self.names = self.rig.joint_names
        self.last_sample: JointSample | None = None
        self.latest: TissueOutput | None = None
        self._grid_origin_s = 0.0
        self._grid_k = 0
        self.steps = 0
        self.rejected = 0
        self._published_k: int | None = None  # the multiple of the publish period last published for
        self._out_t_s: float | None = None  # physics time of the outputs publish_due last saw
        self._out_gaps_s: tuple[float, float] = (0.0, 0.0)  # the last two gaps between them
        self._publishes = 0  # publish_due answers True so far
        self._order_names: tuple[str, ...] | None = None
        self._order: list[int] = []

    def validate(
        self, *, t_s: float, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float]
    ) -> JointSample:
        """Check a joint state and return it in the rig's joint order (nothing changes)."""
        if not math.isfinite(t_s):
            raise InputError("header.stamp", t_s, "must be a finite time")
        names = list(names)
        order = self._joint_order(names)
        if len(positions) != len(names):
            raise InputError("position", list(positions), f"expected {len(names)} values, one per name")
        if len(velocities) not in (0, len(names)):
            raise InputError("velocity", list(velocities), f"expected 0 or {len(names)} values")
        q_list = [float(positions[i]) for i in order]
        q = np.array(q_list)
        for k, v in enumerate(q_list):
            if not math.isfinite(v):
                raise InputError(f"position[{order[k]}] ({self.names[k]})", q[k], "must be finite")
        last = self.last_sample
        if last is not None and t_s < last.t_s:
            raise InputError(
                "header.stamp", t_s, f"time went backwards by {last.t_s - t_s:.6g} s (last sample at {last.t_s:.9g} s)"
            )
        if velocities:
            qd_list = [float(velocities[i]) for i in order]
            qd = np.array(qd_list)
            for k, v in enumerate(qd_list):
                if not math.isfinite(v):
                    raise InputError(f"velocity[{order[k]}] ({self.names[k]})", qd[k], "must be finite")
        elif last is not None and t_s > last.t_s:
            qd = (q - last.q) / (t_s - last.t_s)
        else:
            qd = np.zeros_like(q)
        return JointSample(t_s, q, qd)

    def _joint_order(self, names: list[str]) -> list[int]:
        """Index in ``names`` of each of the rig's joints; raises InputError for unknown, missing or repeated names.

        The order of the last valid list of names is kept: a publisher sends the same names every time.
        """
        key = tuple(names)
        if key == self._order_names:
            return self._order
        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise InputError("name", names, f"unknown joint(s) {', '.join(map(repr, unknown))}; expected {', '.join(self.names)}")
        missing = [n for n in self.names if n not in names]
        if missing or len(set(names)) != len(names):
            raise InputError("name", names, f"missing or repeated joint(s) {', '.join(missing) or '(repeat)'}; expected {', '.join(self.names)}")
        self._order_names, self._order = key, [names.index(n) for n in self.names]
        return self._order

    def accept(
        self, *, t_s: float, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float] = ()
    ) -> int:
        """Validate a joint state and step the physics up to its stamp; return the steps run.

        Raises
        ------
        InputError
            Naming the field; the state is unchanged.
        """
        sample = self.validate(t_s=t_s, names=names, positions=positions, velocities=velocities)
        prev = self.last_sample
        self.last_sample = sample
        if prev is None:
            self._grid_origin_s, self._grid_k = sample.t_s, 0
            self.latest = self.sim.step(sample.t_s, sample.q, sample.qd)
            self.steps += 1
            return 1
        if sample.t_s == prev.t_s:
            return 0
        period = 1.0 / self.config.rate_hz
        if sample.t_s - prev.t_s > self.max_gap_s:
            self._grid_origin_s, self._grid_k = sample.t_s, 0
            self.latest = self.sim.step(sample.t_s, sample.q, sample.qd)
            self.steps += 1
            return 1
        n = 0
        span = sample.t_s - prev.t_s
        while True:
            t_next = self._grid_origin_s + (self._grid_k + 1) * period
            if t_next > sample.t_s + 1e-12:
                break
            s = (t_next - prev.t_s) / span
            q = prev.q + s * (sample.q - prev.q)
            qd = prev.qd + s * (sample.qd - prev.qd)
            self.latest = self.sim.step(t_next, q, qd)
            self._grid_k += 1
            n += 1
        self.steps += n
        return n

    def publish_due(self) -> bool:
        """True once per publish period of *physics* time (then the outputs should go out).

        Each multiple k of the period P is published on the output nearest it: an output at
        t is due for the next multiple k once t >= k P - h, where h is half the time to the
        next output as the last two gaps between outputs tell it (the larger of those not
        longer than P; a longer gap is a dropout, not the outputs' spacing). Outputs denser
        than P are then published on the multiples (at most half a gap early), and outputs
        at the publish rate are published every one, whatever their phase against the
        multiples and with jitter of up to about half a period. (A fixed grid, one output
        per interval [k P, (k + 1) P), drops one in four to one in ten of those whose phase
        lies near a multiple.) Each multiple is published at most once and at most half a
        period early, so no span T of outputs gives more than T / P + 1.5 publishes. After a
        gap the next output is published and counts for the multiple at or below it: the
        multiples the gap spanned are not made up for.

        Deciding on the physics time, not a wall-clock timer, keeps what is published
        a pure function of the joint-state messages (and so replayable).
        """
        out = self.latest
        if out is None or (self._out_t_s is not None and out.t_s <= self._out_t_s):
            return False
        period = 1.0 / self.config.publish_rate_hz
        if self._out_t_s is not None:
            self._out_gaps_s = (self._out_gaps_s[1], out.t_s - self._out_t_s)
        self._out_t_s = out.t_s
        below = math.floor(out.t_s / period + 1e-6)  # the multiple at or below t
        if self._published_k is not None:
            half_gap_s = max((g for g in self._out_gaps_s if g <= period), default=0.0) / 2.0
            due_k = self._published_k + 1
            if out.t_s < due_k * period - half_gap_s - 1e-9:
                return False
            below = max(due_k, below)
        self._published_k = below
        self._publishes += 1
        return True

    def state_due(self) -> bool:
        """After a ``publish_due``: the state topics (wrench, tissue state, stage load) go out too.

        They go out on every ``state_decimation``-th publish, the first included: the tip
        pose closes the loop at the publish rate; the rest need not (a function of the
        messages, as ``publish_due`` is).
        """
        return (self._publishes - 1) % self.config.state_decimation == 0

    def measure(self) -> tuple[float, TipPose] | None:
        """The tip pose as the sensor reports it now (noise, latency), or None while filling."""
        if self.latest is None:
            return None
        return self.sensor.measure(self.latest.t_s, self.latest.tip)
