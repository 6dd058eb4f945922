"""The interpreter: dialect meanings, units, modes, system parameters."""

import pytest

from gcode_ext.blocks import Block, Word
from gcode_ext.check import check_program
from gcode_ext.errors import Diagnostics
from gcode_ext.interpreter import Interpreter
from gcode_ext.machine import FanucIo, MachineConfig
from gcode_ext.parameters import Parameters
from gcode_ext.source import Span
from spindle_sync.config import load_config

FANUC = load_config("machines", "fanuc-lathe", MachineConfig)


def _moves(text, machine=None):
    r = check_program(text, filename="t", machine=machine)
    assert r.ok, r.diagnostics.format()
    return [m for m in r.moves if m.kind not in ("spindle",)], r


def test_blocks_built_directly():
    sp = Span("t", 1, 1, 10)
    b = Block(sp, "G1 X10 Z-2 F60", None, (Word("G", 1.0, sp), Word("X", 10.0, sp),
                                            Word("Z", -2.0, sp), Word("F", 60.0, sp)))
    it = Interpreter(diagnostics=Diagnostics())
    ib = it.step(b)
    assert ib.moves[0].end == (10.0, -2.0)           # G8 radius mode at start (rs274 default)
    assert ib.moves[0].time_s == pytest.approx(60 * (10.0 ** 2 + 2.0 ** 2) ** 0.5 / 60)


def test_inch_input_gives_mm():
    moves, _ = _moves("G20 G18 G7\nG0 X2 Z-1\nM2\n")
    assert moves[0].end == pytest.approx((25.4, -25.4))


def test_fanuc_u_w_incremental_and_diameter():
    moves, _ = _moves("G21\nG00 X40.0 Z2.0\nU-10.0 W-3.0\nM30\n", FANUC)
    assert moves[1].end == pytest.approx((15.0, -1.0))


def test_fanuc_numbers_without_decimal_point_are_in_least_input_increment():
    moves, _ = _moves("G21\nG00 X40000 Z2\nM30\n", FANUC)
    assert moves[0].end == pytest.approx((20.0, 0.002))      # X40 mm diameter, Z 0.002 mm
    calc = MachineConfig(input_dialect="fanuc", output_dialect="fanuc",
                         fanuc=FanucIo(decimal_point="calculator"))
    moves, _ = _moves("G21\nG00 X40 Z2\nM30\n", calc)
    assert moves[0].end == pytest.approx((20.0, 2.0))


def test_fanuc_dwell_units():
    moves, _ = _moves("G04 P1500\nG04 X2.5\nG04 U500\nM30\n", FANUC)
    assert [m.time_s for m in moves] == pytest.approx([1.5, 2.5, 0.5])
    moves, _ = _moves("G4 P1.5\nM2\n")
    assert moves[0].time_s == 1.5


def test_fanuc_g98_g99_are_feed_modes_and_g50_s_is_a_clamp():
    _, r = _moves("G21 G99\nG50 S1500\nG96 S300 M03\nG00 X20.0 Z1.0\nG01 Z-10.0 F0.1\n"
                  "G98 G01 Z-20.0 F100.0\nG50 X0 Z0\nM30\n", FANUC)
    states = {b.block.span.line: b.state for b in r.blocks}
    assert states[5].feed_mode == "per_rev" and states[6].feed_mode == "per_min"
    assert states[3].css_max_rpm == 1500.0
    # 300 m/min at 20 mm is 4775 rpm: clamped by G50 S1500.
    feed = next(m for m in r.moves if m.line == 5)
    assert feed.time_s == pytest.approx(60 * 11.0 / (0.1 * 1500), rel=1e-9)
    assert r.blocks[-2].position == (0.0, 0.0)                # G50 X Z sets coordinates


def test_linuxcnc_g98_is_the_canned_cycle_return_mode():
    _, r = _moves("G21 G18\nG98\nG94 F100 G1 X1\nM2\n")
    assert r.blocks[1].state.canned_return == "G98" and r.blocks[1].state.feed_mode == "per_min"


