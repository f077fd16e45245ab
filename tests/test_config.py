"""Configuration: defaults, YAML mirroring, merging order and validation errors."""

from __future__ import annotations

import dataclasses
import re
import typing

import pytest

from needle_gym.config import (
    MEDIA,
    STAGES,
    SimConfig,
    config_dir,
    from_dict,
    load_config,
    read_yaml,
    to_dict,
)
from needle_gym.config_fields import merge


def test_default_yaml_mirrors_dataclass_defaults():
    assert to_dict(from_dict(read_yaml(config_dir() / "default.yaml"))) == to_dict(SimConfig())


def test_every_stage_section_is_in_default_yaml():
    assert set(STAGES) <= set(read_yaml(config_dir() / "default.yaml"))


@pytest.mark.parametrize("medium", MEDIA)
def test_each_medium_loads_and_names_itself(medium):
    cfg = load_config(medium=medium)
    assert cfg.medium == medium
    fluid = medium in ("water", "water_ethanol")
    assert (cfg.tissue.material == "fluid") == fluid


def test_soft_media_moduli_lie_in_the_phantom_literature_range():
    for medium in ("gelatin", "agar", "gelatin_agar"):
        assert 5.0 <= load_config(medium=medium).tissue.youngs_modulus_kpa <= 200.0


def test_merge_order_default_then_medium_then_overrides():
    agar = load_config(medium="agar")
    assert agar.tissue.youngs_modulus_kpa != SimConfig().tissue.youngs_modulus_kpa
    over = load_config(medium="agar", tissue={"youngs_modulus_kpa": 40})
    assert over.tissue.youngs_modulus_kpa == 40.0
    # the override touched one key only: the medium's other values survive
    assert over.tissue.density_kg_m3 == agar.tissue.density_kg_m3
    assert over.needle == agar.needle


