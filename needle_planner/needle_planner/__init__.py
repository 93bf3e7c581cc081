"""Planner node: targets to joint-space cubic trajectories, energy-optimal swim-wave paths, closed-loop correction."""