def test_g76_is_made_into_its_passes_as_rs274_makes_them():
    _, r = _moves("G21 G18 G7\nG97 S500 M3\nG0 X20 Z2\nG76 P1.5 Z-20 I-1 J0.2 K1 R1\nM5\nM2\n")
    assert "N_CANNED_CYCLE" in r.diagnostics.codes()
    threads = [m for m in r.moves if m.kind == "thread"]
    # In G7, I J K are diameters: depths 0.6 0.7 0.8 0.9 past the 0.5 peak offset, then the
    # full 1.0: 5 passes of 22 mm at 1.5 mm/rev, 500 rpm.
    assert [round(10 - m.end[0], 6) for m in threads] == [0.6, 0.7, 0.8, 0.9, 1.0]
    assert all(m.length_mm == pytest.approx(22.0) for m in threads)
    assert sum(m.time_s for m in threads) == pytest.approx(5 * 22 / (1.5 * 500) * 60)
    assert r.blocks[3].position == (10.0, -20.0)


def test_m152_m153_change_the_speed_used_for_time_and_context():
    _, r = _moves("G21 G18 G7\nG96 D3000 S200 M3\nG0 X50 Z1\nM152 P50\nG95 G1 Z-10 F0.1\n"
                  "M153\nG1 Z-20\nM5\nM2\n")
    rpm = 1000 * 200 / (3.141592653589793 * 50)
    slow = next(m for m in r.moves if m.line == 5)
    fast = next(m for m in r.moves if m.line == 7)
    assert slow.time_s == pytest.approx(60 * 11 / (0.1 * rpm / 2))
    assert fast.time_s == pytest.approx(60 * 10 / (0.1 * rpm))
    assert r.blocks[3].state.spindle_mode == "G97" and r.blocks[5].state.spindle_mode == "G96"


def test_system_parameters_are_written_for_the_executor():
    text = "G21 G18 G7\nG0 X40 Z3\n#1 = #<_x>\n#2 = #5422\nG0 X[#1 * 4] Z#2\nM2\n"
    moves, _ = _moves(text)
    assert moves[1].end == pytest.approx((40.0, 3.0))     # _x is the radius (20), 4 x 20 = 80 diameter


def test_m73_restores_modes_when_the_subroutine_returns():
    text = ("o<s> sub\nM73\nG91 G20\no<s> endsub\nG21 G90 G18 G8\no<s> call\nG0 X1 Z1\nM2\n")
    moves, _ = _moves(text)
    assert moves[-1].end == pytest.approx((1.0, 1.0))


def test_all_errors_of_a_program_in_one_run():
    r = check_program("G0 G1 X1\nG2 X1 Z1 F10\nG97 S9000 M3\nG13\nM2\n", filename="t")
    assert [d.code for d in r.diagnostics.items if d.severity == "error"] == [
        "E_MODAL_CONFLICT", "E_ARC_NO_CENTRE", "E_RPM_LIMIT", "E_UNKNOWN_G"]


def test_user_m_codes_pass_with_a_note_unless_their_file_is_found(tmp_path):
    r = check_program("M123 P1\nM2\n", filename="t")
    assert r.ok and r.diagnostics.codes() == ["N_USER_MCODE"]
    (tmp_path / "M123").write_text("#!/bin/sh\n")
    r = check_program("M123 P1\nM2\n", filename="t", subprogram_dirs=[tmp_path])
    assert r.ok and r.diagnostics.codes() == []


@pytest.mark.parametrize("code,rule", [("M1500", "E_M_ABOVE_199"), ("M41", "E_UNKNOWN_M"),
                                       ("M3.5", "E_NON_INTEGER"), ("M-1", "E_NEGATIVE_M")])
def test_m_codes_linuxcnc_refuses(code, rule):
    # rs274: "M-code greater than 199", "Unknown m code used", "Non integer value for
    # integer", "Negative m code used"
    r = check_program(f"{code}\nM2\n", filename="t")
    assert r.diagnostics.codes() == [rule]


