"""Tissue profiles: layers along the insertion axis, validated into frozen dataclasses.

A tissue profile is a YAML file: the world x of the tissue surface, then layers
by depth past the surface, sorted and non-overlapping (gaps are free space).
Each layer carries its Eq 2.2 stiffness polynomial, puncture and cutting force
(Eq 2.4), the modified Karnopp friction of Eq 2.3 per metre of needle inside the
layer, and the standard-linear-solid lateral parameters of Eq 4.3 per metre of
needle. Every layer and the profile carry a ``source`` string.

Shipped profiles (``needle_core/tissue/profiles``): ``liver`` (the default) and
``skin_fat_muscle``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..errors import ConfigError
from ..profiles import _Reader

__all__ = [
    "StiffnessParams",
    "KarnoppParams",
    "SlsParams",
    "Layer",
    "TissueProfile",
    "TISSUE_PROFILE_DIR",
    "available_tissue_profiles",
    "load_tissue_profile",
    "tissue_profile_from_mapping",
]

TISSUE_PROFILE_DIR = Path(__file__).resolve().parent / "profiles"


@dataclass(frozen=True)
class StiffnessParams:
    """Pre-puncture capsule force a1 z + a2 z^2 (Eq 2.2), z the depth past contact (m)."""

    a1_n_per_m: float
    a2_n_per_m2: float


@dataclass(frozen=True)
class KarnoppParams:
    """Modified Karnopp friction (Eq 2.3), every force per metre of needle in the layer.

    ``c_n``/``d_n`` are the negative-velocity dynamic/static values (<= 0),
    ``c_p``/``d_p`` the positive ones (>= 0); ``b_n``/``b_p`` viscous damping
    (N s/m per m); ``dv_half_mps`` the half-width of the stiction band.
    """

    c_n_n_per_m: float
    c_p_n_per_m: float
    b_n_ns_per_m2: float
    b_p_ns_per_m2: float
    d_n_n_per_m: float
    d_p_n_per_m: float
    dv_half_mps: float


@dataclass(frozen=True)
class SlsParams:
    """Standard linear solid per metre of needle: spring E1 parallel to a Maxwell arm E2-eta."""

    e1_n_per_m2: float
    e2_n_per_m2: float
    eta_ns_per_m2: float

    @property
    def relaxation_time_s(self) -> float:
        """Maxwell-arm relaxation time eta / E2 (s); infinite without an arm."""
        return self.eta_ns_per_m2 / self.e2_n_per_m2 if self.e2_n_per_m2 > 0.0 else float("inf")


@dataclass(frozen=True)
class Layer:
    """One tissue layer between two depths past the surface (m)."""

    name: str
    start_depth_m: float
    end_depth_m: float
    stiffness: StiffnessParams
    puncture_force_n: float
    cutting_force_n: float
    friction: KarnoppParams
    lateral: SlsParams
    source: str

    @property
    def thickness_m(self) -> float:
        return self.end_depth_m - self.start_depth_m


@dataclass(frozen=True)
class TissueProfile:
    """A validated tissue: surface position (world x, m) and sorted layers."""

    name: str
    description: str
    surface_x_m: float
    layers: tuple[Layer, ...]
    source: str

    def layer_index_at(self, depth_m: float) -> int:
        """Index of the layer holding ``depth_m`` past the surface, -1 in a gap or outside."""
        for i, layer in enumerate(self.layers):
            if layer.start_depth_m <= depth_m < layer.end_depth_m:
                return i
        return -1


def _stiffness(r: _Reader) -> StiffnessParams:
    s = StiffnessParams(
        a1_n_per_m=r.number("a1_n_per_m", unit="N/m", minimum=0.0),
        a2_n_per_m2=r.number("a2_n_per_m2", unit="N/m^2", minimum=0.0),
    )
    r.check_unknown()
    return s


def _friction(r: _Reader) -> KarnoppParams:
    f = KarnoppParams(
        c_n_n_per_m=r.number("c_n_n_per_m", unit="N/m", maximum=0.0),
        c_p_n_per_m=r.number("c_p_n_per_m", unit="N/m", minimum=0.0),
        b_n_ns_per_m2=r.number("b_n_ns_per_m2", unit="N s/m^2", minimum=0.0),
        b_p_ns_per_m2=r.number("b_p_ns_per_m2", unit="N s/m^2", minimum=0.0),
        d_n_n_per_m=r.number("d_n_n_per_m", unit="N/m", maximum=0.0),
        d_p_n_per_m=r.number("d_p_n_per_m", unit="N/m", minimum=0.0),
        dv_half_mps=r.number("dv_half_mps", unit="m/s", above=0.0, maximum=1.0),
    )
    r.check_unknown()
    return f


def _lateral(r: _Reader) -> SlsParams:
    s = SlsParams(
        e1_n_per_m2=r.number("e1_n_per_m2", unit="N/m^2", minimum=0.0),
        e2_n_per_m2=r.number("e2_n_per_m2", unit="N/m^2", minimum=0.0),
        eta_ns_per_m2=r.number("eta_ns_per_m2", unit="N s/m^2", above=0.0),
    )
    r.check_unknown()
    return s


def tissue_profile_from_mapping(data: Mapping[str, Any]) -> TissueProfile:
    """Validate a parsed tissue profile mapping.

    Raises
    ------
    ConfigError
        Naming the dotted key (``layers[1].start_depth_m``), the value and what was expected.
    """
    r = _Reader(data)
    raw_layers = r.raw("layers")
    if not isinstance(raw_layers, list) or not raw_layers:
        raise ConfigError("layers", raw_layers, "a non-empty list of layers")
    layers: list[Layer] = []
    for i, item in enumerate(raw_layers):
        lr = _Reader(item, f"layers[{i}].")
        start = lr.number("start_depth_m", unit="m", minimum=0.0, maximum=1.0)
        end = lr.number("end_depth_m", unit="m", maximum=1.0)
        if not end > start:
            raise ConfigError(f"layers[{i}].end_depth_m", end, f"a depth > start_depth_m = {start:g} m")
        if layers and start < layers[-1].end_depth_m:
            prev = layers[-1]
            what = "overlaps" if start >= prev.start_depth_m else "is out of order with"
            raise ConfigError(
                f"layers[{i}].start_depth_m",
                start,
                f">= layers[{i - 1}].end_depth_m = {prev.end_depth_m:g} m (layer {what} '{prev.name}';"
                " layers must be sorted by depth and must not overlap)",
            )
        layer = Layer(
            name=lr.text("name"),
            start_depth_m=start,
            end_depth_m=end,
            stiffness=_stiffness(lr.sub("stiffness")),
            puncture_force_n=lr.number("puncture_force_n", unit="N", minimum=0.0),
            cutting_force_n=lr.number("cutting_force_n", unit="N", minimum=0.0),
            friction=_friction(lr.sub("friction")),
            lateral=_lateral(lr.sub("lateral")),
            source=lr.text("source"),
        )
        if layer.puncture_force_n > 0.0 and layer.stiffness.a1_n_per_m == 0.0 and layer.stiffness.a2_n_per_m2 == 0.0:
            raise ConfigError(
                f"layers[{i}].stiffness", 0.0, "a1_n_per_m or a2_n_per_m2 > 0 when puncture_force_n > 0"
            )
        lr.check_unknown()
        layers.append(layer)
    profile = TissueProfile(
        name=r.text("name"),
        description=r.text("description", default=""),
        surface_x_m=r.number("surface_x_m", unit="m", minimum=-10.0, maximum=10.0),
        layers=tuple(layers),
        source=r.text("source"),
    )
    r.check_unknown()
    return profile


def available_tissue_profiles() -> tuple[str, ...]:
    """Names of the tissue profiles shipped with the core."""
    return tuple(sorted(p.stem for p in TISSUE_PROFILE_DIR.glob("*.yaml")))


def load_tissue_profile(name_or_path: str | Path) -> TissueProfile:
    """Load a shipped tissue profile by name, or a tissue profile file by path.

    Raises
    ------
    ConfigError
        Unknown name, unreadable YAML or an invalid value.
    """
    p = Path(name_or_path)
    if p.suffix not in (".yaml", ".yml"):
        p = TISSUE_PROFILE_DIR / f"{name_or_path}.yaml"
    if not p.is_file():
        raise ConfigError(
            "tissue_profile", str(name_or_path), f"one of {', '.join(available_tissue_profiles())} or a .yaml path"
        )
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError("tissue_profile", str(p), f"valid YAML ({exc})") from None
    return tissue_profile_from_mapping(data)
