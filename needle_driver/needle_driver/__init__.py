"""Lifecycle driver node: joint trajectories to exact step/direction pulses for the PK265 and STEP-SYN motors."""
