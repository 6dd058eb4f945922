"""The part of a run: the blank inferred from all moves, given on the command line or in the
program, the tool's approach, the station width, and the part through a log header."""

from dataclasses import replace

import numpy as np
import pytest

from gcode_ext.check import check_program
from gcode_ext.machine import MachineConfig
from spindle_sync.cnc_trace import MOTION_CODES, CncTrace
from spindle_sync.part_directives import read_directives
from spindle_sync.workpiece import (STATION_WIDTH_MM, ToolApproach, Workpiece, infer_workpiece,
                                    resolve_workpiece, station_width_for)

HEAD = "G21 G18 G7 G90\nG97 S1000 M3\n"


def _moves(body: str):
    return check_program(HEAD + body + "M5\nM2\n", filename="p.ngc").moves


def test_a_plunge_starts_at_the_blank_and_a_dwell_at_its_end_is_on_the_part():
    wp = infer_workpiece(_moves("G0 X104 Z-1.2\nG0 X100.4\nG1 X100 F50\nG4 P5\nG0 X110\n"))
    assert wp.blank_diameter_mm == pytest.approx(100.4)
    assert (wp.z_min_mm, wp.z_max_mm) == pytest.approx((-1.4, -1.0))     # one tool width


def test_a_program_that_cuts_only_in_a_dwell_touches_the_blank_there():
    # the actuator does the cutting: the CNC rapids to the surface and dwells
    wp = infer_workpiece(_moves("G0 X104 Z-3\nG0 X80\nG4 P5\nG0 X104\n"))
    assert wp.blank_diameter_mm == pytest.approx(80.0)
    assert (wp.z_min_mm, wp.z_max_mm) == pytest.approx((-3.2, -2.8))


def test_a_program_that_starts_at_the_cut_has_a_part():
    # the first move goes straight to the start point: only its end is the program's
    wp = infer_workpiece(_moves("G0 X100 Z0.5\nG1 Z-2.9 F100\nG0 X110\n"))
    assert wp.blank_diameter_mm == pytest.approx(100.2)
    assert (wp.z_min_mm, wp.z_max_mm) == pytest.approx((-2.4, 0.0))


def test_rapids_run_in_the_air_so_the_part_ends_where_one_passes_below_the_blank():
    # the pass starts 1.5 mm before the face, but a rapid at X99 reached Z-0.2: the part's face
    # is below that rapid, not 0.5 mm before the pass's start
    wp = infer_workpiece(_moves("G0 X104 Z2\nG0 X99 Z-0.2\nG0 X104\nG0 Z1.5\nG0 X100\n"
                                "G1 Z-5 F100\nG0 X110\n"))
    assert wp.z_max_mm == pytest.approx(-0.4)      # the rapid's Z minus half the tool
    assert wp.z_min_mm == pytest.approx(-4.5)


def test_the_station_width_does_not_grow_with_the_part():
    short = infer_workpiece(_moves("G0 X41 Z1\nG0 X40\nG1 Z-5 F100\nG0 X50\n"))
    long_ = infer_workpiece(_moves("G0 X41 Z1\nG0 X40\nG1 Z-60 F100\nG0 X50\n"))
    assert short.station_width_mm == long_.station_width_mm == STATION_WIDTH_MM
    assert long_.n_stations == 600 and short.n_stations == 50
    assert station_width_for(0.2, 10.0) == pytest.approx(0.05)      # a quarter of a narrow tool


def _trace(x, state, line):
    n = len(x)
    tr = CncTrace.empty()
    tr = replace(tr, **{f: np.zeros(n, getattr(tr, f).dtype) for f in tr.__dataclass_fields__})
    return replace(tr, x_mm=np.asarray(x, float),
                   state=np.array([MOTION_CODES[s] for s in state], np.int8),
                   line=np.asarray(line, np.int32))


def test_the_tool_is_away_until_the_first_move_has_taken_it_to_the_work():
    wp = Workpiece(100.0, -2.0, 0.0)
    ap = ToolApproach(wp)
    # chunk 1: the first rapid (line 4) under way, starting inside the blank at program zero
    a = ap.x_mm(_trace([0.0, 20.0, 40.0], ["spindle_wait", "rapid", "rapid"], [3, 4, 4]))
    assert a.tolist() == [ap.far_mm] * 3
    # chunk 2: it ends; from then on the tool is where the CNC put it (the split changes nothing)
    b = ap.x_mm(_trace([50.0, 50.0, 49.9], ["rapid", "feed", "feed"], [4, 5, 5]))
    assert b.tolist() == [ap.far_mm, 50.0, 49.9]
    whole = ToolApproach(wp).x_mm(_trace([0.0, 20.0, 40.0, 50.0, 50.0, 49.9],
                                         ["spindle_wait", "rapid", "rapid", "rapid", "feed", "feed"],
                                         [3, 4, 4, 4, 5, 5]))
    assert whole.tolist() == a.tolist() + b.tolist()


def test_or_until_it_has_been_outside_the_blank():
    ap = ToolApproach(Workpiece(100.0, -2.0, 0.0))
    x = ap.x_mm(_trace([0.0, 52.0, 50.0], ["rapid", "rapid", "rapid"], [4, 4, 4]))
    assert x.tolist() == [ap.far_mm, 52.0, 50.0]


def test_the_command_line_beats_the_program_which_beats_the_moves():
    text = HEAD + ("(piezoturn stock blank=101mm part-z=-3,0mm eccentricity=4um@137deg)\n"
                   "(piezoturn tolerance form=0.3um)\nG0 X104 Z1\nG0 X100\nG1 Z-2 F100\nM5\nM2\n")
    moves = check_program(text, filename="p.ngc").moves
    d = read_directives(text, "p.ngc")
    wp = resolve_workpiece(moves, machine=MachineConfig(), directives=d, blank_mm=102.0,
                           tolerances={"diameter_um": 3.0})
    assert wp.blank_diameter_mm == 102.0 and (wp.z_min_mm, wp.z_max_mm) == (-3.0, 0.0)
    assert (wp.eccentricity_um, wp.eccentricity_phase_deg) == (4.0, 137.0)
    assert wp.tool_width_mm == 0.4 and wp.source("tool") == "inferred from the moves"
    assert wp.source("blank") == "--blank" and wp.source("z") == "program line 3"
    t = wp.tolerances
    assert (t.form_um, t.diameter_um, t.mark_um) == (0.3, 3.0, 0.5)
    assert t.source("form_um") == "program line 4" and t.source("diameter_um") == "--tolerance"
    text_line = wp.describe()
    assert "blank D 102.000 mm" in text_line and "datum (the blank's axis) 4 um" in text_line
    assert "blank --blank" in text_line and "Z/datum program line 3" in text_line


def test_the_part_goes_through_a_log_header_and_back():
    import json
    wp = resolve_workpiece(_moves("G0 X104 Z1\nG0 X100\nG1 Z-2 F100\n"), machine=MachineConfig(),
                           eccentricity=(2.0, 45.0), tolerances={"form_um": 0.25})
    back = Workpiece(**json.loads(json.dumps(wp.as_dict())))
    assert back == wp and back.tolerances.source("form_um") == "--tolerance"
    old = {k: v for k, v in wp.as_dict().items() if k not in ("tolerances", "sources")}
    assert Workpiece(**old).tolerances is None              # a log from before: machine's then
