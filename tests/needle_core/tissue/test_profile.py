"""Tissue profile loading and validation."""

from __future__ import annotations

import copy

import pytest
import yaml

from needle_core.errors import ConfigError
from needle_core.tissue.profile import (
    TISSUE_PROFILE_DIR,
    available_tissue_profiles,
    load_tissue_profile,
    tissue_profile_from_mapping,
)


def _liver_data() -> dict:
    return yaml.safe_load((TISSUE_PROFILE_DIR / "liver.yaml").read_text(encoding="utf-8"))


def test_shipped_profiles_load_and_carry_sources() -> None:
    assert {"liver", "skin_fat_muscle"} <= set(available_tissue_profiles())
    for name in available_tissue_profiles():
        p = load_tissue_profile(name)
        assert p.source
        assert all(layer.source for layer in p.layers)


def test_liver_default_matches_the_thesis_cutting_force_and_prototype_geometry() -> None:
    p = load_tissue_profile("liver")
    # Ch 5.3: 0.94 N cutting force (Okamura et al. 2004) after puncture.
    assert [layer.name for layer in p.layers] == ["capsule", "parenchyma"]
    assert p.layers[1].cutting_force_n == 0.94
    assert "Okamura" in p.layers[1].source
    # The prototype's tip is at 0.20 m at zero insertion; the surface lies just ahead of it.
    assert 0.20 < p.surface_x_m <= 0.21
    assert p.layers[0].puncture_force_n > p.layers[1].cutting_force_n


def test_layer_lookup_by_depth() -> None:
    p = load_tissue_profile("skin_fat_muscle")
    assert p.layer_index_at(-0.001) == -1
    assert p.layer_index_at(0.001) == 0
    assert p.layer_index_at(0.005) == 1
    assert p.layer_index_at(0.02) == 2
    assert p.layer_index_at(0.5) == -1


def test_negative_stiffness_is_rejected_naming_key_value_and_limit() -> None:
    data = _liver_data()
    data["layers"][0]["stiffness"]["a1_n_per_m"] = -5.0
    with pytest.raises(ConfigError) as e:
        tissue_profile_from_mapping(data)
    assert e.value.field == "layers[0].stiffness.a1_n_per_m"
    assert e.value.value == -5.0
    assert ">= 0" in e.value.expected


def test_overlapping_layers_are_rejected() -> None:
    data = _liver_data()
    data["layers"][1]["start_depth_m"] = 0.0002
    with pytest.raises(ConfigError) as e:
        tissue_profile_from_mapping(data)
    assert e.value.field == "layers[1].start_depth_m"
    assert "overlap" in str(e.value)


def test_unsorted_layers_are_rejected() -> None:
    data = _liver_data()
    data["layers"] = list(reversed(data["layers"]))
    with pytest.raises(ConfigError) as e:
        tissue_profile_from_mapping(data)
    assert e.value.field == "layers[1].start_depth_m"
    assert "sorted" in str(e.value)


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("layers", 0, "end_depth_m"), 0.0, "layers[0].end_depth_m"),
        (("layers", 0, "friction", "c_p_n_per_m"), -1.0, "layers[0].friction.c_p_n_per_m"),
        (("layers", 0, "friction", "d_n_n_per_m"), 3.0, "layers[0].friction.d_n_n_per_m"),
        (("layers", 0, "lateral", "eta_ns_per_m2"), 0.0, "layers[0].lateral.eta_ns_per_m2"),
        (("layers", 1, "cutting_force_n"), "lots", "layers[1].cutting_force_n"),
        (("surface_x_m",), float("nan"), "surface_x_m"),
    ],
)
def test_bad_values_name_their_key(path: tuple, value: object, field: str) -> None:
    data = copy.deepcopy(_liver_data())
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(ConfigError) as e:
        tissue_profile_from_mapping(data)
    assert e.value.field == field


def test_unknown_key_and_missing_source_are_rejected() -> None:
    data = _liver_data()
    data["layers"][0]["colour"] = "red"
    with pytest.raises(ConfigError) as e:
        tissue_profile_from_mapping(data)
    assert e.value.field == "layers[0].colour"
    data = _liver_data()
    del data["layers"][1]["source"]
    with pytest.raises(ConfigError) as e:
        tissue_profile_from_mapping(data)
    assert e.value.field == "layers[1].source"


def test_membrane_without_stiffness_is_rejected() -> None:
    data = _liver_data()
    data["layers"][0]["stiffness"] = {"a1_n_per_m": 0.0, "a2_n_per_m2": 0.0}
    with pytest.raises(ConfigError) as e:
        tissue_profile_from_mapping(data)
    assert e.value.field == "layers[0].stiffness"


def test_unknown_profile_name_lists_the_choices() -> None:
    with pytest.raises(ConfigError) as e:
        load_tissue_profile("spleen")
    assert "liver" in e.value.expected
