"""gcode_ext.drill_cycles: LinuxCNC's drilling cycles as rs274 makes them (the moves against
rs274 itself are in test_rs274_differential.py)."""

import pytest

from gcode_ext.check import check_program
from gcode_ext.drill_cycles import WordError, DrillParams, drill_moves


def test_peck_drilling_backs_off_a_quarter_millimetre_and_retracts_to_r():
    p = DrillParams(x_mm=0.0, bottom_z_mm=-5.0, r_mm=2.0, peck_mm=2.0)
    moves = drill_moves("G83", p, start=(5.0, 10.0), retract_old_z=True)
    assert moves[:5] == [("rapid", 0.0, 10.0), ("rapid", 0.0, 2.0), ("feed", 0.0, 0.0),
                         ("rapid", 0.0, 2.0), ("rapid", 0.0, 0.254)]
    assert moves[-2:] == [("feed", 0.0, -5.0), ("rapid", 0.0, 10.0)]


def test_r_below_z_and_a_zero_peck_are_refused():
    with pytest.raises(WordError, match="R less than Z"):
        drill_moves("G81", DrillParams(x_mm=0, bottom_z_mm=5, r_mm=2), start=(0, 10),
                    retract_old_z=False)
    with pytest.raises(WordError, match="zero q"):
        drill_moves("G83", DrillParams(x_mm=0, bottom_z_mm=-5, r_mm=2), start=(0, 10),
                    retract_old_z=False)


def test_cycle_words_are_sticky_within_a_series():
    r = check_program("G17 G21\nG0 X5 Z10\nG98 G81 X0 Z-5 R2 F100\nZ-6\nG80\nM2\n", keep=True)
    assert r.ok
    feeds = [m.end for m in r.moves if m.kind == "feed"]
    assert feeds == [(0.0, -5.0), (0.0, -6.0)]
    r = check_program("G17 G21\nG0 X5 Z10\nG81 X0 Z-5 F100\nM2\n")
    assert [d.code for d in r.diagnostics.items if d.severity == "error"] == ["E_MISSING_WORD"]
