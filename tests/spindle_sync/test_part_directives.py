"""The program's (piezoturn stock ...) and (piezoturn tolerance ...) lines."""

import pytest

from spindle_sync.cli import main
from spindle_sync.part_directives import read_directives


def test_both_lines_anywhere_with_or_without_units():
    d = read_directives("G21\n(piezoturn stock blank=100.2 part-z=-2.4,0mm tool-width=0.4mm "
                        "eccentricity=4@137)\nG0 X1 (piezoturn tolerance form=0.3um, mark=0.1um)\n",
                        "p.ngc")
    assert not d.diagnostics.has_errors
    assert d.stock == {"blank": (100.2, 2), "z": ((-2.4, 0.0), 2), "tool": (0.4, 2),
                       "eccentricity": ((4.0, 137.0), 2)}
    assert d.tolerances == {"form_um": 0.3, "mark_um": 0.1} and d.tolerance_line == 3


def test_ordinary_comments_are_left_alone():
    d = read_directives("(piezoturn demo program: an ellipse)\n(piezo: stand off)\n", "p.ngc")
    assert not d.diagnostics.items and not d.stock and not d.tolerances


@pytest.mark.parametrize("line, col, words", [
    ("(piezoturn stock blank=-5)", 18, "expected a blank diameter above 0"),
    ("(piezoturn stock blank=5um)", 18, "expected a blank diameter in mm"),
    ("(piezoturn stock part-z=0,-2)", 18, "expected ZMIN below ZMAX"),
    ("(piezoturn stock diameter=100)", 18, "expected NAME=VALUE with NAME one of blank"),
    ("(piezoturn stock eccentricity=4)", 18, "expected UM@DEG"),
    ("(piezoturn stock eccentricity=4@400)", 18, "expected a phase in -360 .. 360 deg"),
    ("(piezoturn tolerance form=0.3)", 22, "expected a length with its unit"),
    ("(piezoturn tolerances form=1um shape=2um)", 23, "unknown tolerance 'shape'"),
    ("(piezoturn stok blank=100)", 2, "unknown piezoturn line 'stok'"),
])
def test_a_bad_line_is_an_error_on_its_line_and_column(line, col, words):
    d = read_directives(f"G21\n{line}\n", "p.ngc")
    [diag] = d.diagnostics.items
    assert (diag.span.line, diag.span.column, diag.code) == (2, col, "E_PART_DIRECTIVE")
    assert words in diag.message and diag.source_line == line


def test_each_line_once():
    d = read_directives("(piezoturn tolerance form=1um)\n(piezoturn tolerance form=2um)\n", "p.ngc")
    [diag] = d.diagnostics.items
    assert diag.span.line == 2 and "the first is on line 1" in diag.message
    assert d.tolerances == {"form_um": 1.0}


def test_simulate_does_not_run_a_program_with_a_bad_part_line(capsys, tmp_path):
    prog = tmp_path / "p.ngc"
    prog.write_text("G21 G18 G7 G90\n(piezoturn tolerance form=0.3)\nG97 S1000 M3\nG0 X50 Z1\n"
                    "M5\nM2\n")
    assert main(["simulate", str(prog)]) == 1
    out, err = capsys.readouterr()
    assert "p.ngc:2:22: error: tolerance 'form'" in err and "[E_PART_DIRECTIVE]" in err
    assert "not simulated: 1 error(s)" in out
