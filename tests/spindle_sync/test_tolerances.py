"""Tolerances: units, ranges, where each comes from; the machine config's [tolerances]."""

import math

import pytest

from gcode_ext.machine import MachineConfig
from spindle_sync.config import ConfigError, configs_dir, load_config
from spindle_sync.tolerances import Tolerances, parse_tolerance_items


@pytest.mark.parametrize("text, want", [
    ("form=0.5um,diameter=2um", {"form_um": 0.5, "diameter_um": 2.0}),
    ("form=0.5um diameter=0.002mm", {"form_um": 0.5, "diameter_um": 2.0}),
    ("concentricity=1.5µm, mark=0.2um", {"concentricity_um": 1.5, "mark_um": 0.2}),
    ("FORM=0.3um", {"form_um": 0.3}),
])
def test_items_read_with_their_units(text, want):
    got = parse_tolerance_items(text)
    assert got.keys() == want.keys()
    assert all(math.isclose(got[k], want[k]) for k in want)


@pytest.mark.parametrize("text, words", [
    ("form=0.5", "expected a length with its unit"),
    ("shape=0.5um", "unknown tolerance 'shape': expected one of form, diameter, concentricity, mark"),
    ("form=-1um", "above 0 and at most 10000 um"),
    ("form=0um", "above 0"),
    ("form=nanum", "above 0"),
    ("form=20mm", "at most 10000 um, got 20mm"),
    ("form", "expected NAME=VALUE"),
    ("", "expected NAME=VALUE items"),
    ("form=abcum", "expected a number"),
])
def test_a_bad_item_is_one_line_naming_it(text, words):
    with pytest.raises(ValueError) as exc:
        parse_tolerance_items(text)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_the_later_source_wins_key_by_key_and_remembers_where():
    t = Tolerances.of_machine(MachineConfig())
    t = t.with_values({"form_um": 0.3, "mark_um": 0.1}, "program line 4")
    t = t.with_values({"form_um": 0.2}, "--tolerance")
    assert (t.form_um, t.mark_um, t.diameter_um) == (0.2, 0.1, 1.0)
    assert t.source("form_um") == "--tolerance" and t.source("mark_um") == "program line 4"
    assert t.source("diameter_um") == "machine config"
    back = Tolerances.from_dict(t.as_dict())
    assert back == t
    assert "form 0.2 um (--tolerance)" in t.text() and "diameter 1 um," in t.text()


@pytest.mark.parametrize("name", ["linuxcnc-sim-lathe", "fanuc-lathe"])
def test_bundled_machines_carry_the_defaults(name):
    m = load_config("machines", name, MachineConfig)
    assert (m.tolerances.form_um, m.tolerances.diameter_um, m.tolerances.concentricity_um,
            m.tolerances.mark_um) == (0.5, 1.0, 2.0, 0.5)


@pytest.mark.parametrize("old, new, words", [
    ("form_um = 0.5", "form_um = -0.5", "key 'tolerances.form_um': expected a value above 0 and at most 10000 um"),
    ("form_um = 0.5", "form_um = nan", "key 'tolerances.form_um'"),
    ("form_um = 0.5", "form_mm = 0.5", "wrong unit, expected 'form_um'"),
    ("mark_um = 0.5", "mark_um = \"0.5 um\"", "key 'tolerances.mark_um': expected a number"),
    ("mark_um = 0.5", "mark_um = 0.5\nshape_um = 1.0", "key 'tolerances.shape_um'"),
])
def test_a_bad_tolerance_in_the_machine_config_is_one_line(tmp_path, old, new, words):
    text = (configs_dir() / "machines" / "linuxcnc-sim-lathe.toml").read_text()
    assert old in text
    path = tmp_path / "m.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as exc:
        load_config("machines", path, MachineConfig)
    assert words in str(exc.value) and "m.toml" in str(exc.value)
