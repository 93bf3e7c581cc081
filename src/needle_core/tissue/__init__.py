"""Tissue simulation of the needle rig (ROS-free): profiles, axial and lateral forces, the simulator.

See ``simulator`` for the dynamics decision, ``axial`` for Eq 2.1-2.4 and
``lateral`` for the standard-linear-solid foundation on the beam of links.
"""

from __future__ import annotations

from .axial import AxialForces, AxialModel, Phase, karnopp_friction_n, stiffness_force_n
from .lateral import BeamModel, LateralModel, LateralResult
from .profile import (
    KarnoppParams,
    Layer,
    SlsParams,
    StiffnessParams,
    TissueProfile,
    available_tissue_profiles,
    load_tissue_profile,
    tissue_profile_from_mapping,
)
from .sensor import SensorConfig, TipSensor
from .simulator import SimConfig, TissueOutput, TissueSimulator, generalised_force, inserted_lengths_m

__all__ = [
    "AxialForces",
    "AxialModel",
    "Phase",
    "karnopp_friction_n",
    "stiffness_force_n",
    "BeamModel",
    "LateralModel",
    "LateralResult",
    "KarnoppParams",
    "Layer",
    "SlsParams",
    "StiffnessParams",
    "TissueProfile",
    "available_tissue_profiles",
    "load_tissue_profile",
    "tissue_profile_from_mapping",
    "SensorConfig",
    "TipSensor",
    "SimConfig",
    "TissueOutput",
    "TissueSimulator",
    "generalised_force",
    "inserted_lengths_m",
]