def test_fanuc_machine_m_codes_pass_with_a_note():
    from gcode_ext.machine import MachineConfig
    r = check_program("O1\nM41\nM30\n", filename="t", machine=MachineConfig(
        input_dialect="fanuc", output_dialect="fanuc"))
    assert r.ok and r.diagnostics.codes() == ["N_UNKNOWN_M"]


@pytest.mark.parametrize("pair", ["M7 M8", "M100 M101", "M62 P1 M66 L0", "M48 M50"])
def test_two_m_codes_of_one_group_are_an_error(pair):
    r = check_program(f"{pair}\nM2\n", filename="t")
    assert [d.code for d in r.diagnostics.items if d.severity == "error"] == ["E_MODAL_CONFLICT"]


def test_at_most_four_m_codes():
    r = check_program("M1 M3 M8 M48\nM5\nM1 M3 M8 M48 M62 P1\nM2\n", filename="t")
    assert [d.code for d in r.diagnostics.items if d.severity == "error"] == ["E_TOO_MANY_M"]
    assert r.diagnostics.items[-1].span.line == 3


# ---------------------------------------------------------------- fast path = general path
_EDGE_CASES = """G18 G21 G8 G94
G1 X5 Z1 (no feed: error)
G1 X5 Z1 F-3 (negative feed: error)
G1 X5 Z1 F60
X6 Z0
G0 X7
G0 X7 X8 (repeated word: error)
G1 G0 X1 (two motion codes: error)
F120
G1
Z-3
G91 G1 X1 Z-1
G90 G20 G1 X1 Z-1 F2
G21 G7 X40 Z-2
G8 G95 G97 S600 M3 G1 X20 Z-4 F0.1
G96 D1500 S120 G1 X0 Z-5
G1 X-2 Z-6
G1 X30 Z-6
G1 X30 Z-8
M5
G1 X10 Z-9 (per-rev feed, spindle stopped: infinite time)
G97 S800 M3
G93 G1 X5 Z-3 (inverse time without F: error)
G93 G1 X5 Z-3 F2
G94 G80
X1 (axis words with G80: error)
G0 X1 Z1
M150 P-5
M150 P-5 P3 (repeated P: error)
M150 (no P: error)
M154 P4 Q2 R30 K2
M155 K1
M152 P50
M153
M151 P12
M159 Q5
M150 P2 K1 R1
M150 P1 X3 (not alone)
M5
M2
"""


def _interpret_all(text, *, fast, machine=None):
    from gcode_ext.executor import execute
    from gcode_ext.validate import Validator
    machine = machine or MachineConfig()
    d = Diagnostics()
    p = Parameters(machine.input_dialect)
    it = Interpreter(machine, diagnostics=d, params=p)
    it._fast = fast
    v = Validator(machine, diagnostics=d)
    out = []
    for ib in it.run(execute(text, filename="t", dialect=machine.input_dialect, diagnostics=d,
                             params=p)):
        v.check(ib)
        out.append(ib)
    v.finish()
    return out, [x.format() for x in d.items]


def _same(a, b):
    assert (a.block, a.state, a.codes, a.position, a.canned_cycle, a.skipped) == \
        (b.block, b.state, b.codes, b.position, b.canned_cycle, b.skipped)
    assert len(a.moves) == len(b.moves)
    for m, n in zip(a.moves, b.moves):
        assert m._replace(time_s=0.0) == n._replace(time_s=0.0)
        assert m.time_s == pytest.approx(n.time_s, rel=1e-12, abs=0.0)
    assert [(o.kind, o.code, o.params, o.sync_index, o.span, o.source_line, o.context)
            for o in a.ops] == [(o.kind, o.code, o.params, o.sync_index, o.span,
                                 o.source_line, o.context) for o in b.ops]


@pytest.mark.parametrize("name", ["edge-cases", "bench", "elliptical-disk.ngc",
                                  "eccentricity-removal.ngc", "precision-diameter.ngc",
                                  "elliptical-section-z.ngc"])
