"""Simulated hardware (motors, timing checks, stalls) and the tissue simulation of the needle rig."""
