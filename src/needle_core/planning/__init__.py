"""Planning of needle insertions: strategies, limits and the closed-loop controller.

ROS-free: the ``needle_planner`` node wires these to topics, a service and an
action. ``Planner.plan`` turns a target into a :class:`PlannedTrajectory`;
``InsertionController`` runs one insertion (open or closed loop) from
observations to published trajectories, feedback and a result.
"""

from __future__ import annotations

from .actuation import Actuation, CoupledActuation, IndependentActuation, actuation_for
from .plan import PlannerConfig, PlanRequest, PlanResult, Planner, violation_text
from .strategies import HERMITE_TOL, STRATEGIES, PlannedTrajectory, joint_hermite, path_bending_energy

__all__ = [
    "Actuation",
    "CoupledActuation",
    "IndependentActuation",
    "actuation_for",
    "PlannerConfig",
    "PlanRequest",
    "PlanResult",
    "Planner",
    "violation_text",
    "HERMITE_TOL",
    "STRATEGIES",
    "PlannedTrajectory",
    "joint_hermite",
    "path_bending_energy",
]
