"""A test rig for the ROS-free controller: executes published trajectories exactly.

It applies the splice rule of closed_loop.py (a trajectory replaces the running one
from its t0_s) and reports the tip as FK plus a deliberate offset, like the FK
fixture node does over ROS.
"""

from __future__ import annotations

import numpy as np

from needle_core.kinematics import tip_position
from needle_core.planning.closed_loop import Observation, Published


class IdealRig:
    def __init__(self, lengths_m: np.ndarray, q0: np.ndarray, *, offset_m: tuple[float, float] = (0.0, 0.0)) -> None:
        self.lengths = lengths_m
        self.q0 = np.asarray(q0, dtype=np.float64)
        self.offset = np.asarray(offset_m, dtype=np.float64)
        self.running: list[Published] = []
        self.tip_dropout_after_s: float | None = None

    def accept(self, pub: Published | None) -> None:
        if pub is not None:
            self.running.append(pub)

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        live = [p for p in self.running if p.t0_s <= t_s]
        if not live:
            return self.q0.copy(), np.zeros_like(self.q0)
        p = live[-1]
        s = p.joints.sample(t_s - p.t0_s)
        return np.asarray(s.q), np.asarray(s.qd)

    def true_tip(self, t_s: float) -> np.ndarray:
        q, _ = self.state(t_s)
        return tip_position(self.lengths, q) + self.offset

    def observe(self, t_s: float) -> Observation:
        q, _ = self.state(t_s)
        if self.tip_dropout_after_s is not None and t_s > self.tip_dropout_after_s:
            return Observation(t_s, q, t_s, None, None)
        return Observation(t_s, q, t_s, tip_position(self.lengths, q) + self.offset, t_s)
