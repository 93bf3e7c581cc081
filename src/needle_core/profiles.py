"""Rig profiles: the geometry, mass, limits, motors and mechanism of one needle.

A profile is a YAML file validated once, on load, into frozen dataclasses. Every
error names the dotted key, the value and the expected unit or range. Values are
SI throughout and every key carries its unit in its name (``_m``, ``_rad``,
``_kg``, ``_s``, ``_n``, ``_nm``).

Two profiles ship in ``needle_core/profiles``:

``thesis4``
    Ch 3's model: a carrier plus three revolute links, every link 0.05 m, a 5 cm
    stroke, joints driven independently (the thesis's Eq 3.8 example).
``prototype``
    Ch 5-6's device: a carrier plus two revolute links, 0.20 m in all, one
    swim-wave motor coupling both joints through the closed-loop bar mechanism.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml
from numpy.typing import NDArray

from .errors import ConfigError

__all__ = [
    "Geometry",
    "Material",
    "Limits",
    "TimingRules",
    "MotorProfile",
    "MechanismProfile",
    "RigProfile",
    "PROFILE_DIR",
    "available_profiles",
    "load_profile",
    "profile_from_mapping",
    "joint_names",
]

PROFILE_DIR = Path(__file__).resolve().parent / "profiles"


def joint_names(n_revolute: int) -> tuple[str, ...]:
    """Joint names of a rig: ``insertion`` then ``theta2``, ``theta3``, ...

    Parameters
    ----------
    n_revolute : int
        Number of revolute joints.

    Returns
    -------
    tuple of str
        ``("insertion", "theta2", ..., f"theta{n_revolute + 1}")``, the thesis's
        q = [x, theta2, theta3, ...].
    """
    return ("insertion",) + tuple(f"theta{i + 2}" for i in range(n_revolute))


@dataclass(frozen=True)
class Geometry:
    """Lengths and cross-section of the needle's links (m)."""

    carrier_length_m: float
    link_lengths_m: tuple[float, ...]
    section_width_m: float
    section_thickness_m: float

    @property
    def n_revolute(self) -> int:
        return len(self.link_lengths_m)

    @property
    def lengths_m(self) -> NDArray[np.float64]:
        """Carrier length followed by every revolute link's length, shape (n+1,)."""
        return np.array((self.carrier_length_m,) + self.link_lengths_m, dtype=np.float64)

    @property
    def section_area_m2(self) -> float:
        return self.section_width_m * self.section_thickness_m

    @property
    def second_moment_m4(self) -> float:
        """Second moment of area for bending in the plane of motion (m^4).

        The in-plane dimension is the width, so I = t w^3 / 12.
        """
        return self.section_thickness_m * self.section_width_m**3 / 12.0


@dataclass(frozen=True)
class Material:
    density_kg_per_m3: float
    youngs_modulus_pa: float


@dataclass(frozen=True)
class Limits:
    """Joint-space limits, one entry per joint in ``joint_names`` order."""

    position_min: tuple[float, ...]
    position_max: tuple[float, ...]
    velocity_max: tuple[float, ...]
    acceleration_max: tuple[float, ...]

    def as_arrays(self) -> tuple[NDArray[np.float64], ...]:
        return tuple(
            np.asarray(v, dtype=np.float64)
            for v in (self.position_min, self.position_max, self.velocity_max, self.acceleration_max)
        )


@dataclass(frozen=True)
class TimingRules:
    """Step/direction timing rules of one driver (s), with their source."""

    min_pulse_width_s: float
    min_step_spacing_s: float
    dir_setup_s: float
    dir_hold_s: float
    source: str


@dataclass(frozen=True)
class MotorProfile:
    """One stepper motor with its driver and transmission.

    ``units_per_full_step`` is the joint-space travel of one full step: metres
    for the forward stage, motor radians for the swim-wave motor.
    """

    motor: str
    driver: str
    full_step_rad: float
    microsteps: int
    units_per_full_step: float
    max_step_rate_hz: float
    max_accel_steps_per_s2: float
    holding_torque_nm: float
    timing: TimingRules
    lead_m: float = 0.0
    screw_efficiency: float = 0.0
    thrust_model: str = "torque"
    thesis_thrust_n: float = 0.0
    command_unit_rad: float = 0.0

    @property
    def units_per_step(self) -> float:
        """Joint-space travel of one (micro)step."""
        return self.units_per_full_step / self.microsteps

    @property
    def thrust_n(self) -> float:
        """Axial force the stage can push against before it loses steps (N).

        ``torque``: F = 2 pi eta T / lead from the holding torque. ``thesis_literal``:
        Table 6.1's "Possible Thrust 0.53N" read as a force.
        """
        if self.thrust_model == "thesis_literal":
            return self.thesis_thrust_n
        if self.lead_m <= 0.0:
            return math.inf
        return 2.0 * math.pi * self.screw_efficiency * self.holding_torque_nm / self.lead_m


