"""Program-level rules: positive cases (the failing ones are the bad-program suite)."""

import pytest

from gcode_ext.check import check_program
from gcode_ext.errors import Diagnostics
from gcode_ext.validate import Validator


def test_a_well_formed_profile_passes():
    r = check_program("G97 S800 M3\nM150 P0\nM154 P30 Q2\nG1 Z-5 F100\nM155\nM151 P15\nG0 X50\n"
                      "M5\nM2\n", filename="t")
    assert r.ok, r.diagnostics.format()


def test_stroke_comes_from_the_caller():
    text = "G97 S800 M3\nM150 P25\nM2\n"
    assert not check_program(text, filename="t").ok
    assert check_program(text, filename="t", stroke_min_um=-30, stroke_max_um=30).ok


def test_stroke_edge_is_inclusive():
    assert check_program("G97 S800 M3\nM150 P16.9\nM2\n", filename="t").ok
    assert not check_program("G97 S800 M3\nM150 P16.95\nM2\n", filename="t").ok


def test_profile_range_counts_half_the_peak_to_peak():
    v = Validator(diagnostics=Diagnostics())
    assert v.stroke_range_um(offset_um=2.0, pp_um=20.0) == (-8.0, 12.0)
    with pytest.raises(ValueError):
        Validator(diagnostics=Diagnostics(), stroke_min_um=5, stroke_max_um=-5)


def test_retract_cancels_the_profile():
    r = check_program("G97 S800 M3\nM154 P20\nG1 Z-5 F100\nM151 P10\nG0 X50\nM5\nM2\n", filename="t")
    assert r.ok, r.diagnostics.format()


def test_m155_without_profile_warns_and_reduction_left_on_warns():
    r = check_program("G97 S800 M3\nM155\nM152 P50\nM5\nM2\n", filename="t")
    assert r.ok and {"W_NO_PROFILE", "W_REDUCTION_AT_END"} <= set(r.diagnostics.codes())


def test_m156_profile_follows_the_profile_rules():
    ok = check_program("G97 S800 M3\nM150 P0\nM156 P3 K1\nG1 Z-5 F100\nM155\nG0 X50\nM5\nM2\n",
                       filename="t")
    assert ok.ok, ok.diagnostics.format()
    assert [o.kind for o in ok.job.ops] == ["cut", "profile_table", "profile_end"]
    rapid = check_program("G97 S800 M3\nM156 P3\nG0 X50\nM155\nM5\nM2\n", filename="t")
    assert rapid.diagnostics.codes() == ["E_PROFILE_AT_RAPID"]
    assert "the M156 profile of line 2" in rapid.diagnostics.items[0].message
    stop = check_program("G97 S800 M3\nM156 P3\nM5\nM2\n", filename="t")
    assert set(stop.diagnostics.codes()) == {"E_PROFILE_AT_SPINDLE_STOP", "E_PROFILE_AT_END"}
    off = check_program("M156 P3\nM155\nM2\n", filename="t")
    assert "E_OP_SPINDLE_OFF" in off.diagnostics.codes()
