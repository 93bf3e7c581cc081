"""needle_core: the ROS-free model of the active flexible needle.

All the math of the rig lives here (kinematics, dynamics, trajectories, the
swim-wave path, the closed-loop mechanism, step generation and the tissue
model). It imports numpy, scipy and PyYAML (for profile files) only; nothing
here knows about ROS.
"""

__all__ = ["__version__"]
__version__ = "0.1.0"