def test_fast_path_gives_what_the_general_path_gives(name):
    from pathlib import Path
    if name == "edge-cases":
        text = _EDGE_CASES
    elif name == "bench":
        import importlib.util
        path = Path(__file__).parents[2] / "bench" / "bench_check.py"
        spec = importlib.util.spec_from_file_location("bench_check", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        text = "\n".join(mod.generate(3000, seed=5))
    else:
        text = (Path(__file__).parents[2] / "examples" / name).read_text()
    fast, fast_diags = _interpret_all(text, fast=True)
    slow, slow_diags = _interpret_all(text, fast=False)
    assert len(fast) == len(slow) > 10
    for a, b in zip(fast, slow):
        _same(a, b)
    assert fast_diags == slow_diags
    if name == "edge-cases":
        codes = " ".join(fast_diags)
        for code in ("E_NO_FEED", "E_NEGATIVE_VALUE", "E_WORD_REPEATED", "E_MODAL_CONFLICT",
                     "E_AXIS_WITHOUT_MOTION", "E_MISSING_WORD", "E_OP_NOT_ALONE"):
            assert code in codes
        assert any(m.time_s == float("inf") for ib in fast for m in ib.moves)


_SYSTEM_PROGRAM = """G18 G21 G7 G95
G0 X20 Z5
(debug, #<_task> #<_x> #<_z> #<_y> #<_call_level> #<_metric> #<_imperial> #<_absolute>)
(debug, #<_units_per_rev> #<_lathe_diameter_mode> #<_lathe_radius_mode> #<_spindle_on>)
(debug, #<_motion_mode> #<_plane> #<_coord_system> #<_ccomp> #<_vmajor> #<_vminor>)
(debug, #5420 #5422 #5220 #<_spindle_rpm_mode> #<_mist> #<_flood>)
G59.3 G91 G94 G8
G1 X2 Z-1 F100
M8
(debug, #<_coord_system> #5220 #<_incremental> #<_units_per_minute> #<_motion_mode>)
(debug, #<_feed> #<_x> #<_z> #<_abs_x> #<_abs_z> #<_flood> #<_lathe_radius_mode>)
G97 S500 M4
(debug, #<_rpm> #<_spindle_on> #<_spindle_cw> #<_spindle_rpm_mode>)
o100 sub
(debug, #<_call_level>)
o100 endsub
o100 call
M2
"""


def test_system_parameters_read_as_rs274_gives_them():
    from _rs274 import RS274, run_rs274
    if RS274 is None:
        pytest.skip("rs274 (linuxcnc-uspace) is not installed")
    r = check_program(_SYSTEM_PROGRAM, filename="t", keep=True)
    ours = [text for b in r.blocks for kind, text, _ in b.block.messages if kind == "DEBUG"]
    calls, errors = run_rs274(_SYSTEM_PROGRAM)
    assert not errors, errors
    theirs = [args[0].strip().strip('"').strip() for name, args in calls if name == "MESSAGE"]
    assert len(ours) == len(theirs) == 8
    assert [o.strip() for o in ours] == theirs
    assert "<vacant>" not in " ".join(ours)


def test_system_parameters_are_read_only_and_computed_when_read():
    p = Parameters("linuxcnc")
    it = Interpreter(diagnostics=Diagnostics(), params=p)
    sp = Span("t", 1, 1, 10)
    it.step(Block(sp, "G0 X4 Z-2", None, (Word("G", 0.0, sp), Word("X", 4.0, sp),
                                           Word("Z", -2.0, sp))))
    assert (p["_x"], p["_z"], p[5420], p["_task"], p["_motion_mode"]) == (4.0, -2.0, 4.0, 0.0, 0.0)
    with pytest.raises(Exception, match="read-only"):
        p.assign("_x", 1.0)
    p.set_system(5399, -1.0)                  # a CNC model's M66 result stays
    it.step(Block(sp, "G1 X5 F10", None, (Word("G", 1.0, sp), Word("X", 5.0, sp),
                                          Word("F", 10.0, sp))))
    assert (p["_x"], p[5399], p["_motion_mode"], p["_feed"]) == (5.0, -1.0, 10.0, 10.0)
