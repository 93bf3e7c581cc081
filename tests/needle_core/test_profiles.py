"""Profile loading and validation: every bad value names its dotted key, the value and the range."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from needle_core.errors import ConfigError
from needle_core.profiles import PROFILE_DIR, available_profiles, joint_names, load_profile, profile_from_mapping

RHO = 2700.0  # kg/m^3, aluminium (thesis-notes 7: "2.7 kg/mm^3" read as 2700 kg/m^3)
SECTION = 0.007 * 0.015  # 7 mm x 15 mm


def _raw(name: str) -> dict[str, Any]:
    data = yaml.safe_load((PROFILE_DIR / f"{name}.yaml").read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def _set(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(data)
    node = out
    keys = dotted.split(".")
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return out


def test_shipped_profiles_load() -> None:
    assert set(available_profiles()) >= {"thesis4", "prototype"}
    t4 = load_profile("thesis4")
    assert t4.n_revolute == 3 and t4.n_joints == 4 and not t4.coupled
    assert t4.joint_names == ("insertion", "theta2", "theta3", "theta4")
    np.testing.assert_allclose(t4.geometry.lengths_m, [0.05, 0.05, 0.05, 0.05])
    proto = load_profile("prototype")
    assert proto.n_revolute == 2 and proto.coupled
    assert float(np.sum(proto.geometry.lengths_m)) == pytest.approx(0.20, abs=1e-12)
    assert joint_names(2) == ("insertion", "theta2", "theta3")


def test_masses_from_density_and_section() -> None:
    t4 = load_profile("thesis4")
    # 2700 kg/m^3 x 0.05 m x 7 mm x 15 mm = 14.175 g per link
    np.testing.assert_allclose(t4.link_masses_kg, [0.014175] * 4, rtol=1e-12)
    np.testing.assert_allclose(t4.link_inertias_kgm2, [0.014175 * 0.05**2 / 12] * 3, rtol=1e-12)
    proto = load_profile("prototype")
    per_link = RHO * SECTION * 0.20 / 3  # 18.9 g
    np.testing.assert_allclose(proto.link_masses_kg, [per_link] * 3, rtol=1e-12)
    assert float(np.sum(proto.link_masses_kg)) == pytest.approx(0.0567, rel=1e-12)


def test_carrier_payload_adds_to_the_carrier_only() -> None:
    data = _set(_raw("thesis4"), "carrier_extra_mass_kg", 0.1)
    p = profile_from_mapping(data)
    assert p.link_masses_kg[0] == pytest.approx(0.114175, rel=1e-12)
    np.testing.assert_allclose(p.link_masses_kg[1:], [0.014175] * 3, rtol=1e-12)


def test_load_by_path(tmp_path: Path) -> None:
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(_set(_raw("thesis4"), "name", "mine")), encoding="utf-8")
    assert load_profile(path).name == "mine"


@pytest.mark.parametrize(
    ("dotted", "value", "key", "expected"),
    [
        ("geometry.carrier_length_m", -0.05, "geometry.carrier_length_m", "m > 0"),
        ("geometry.section_width_m", math.nan, "geometry.section_width_m", "m > 0"),
        ("geometry.link_lengths_m", [0.05, -0.01, 0.05], "geometry.link_lengths_m[1]", "each > 0"),
        ("geometry.link_lengths_m", [0.05, math.nan, 0.05], "geometry.link_lengths_m[1]", "(m)"),
        ("material.density_kg_per_m3", 0.0, "material.density_kg_per_m3", "kg/m^3 > 0"),
        ("limits.position_min", [0.0, -0.5, -0.5], "limits.position_min", "a list of 4 numbers"),
        ("limits.velocity_max", [0.02, 0.5, 0.5, 0.5, 0.5], "limits.velocity_max", "a list of 4 numbers"),
        ("limits.position_max", [0.05, 0.5, -0.5, 0.5], "limits.position_max[2]", "> position_min[2]"),
        ("limits.position_max", [0.0, 0.5, 0.5, 0.5], "limits.position_max[0]", "> position_min[0]"),
        ("limits.position_min", [-0.01, -0.5, -0.5, -0.5], "limits.position_min[0]", "insertion >= 0 m"),
        ("stage.microsteps", 0, "stage.microsteps", "integer >= 1"),
        ("gravity_mps2", -9.81, "gravity_mps2", "m/s^2 >= 0"),
        ("mechanism.kind", "gears", "mechanism.kind", "one of independent, bar_linkage"),
        ("stage.timing.min_pulse_width_s", 0.0, "stage.timing.min_pulse_width_s", "s > 0"),
    ],
)
def test_bad_value_names_key_value_and_range(dotted: str, value: Any, key: str, expected: str) -> None:
    data = _set(_raw("thesis4"), dotted, value)
    with pytest.raises(ConfigError) as info:
        profile_from_mapping(data)
    err = info.value
    assert err.field == key
    msg = str(err)
    assert msg.startswith(f"{key}: got ")
    assert expected in msg
    shown = repr(err.value)
    assert shown in msg


def test_bad_joint_ratio_length_on_the_coupled_profile() -> None:
    data = _set(_raw("prototype"), "mechanism.joint_ratios", [1.0])
    with pytest.raises(ConfigError, match=r"mechanism\.joint_ratios: got \[1\.0\], expected a list of 2 numbers"):
        profile_from_mapping(data)


def test_unknown_key_is_named_with_its_path() -> None:
    data = _set(_raw("thesis4"), "geometry.link_length_mm", 50)
    with pytest.raises(ConfigError, match=r"geometry\.link_length_mm: got 50, expected no such key"):
        profile_from_mapping(data)
    with pytest.raises(ConfigError, match=r"^colour: got 'red', expected no such key"):
        profile_from_mapping(_set(_raw("thesis4"), "colour", "red"))


def test_missing_key_is_named() -> None:
    data = _raw("thesis4")
    del data["geometry"]["link_lengths_m"]
    with pytest.raises(ConfigError, match=r"geometry\.link_lengths_m: got None, expected a value \(missing\)"):
        profile_from_mapping(data)


def test_unknown_profile_name_lists_the_shipped_ones() -> None:
    with pytest.raises(ConfigError) as info:
        load_profile("thesis5")
    assert info.value.field == "profile"
    assert "'thesis5'" in str(info.value)
    assert "prototype" in str(info.value) and "thesis4" in str(info.value)


def test_yaml_exponent_strings_are_numbers() -> None:
    # PyYAML reads 7.0e10 (no sign in the exponent) as a string.
    data = _set(_raw("thesis4"), "material.youngs_modulus_pa", "7.0e10")
    assert profile_from_mapping(data).material.youngs_modulus_pa == 7.0e10


def test_top_level_source_must_be_a_mapping() -> None:
    data = _set(_raw("thesis4"), "source", "Ch 3")
    with pytest.raises(ConfigError, match=r"^source: got 'Ch 3', expected a mapping"):
        profile_from_mapping(data)
    assert profile_from_mapping(_set(_raw("thesis4"), "source", {"geometry": "Eq 3.10"})).source == {"geometry": "Eq 3.10"}
