"""A test rig for the ROS-free controller: executes published trajectories exactly.

It applies the splice rule of closed_loop.py (a trajectory replaces the running one
from its t0_s) and reports the tip as FK plus a deliberate offset, like the FK
fixture node does over ROS. Given an actuation and ``backlash_rad``, the swim motor
drives the links through that much play (``mechanism.BacklashState``, as
hardware_sim does), and the joint states and the tip show the links.
"""

from __future__ import annotations

import numpy as np

from needle_core.kinematics import tip_position
from needle_core.mechanism import BacklashState
from needle_core.planning.actuation import Actuation
from needle_core.planning.closed_loop import Observation, Published


class IdealRig:
    def __init__(self, lengths_m: np.ndarray, q0: np.ndarray, *, offset_m: tuple[float, float] = (0.0, 0.0),
                 actuation: Actuation | None = None, backlash_rad: float = 0.0) -> None:
        self.lengths = lengths_m
        self.q0 = np.asarray(q0, dtype=np.float64)
        self.offset = np.asarray(offset_m, dtype=np.float64)
        self.running: list[Published] = []
        self.tip_dropout_after_s: float | None = None
        self.actuation = actuation
        self.play = BacklashState(backlash_rad, float(actuation.from_joints(self.q0)[1]),
                                  float(actuation.from_joints(self.q0)[1])) if actuation is not None else None
        self._play_t = -np.inf
        self._play_q = self.q0.copy()

    def accept(self, pub: Published | None) -> None:
        if pub is not None:
            self.running.append(pub)

    def commanded(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        live = [p for p in self.running if p.t0_s <= t_s]
        if not live:
            return self.q0.copy(), np.zeros_like(self.q0)
        p = live[-1]
        s = p.joints.sample(t_s - p.t0_s)
        return np.asarray(s.q), np.asarray(s.qd)

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The joints: as commanded, the links through the play where there is one (times in order)."""
        q, qd = self.commanded(t_s)
        if self.play is None or self.actuation is None:
            return q, qd
        if t_s > self._play_t:
            a = self.actuation.from_joints(q)
            self.play = self.play.update(float(a[1]))
            links, _ = self.actuation.to_joints(np.array([[a[0], self.play.output_rad]]), np.zeros((1, 2)))
            self._play_t, self._play_q = t_s, np.asarray(links[0], dtype=np.float64)
        return self._play_q.copy(), qd

    def true_tip(self, t_s: float) -> np.ndarray:
        q, _ = self.state(t_s)
        return tip_position(self.lengths, q) + self.offset

    def observe(self, t_s: float) -> Observation:
        q, _ = self.state(t_s)
        if self.tip_dropout_after_s is not None and t_s > self.tip_dropout_after_s:
            return Observation(t_s, q, t_s, None, None)
        return Observation(t_s, q, t_s, tip_position(self.lengths, q) + self.offset, t_s)