def test_yaml_file_merges_between_medium_and_keywords(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("tissue:\n  poisson_ratio: 0.3\n  nodes_along: 7\n")
    cfg = load_config(medium="gelatin", path=path, tissue={"nodes_along": 9})
    assert cfg.tissue.poisson_ratio == 0.3
    assert cfg.tissue.nodes_along == 9


def test_configs_are_frozen():
    cfg = load_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.tissue.youngs_modulus_kpa = 1.0  # type: ignore[misc]


def test_replace_validates_too():
    cfg = load_config().replace(tissue={"nodes_along": 7, "nodes_across": 7})
    assert (cfg.tissue.nodes_along, cfg.tissue.nodes_across) == (7, 7)
    with pytest.raises(ValueError, match="tissue.nodes_across"):
        cfg.replace(tissue={"nodes_across": 1})


def test_replace_is_the_full_rebuild():
    """Only the overridden sections are rebuilt: the same config as merging and validating all."""
    base = load_config()
    overrides = {"tissue": {"youngs_modulus_kpa": 12.5, "poisson_ratio": 0.3},
                 "geometry": {"insertion_angle_deg": 40.0, "target_mm": [30.0, 25.0]},
                 "env": {"latency_frames": 2}, "dt_s": 0.04}  # fmt: skip
    fast = base.replace(**overrides)
    assert fast == from_dict(merge(to_dict(base), overrides))
    assert to_dict(fast) == to_dict(from_dict(merge(to_dict(base), overrides)))
    assert fast.needle is base.needle  # kept, not rebuilt
    whole = base.replace(tracker=dataclasses.replace(base.tracker, gate_chi2=9.0), dt_s=0.04)
    assert whole == from_dict(merge(to_dict(base), {"tracker": {"gate_chi2": 9.0}, "dt_s": 0.04}))
    with pytest.raises(ValueError, match=r"env.target_depth_range_mm"):
        base.replace(env={"target_depth_range_mm": [30.0, 10.0]})  # low > high
    with pytest.raises(ValueError, match="unknown key"):
        base.replace(nonsense={"a": 1})


@pytest.mark.parametrize(
    ("overrides", "key", "fragment"),
    [
        ({"tissue": {"poisson_ratio": 0.5}}, "tissue.poisson_ratio", "[0, 0.5)"),
        ({"tissue": {"youngs_modulus_kpa": -3.0}}, "tissue.youngs_modulus_kpa", "[1, 500]"),
        ({"tissue": {"nodes_along": 1}}, "tissue.nodes_along", "[2, 400]"),
        ({"tissue": {"nodes_across": 2.5}}, "tissue.nodes_across", "integer"),
        ({"tissue": {"plane": "membrane"}}, "tissue.plane", "'strain'"),
        ({"tissue": {"bogus_key": 1}}, "tissue.bogus_key", "allowed keys"),
        ({"needle": {"max_speed_mm_s": "fast"}}, "needle.max_speed_mm_s", "number"),
        ({"needle": {"puncture_force_n": float("nan")}}, "needle.puncture_force_n", "range"),
        ({"geometry": {"entry_mm": [1.0]}}, "geometry.entry_mm", "2 numbers"),
        ({"out_of_plane": {"duration_range_s": [3.0, 1.0]}}, "duration_range_s", "low <= high"),
        ({"tissue": {"material": True}}, "tissue.material", "one of"),
        ({"dt_s": 0.0}, "dt_s", "out of range"),
    ],
)
def test_bad_values_raise_one_clear_error(overrides, key, fragment):
    with pytest.raises(ValueError) as err:
        load_config(**overrides)
    assert key in str(err.value)
    assert fragment in str(err.value)


# fields whose name reads like a range but that hold one number (a display's dynamic range)
SCALARS_NAMED_RANGE = {("ultrasound", "dynamic_range_db")}


def _range_fields() -> list[tuple[str, str]]:
    """Every (section, field) named as a [low, high] pair: *_range or *_range_<unit>."""
    return [
        (section, f.name)
        for section, cls in STAGES.items()
        for f in dataclasses.fields(cls)
        if re.search(r"_range(_|$)", f.name) and (section, f.name) not in SCALARS_NAMED_RANGE
    ]


RANGE_FIELDS = _range_fields()


def test_range_fields_are_found_by_their_names():
    named = {("env", "modulus_scale_range"), ("env", "poisson_range"), ("localizer", "alpha_range")}
    assert named <= set(RANGE_FIELDS)
    assert ("out_of_plane", "duration_range_s") in RANGE_FIELDS
    for section, name in SCALARS_NAMED_RANGE:
        assert typing.get_type_hints(STAGES[section])[name] is float


@pytest.mark.parametrize(("section", "name"), RANGE_FIELDS, ids=[n for _, n in RANGE_FIELDS])
def test_every_range_is_a_pair_of_numbers_with_a_proper_default(section, name):
    # a new *_range field typed as a scalar would escape the low <= high check: caught here
    assert typing.get_type_hints(STAGES[section])[name] == tuple[float, float]
    low, high = getattr(getattr(SimConfig(), section), name)
    assert low < high


@pytest.mark.parametrize(("section", "name"), RANGE_FIELDS, ids=[n for _, n in RANGE_FIELDS])
def test_reversed_range_raises_naming_the_key_the_value_and_the_rule(section, name):
    low, high = getattr(getattr(SimConfig(), section), name)
    same = load_config(**{section: {name: [low, low]}})  # equal ends are a valid range
    assert getattr(getattr(same, section), name) == (low, low)
    with pytest.raises(ValueError) as err:
        load_config(**{section: {name: [high, low]}})
    message = str(err.value)
    assert f"{section}.{name}={[high, low]!r}" in message
    assert "low <= high" in message


def test_unknown_section_and_medium_are_rejected():
    with pytest.raises(ValueError, match="unknown key robot"):
        load_config(robot={"speed": 1})
    with pytest.raises(ValueError, match="medium='honey'"):
        load_config(medium="honey")


def test_bool_is_not_a_number():
    with pytest.raises(ValueError, match="tissue.nodes_along"):
        load_config(tissue={"nodes_along": True})


def test_missing_config_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="config file not found"):
        load_config(path=tmp_path / "nope.yaml")



def test_read_yaml_parses_each_text_once_and_hands_out_copies(tmp_path, monkeypatch):
    import yaml

    path = tmp_path / "cfg.yaml"
    path.write_text("tissue:\n  youngs_modulus_kpa: 30.0\n")
    calls = []
    real = yaml.load
    monkeypatch.setattr(yaml, "load", lambda text, Loader: calls.append(text) or real(text, Loader))
    first = read_yaml(path)
    first["tissue"]["youngs_modulus_kpa"] = -1.0  # the caller's copy: the next read is clean
    assert read_yaml(path) == {"tissue": {"youngs_modulus_kpa": 30.0}}
    assert len(calls) == 1
    path.write_text("tissue:\n  youngs_modulus_kpa: 31.0\n")  # same size, new text: read anew
    assert read_yaml(path)["tissue"]["youngs_modulus_kpa"] == 31.0
    assert len(calls) == 2


def test_every_shipped_yaml_reads_as_the_pure_python_safe_loader_reads_it():
    import yaml

    files = sorted(config_dir().rglob("*.yaml"))
    assert len(files) > 10
    for path in files:
        assert read_yaml(path) == (yaml.safe_load(path.read_text()) or {}), path