@dataclass(frozen=True)
class MechanismProfile:
    """The closed-loop bar mechanism (or none, for independent joints).

    ``kind`` is ``independent`` (every revolute joint has its own actuator, the
    thesis's Ch 3 model) or ``bar_linkage`` (one swim-wave motor drives all
    revolute joints through push-pull bars).
    """

    kind: str
    crank_radius_m: float = 0.0
    moment_arm_m: float = 0.0
    joint_ratios: tuple[float, ...] = ()
    calibration_gain: float = 1.0
    backlash_rad: float = 0.0
    tolerance_rad: float = 1e-4
    calibration_source: str = ""


@dataclass(frozen=True)
class RigProfile:
    """A whole rig, validated. See the module docstring."""

    name: str
    description: str
    geometry: Geometry
    material: Material
    carrier_extra_mass_kg: float
    limits: Limits
    stage: MotorProfile
    swim: MotorProfile
    mechanism: MechanismProfile
    gravity_mps2: float
    source: Mapping[str, str] = field(default_factory=dict)

    @property
    def n_revolute(self) -> int:
        return self.geometry.n_revolute

    @property
    def n_joints(self) -> int:
        return self.geometry.n_revolute + 1

    @property
    def joint_names(self) -> tuple[str, ...]:
        return joint_names(self.geometry.n_revolute)

    @property
    def link_masses_kg(self) -> NDArray[np.float64]:
        """Mass of the carrier (with any payload) and of every revolute link (kg)."""
        g = self.geometry
        m = g.lengths_m * g.section_area_m2 * self.material.density_kg_per_m3
        m[0] += self.carrier_extra_mass_kg
        return m

    @property
    def link_inertias_kgm2(self) -> NDArray[np.float64]:
        """Each revolute link's rotational inertia about its centre, m L^2 / 12."""
        m = self.link_masses_kg[1:]
        lengths = self.geometry.lengths_m[1:]
        return m * lengths**2 / 12.0

    @property
    def flexural_rigidity_nm2(self) -> float:
        """EI of the links for in-plane bending (N m^2)."""
        return self.material.youngs_modulus_pa * self.geometry.second_moment_m4

    @property
    def coupled(self) -> bool:
        return self.mechanism.kind == "bar_linkage"


# --------------------------------------------------------------------------- loading


class _Reader:
    """Reads typed values out of a nested mapping, naming the dotted key on error."""

    def __init__(self, data: Mapping[str, Any], prefix: str = "") -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(prefix.rstrip(".") or "<root>", data, "a mapping")
        self._data = data
        self._prefix = prefix
        self._seen: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self._prefix}{name}"

    def sub(self, name: str) -> "_Reader":
        self._seen.add(name)
        if name not in self._data:
            raise ConfigError(self.key(name), None, "a mapping (missing)")
        return _Reader(self._data[name], f"{self.key(name)}.")

    def has(self, name: str) -> bool:
        return name in self._data

    def raw(self, name: str, default: Any = ...) -> Any:
        self._seen.add(name)
        if name not in self._data:
            if default is ...:
                raise ConfigError(self.key(name), None, "a value (missing)")
            return default
        return self._data[name]

    def number(
        self,
        name: str,
        *,
        unit: str,
        default: float | None = None,
        above: float | None = None,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> float:
        v = _coerce_number(self.raw(name, ... if default is None else default))
        expected = _range_text(unit, above, minimum, maximum)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(self.key(name), v, expected)
        f = float(v)
        if not math.isfinite(f):
            raise ConfigError(self.key(name), v, expected)
        if above is not None and not f > above:
            raise ConfigError(self.key(name), v, expected)
        if minimum is not None and f < minimum:
            raise ConfigError(self.key(name), v, expected)
        if maximum is not None and f > maximum:
            raise ConfigError(self.key(name), v, expected)
        return f

    def integer(self, name: str, *, minimum: int, default: int | None = None) -> int:
        v = self.raw(name, ... if default is None else default)
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise ConfigError(self.key(name), v, f"an integer >= {minimum}")
        return int(v)

    def text(self, name: str, *, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        v = self.raw(name, ... if default is None else default)
        if not isinstance(v, str):
            raise ConfigError(self.key(name), v, "a string")
        if choices and v not in choices:
            raise ConfigError(self.key(name), v, f"one of {', '.join(choices)}")
        return v

    def numbers(
        self, name: str, *, unit: str, length: int | None = None, above: float | None = None
    ) -> tuple[float, ...]:
        v = self.raw(name)
        what = f"a list of {length if length is not None else 'one or more'} numbers ({unit})"
        if above is not None:
            what += f", each > {above:g}"
        if not isinstance(v, (list, tuple)) or (length is not None and len(v) != length) or not v:
            raise ConfigError(self.key(name), v, what)
        out = []
        for i, x in enumerate(v):
            x = _coerce_number(x)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                raise ConfigError(f"{self.key(name)}[{i}]", x, what)
            if above is not None and not float(x) > above:
                raise ConfigError(f"{self.key(name)}[{i}]", x, what)
            out.append(float(x))
        return tuple(out)

    def check_unknown(self) -> None:
        unknown = sorted(set(self._data) - self._seen)
        if unknown:
            raise ConfigError(self.key(unknown[0]), self._data[unknown[0]], "no such key")


def _coerce_number(v: Any) -> Any:
    """PyYAML (YAML 1.1) reads ``7.0e10`` as a string; accept such numerals."""
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return v
    return v


def _range_text(unit: str, above: float | None, minimum: float | None, maximum: float | None) -> str:
    parts = [f"a number in {unit}"]
    if above is not None:
        parts.append(f"> {above:g}")
    if minimum is not None:
        parts.append(f">= {minimum:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    return " ".join(parts[:1]) + (" " + " and ".join(parts[1:]) if len(parts) > 1 else "")


def _timing(r: _Reader) -> TimingRules:
    t = TimingRules(
        min_pulse_width_s=r.number("min_pulse_width_s", unit="s", above=0.0),
        min_step_spacing_s=r.number("min_step_spacing_s", unit="s", above=0.0),
        dir_setup_s=r.number("dir_setup_s", unit="s", minimum=0.0),
        dir_hold_s=r.number("dir_hold_s", unit="s", minimum=0.0),
        source=r.text("source"),
    )
    r.check_unknown()
    return t


def _motor(r: _Reader, *, linear: bool) -> MotorProfile:
    full_step_rad = math.radians(r.number("full_step_deg", unit="deg", above=0.0, maximum=90.0))
    unit_key = "travel_per_full_step_m" if linear else "motor_rad_per_full_step"
    if linear:
        units = r.number(unit_key, unit="m", above=0.0, maximum=0.01)
    else:
        units = full_step_rad
    m = MotorProfile(
        motor=r.text("motor"),
        driver=r.text("driver"),
        full_step_rad=full_step_rad,
        microsteps=r.integer("microsteps", minimum=1),
        units_per_full_step=units,
        max_step_rate_hz=r.number("max_step_rate_hz", unit="Hz", above=0.0),
        max_accel_steps_per_s2=r.number("max_accel_steps_per_s2", unit="steps/s^2", above=0.0),
        holding_torque_nm=r.number("holding_torque_nm", unit="N m", above=0.0),
        timing=_timing(r.sub("timing")),
        lead_m=r.number("lead_m", unit="m", minimum=0.0, default=0.0) if linear else 0.0,
        screw_efficiency=(
            r.number("screw_efficiency", unit="1", minimum=0.0, maximum=1.0, default=0.0) if linear else 0.0
        ),
        thrust_model=(
            r.text("thrust_model", default="torque", choices=("torque", "thesis_literal")) if linear else "torque"
        ),
        thesis_thrust_n=r.number("thesis_thrust_n", unit="N", minimum=0.0, default=0.0) if linear else 0.0,
        command_unit_rad=(
            0.0 if linear else math.radians(r.number("command_unit_deg", unit="deg", above=0.0, default=1.8))
        ),
    )
    r.raw("source", "")
    r.check_unknown()
    return m


def profile_from_mapping(data: Mapping[str, Any]) -> RigProfile:
    """Validate a parsed profile mapping into a :class:`RigProfile`.

    Raises
    ------
    ConfigError
        Naming the dotted key, the value and the expected unit or range.
    """
    r = _Reader(data)
    g = r.sub("geometry")
    geometry = Geometry(
        carrier_length_m=g.number("carrier_length_m", unit="m", above=0.0, maximum=2.0),
        link_lengths_m=g.numbers("link_lengths_m", unit="m", above=0.0),
        section_width_m=g.number("section_width_m", unit="m", above=0.0, maximum=0.5),
        section_thickness_m=g.number("section_thickness_m", unit="m", above=0.0, maximum=0.5),
    )
    g.check_unknown()
    n = geometry.n_revolute + 1
    mat = r.sub("material")
    material = Material(
        density_kg_per_m3=mat.number("density_kg_per_m3", unit="kg/m^3", above=0.0, maximum=25000.0),
        youngs_modulus_pa=mat.number("youngs_modulus_pa", unit="Pa", above=0.0),
    )
    mat.raw("source", "")
    mat.check_unknown()
    lim = r.sub("limits")
    limits = Limits(
        position_min=lim.numbers("position_min", unit="m, rad", length=n),
        position_max=lim.numbers("position_max", unit="m, rad", length=n),
        velocity_max=lim.numbers("velocity_max", unit="m/s, rad/s", length=n, above=0.0),
        acceleration_max=lim.numbers("acceleration_max", unit="m/s^2, rad/s^2", length=n, above=0.0),
    )
    lim.check_unknown()
    for i, (lo, hi) in enumerate(zip(limits.position_min, limits.position_max)):
        if not lo < hi:
            raise ConfigError(f"limits.position_max[{i}]", hi, f"a number > position_min[{i}] = {lo:g}")
    if limits.position_min[0] < 0.0:
        raise ConfigError("limits.position_min[0]", limits.position_min[0], "insertion >= 0 m")
    mech = r.sub("mechanism")
    kind = mech.text("kind", choices=("independent", "bar_linkage"))
    if kind == "bar_linkage":
        ratios = mech.numbers("joint_ratios", unit="1", length=geometry.n_revolute, above=0.0)
        mechanism = MechanismProfile(
            kind=kind,
            crank_radius_m=mech.number("crank_radius_m", unit="m", above=0.0, maximum=0.1),
            moment_arm_m=mech.number("moment_arm_m", unit="m", above=0.0, maximum=0.1),
            joint_ratios=ratios,
            calibration_gain=mech.number("calibration_gain", unit="1", above=0.0, default=1.0),
            backlash_rad=mech.number("backlash_rad", unit="rad (motor)", minimum=0.0, default=0.0),
            tolerance_rad=mech.number("tolerance_rad", unit="rad", above=0.0, default=1e-4),
            calibration_source=mech.text("calibration_source", default=""),
        )
    else:
        mechanism = MechanismProfile(kind=kind, tolerance_rad=mech.number("tolerance_rad", unit="rad", above=0.0, default=1e-4))
    mech.raw("source", "")
    mech.check_unknown()
    profile = RigProfile(
        name=r.text("name"),
        description=r.text("description", default=""),
        geometry=geometry,
        material=material,
        carrier_extra_mass_kg=r.number("carrier_extra_mass_kg", unit="kg", minimum=0.0, default=0.0),
        limits=limits,
        stage=_motor(r.sub("stage"), linear=True),
        swim=_motor(r.sub("swim"), linear=False),
        mechanism=mechanism,
        gravity_mps2=r.number("gravity_mps2", unit="m/s^2", minimum=0.0, maximum=20.0, default=0.0),
        source=_source_map(r.raw("source", {})),
    )
    r.check_unknown()
    return profile


def _source_map(v: Any) -> dict[str, str]:
    """The top-level ``source`` notes: a mapping of key to citation text (or absent)."""
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise ConfigError("source", v, "a mapping of key to citation text")
    return {str(k): str(x) for k, x in v.items()}


def available_profiles() -> tuple[str, ...]:
    """Names of the profiles shipped with the core."""
    return tuple(sorted(p.stem for p in PROFILE_DIR.glob("*.yaml")))


def load_profile(name_or_path: str | Path) -> RigProfile:
    """Load a shipped profile by name, or a profile file by path.

    Raises
    ------
    ConfigError
        Unknown profile, unreadable YAML or an invalid value.
    """
    p = Path(name_or_path)
    if p.suffix not in (".yaml", ".yml"):
        p = PROFILE_DIR / f"{name_or_path}.yaml"
    if not p.is_file():
        raise ConfigError("profile", str(name_or_path), f"one of {', '.join(available_profiles())} or a .yaml path")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError("profile", str(p), f"valid YAML ({exc})") from None
    return profile_from_mapping(data)
