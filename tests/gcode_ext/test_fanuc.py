"""Tests of the Fanuc dialect: %, O programs, M98/M99, G65, Macro B control flow, alarms."""

import dataclasses
import math
import pathlib

from gcode_ext.errors import Diagnostics
from gcode_ext.executor import execute

DATA = pathlib.Path(__file__).parent / "data"


def run(text, **kw):
    d = Diagnostics()
    return list(execute(text, filename="f.nc", dialect="fanuc", diagnostics=d, **kw)), d


def vals(blocks, letter):
    return [b.get(letter) for b in blocks if b.get(letter) is not None]


def test_compact_words_and_trailing_decimal_passed_unscaled():
    blocks, d = run("%\nO0001\nN10G50S3000\nG0X10.Z5\nM30\n%\n")
    assert blocks[0].line_number == 10.0 and blocks[0].program_number == 1
    assert (blocks[1].get("X"), blocks[1].get("Z")) == (10.0, 5.0)
    assert not d.items


def test_m98_with_l_and_combined_p_and_m99():
    prog = "O1\nM98 P100 L2\nM98 P30100\nG0 X9\nM30\nO100\nG1 W-1.\nM99\n"
    blocks, d = run(prog)
    assert vals(blocks, "W") == [-1.0] * 5 and vals(blocks, "X") == [9.0]
    assert [b.call_depth for b in blocks][:5] == [1] * 5 and not d.has_errors


def test_m98_block_with_motion_keeps_the_motion():
    blocks, _ = run("O1\nG0 X1 M98 P2\nM30\nO2\nG1 Z3\nM99\n")
    assert [(b.get("X"), b.get("Z"), b.has("M", 98)) for b in blocks[:2]] == \
        [(1.0, None, False), (None, 3.0, False)]


def test_g65_arguments_are_local():
    prog = "O1\n#1=7\nG65 P9000 A2. X3.\nG0 X#1\nM30\nO9000\nG1 X[#1*#24]\nM99\n"
    blocks, d = run(prog)
    assert vals(blocks, "X") == [6.0, 7.0] and not d.has_errors


def test_while_do_end_if_goto_then():
    prog = """O1
#1=0
WHILE[#1LT3]DO1
#1=#1+1
G1 X#1
END1
#2=0
N50 #2=#2+1
IF[#2LT2]GOTO50
IF[#2EQ2]THEN#3=5
G0 Z#3
GOTO70
G0 Z99
N70 M30
"""
    blocks, d = run(prog)
    assert vals(blocks, "X") == [1.0, 2.0, 3.0] and vals(blocks, "Z") == [5.0]
    assert [b.in_loop for b in blocks[:3]] == [True] * 3 and not d.has_errors


def test_vacant_variable_omits_the_word():
    blocks, _ = run("O1\nG0 X#1 Z2\nM30\n")
    assert [w.letter for w in blocks[0].words] == ["G", "Z"]


def test_alarm_3000_is_an_error_and_stops():
    blocks, d = run("O1\nG0 X1\n#3000=12(TOOL BROKEN)\nG0 X2\nM30\n")
    assert vals(blocks, "X") == [1.0]
    assert d.codes() == ["E_ALARM"] and "3012" in d.items[0].message
    assert "TOOL BROKEN" in d.items[0].message and d.items[0].span.line == 3


def test_goto_loop_hits_the_cap_and_unknown_targets():
    _, d = run("O1\nN1 G0 X1\nGOTO1\n", max_iterations=10)
    assert d.codes() == ["E_ITERATION_LIMIT"]
    _, d = run("O1\nGOTO5\nM98 P77\nM30\n")
    assert d.codes() == ["E_UNKNOWN_LABEL", "E_UNKNOWN_PROGRAM"]


def test_m99_in_main_program_is_a_note():
    blocks, d = run("O1\nG0 X1\nM99\n")
    assert d.codes() == ["N_M99_MAIN"] and not d.has_errors


def test_sample_program():
    d = Diagnostics()
    with open(DATA / "fanuc_macro.nc") as fh:
        blocks = list(execute(fh, filename="fanuc_macro.nc", dialect="fanuc", diagnostics=d))
    assert not d.items
    assert vals(blocks, "X")[:5] == [52.0, 50.0, 48.0, 46.0, 44.0]
    assert blocks[-1].has("M", 30) and any(b.program_number == 9010 for b in blocks)


# ---------------------------------------------------------------- the Fanuc lathe as a Fanuc does it
import pytest  # noqa: E402

from gcode_ext.check import check_program  # noqa: E402
from gcode_ext.machine import FanucIo, MachineConfig  # noqa: E402

FANUC = MachineConfig(input_dialect="fanuc", output_dialect="fanuc")
HAAS = MachineConfig(input_dialect="fanuc", output_dialect="fanuc", fanuc=FanucIo(variant="haas"))


def fcheck(text, machine=FANUC, **kw):
    return check_program(text, filename="f.nc", machine=machine, keep=True, **kw)


def errors(r):
    return [d.code for d in r.diagnostics.items if d.severity == "error"]


def test_g9_exact_stop_is_a_one_shot_code_of_group_00():
    r = fcheck("O1\nG21 G98 G97 S500 M3\nG0 X20. Z2.\nG09 G01 X30. Z-5. F100.\nG9 Z-10.\nM30\n")
    assert r.ok and [m.end for m in r.moves if m.kind == "feed"] == [(15.0, -5.0), (15.0, -10.0)]


def test_two_codes_of_one_group_the_last_one_counts_with_a_warning():
    r = fcheck("O1\nG21 G99 G97 S500 M3\nG0 X20. Z2.\nG01G32 Z-20. F1.5\nM30\n")
    assert r.ok and "W_MODAL_LAST_WINS" in r.diagnostics.codes()
    assert [m.kind for m in r.moves if m.end[1] == -20.0] == ["thread"]


def test_g10_data_setting_passes_with_a_note_and_l50_data_is_skipped():
    r = fcheck("O1\nG10 P1 X0 Z0 R0.4 Q3\nG10 L50\nN5130 R2.\nG11\nG21 G0 X10. Z1.\nM30\n")
    assert r.ok and r.diagnostics.codes().count("N_DATA_SETTING") == 2
    assert [m.end for m in r.moves] == [(5.0, 1.0)]


def test_g28_with_u0_w0_goes_home_through_the_present_position():
    # home: the machine's reference position, X300 (a diameter) Z200, clear of the work
    r = fcheck("O1\nG21 G0 X40. Z5.\nG28 U0. W0.\nM30\n")
    assert r.ok and [m.end for m in r.moves] == [(20.0, 5.0), (20.0, 5.0), (150.0, 200.0)]
    r = fcheck("O1\nG21 G0 X40. Z5.\nG28 U0.\nG30 W0.\nM30\n")
    assert r.ok and [m.end for m in r.moves][-3:] == [(150.0, 5.0), (150.0, 5.0), (150.0, 200.0)]
    near = dataclasses.replace(FANUC, fanuc=dataclasses.replace(FANUC.fanuc, reference_x_mm=80.0,
                                                                    reference_z_mm=50.0))
    r = fcheck("O1\nG21 G0 X40. Z5.\nG28 U0. W0.\nM30\n", machine=near)
    assert r.moves[-1].end == (40.0, 50.0)
    r = fcheck("O1\nG21 G0 X40. Z5.\nG28\nM30\n")
    assert r.ok and "N_G28_NO_AXIS" in r.diagnostics.codes() and len(r.moves) == 1
    assert len(fcheck("O1\nG21 G0 X40. Z5.\nG28\nM30\n", machine=HAAS).moves) == 3


def test_g04_p_is_milliseconds_and_takes_no_decimal_point():
    r = fcheck("O1\nG04 P1500\nG04 X1.5\nG04 U2\nM30\n")
    assert r.ok and [m.time_s for m in r.moves] == [1.5, 1.5, 0.002]
    r = fcheck("O1\nG04 P1.5\nM30\n")
    assert errors(r) == ["E_DECIMAL_POINT"] and "PS0007" in r.diagnostics.items[0].message
    assert [m.time_s for m in fcheck("O1\nG04 P1.5\nM30\n", machine=HAAS).moves] == [1.5]


def test_m98_repeat_counts_and_subprograms_from_files(tmp_path):
    (tmp_path / "O0002.nc").write_text("%\nO0002 (STEP)\nG01 W-1. F100.\nM99\n%\n")
    (tmp_path / "0003.nc").write_text("G01 U-1.\nM99\n")
    (tmp_path / "O0004 GROOVE.txt").write_text("O0004\nG01 U1.\nM99\n")
    text = "O1\nG21 G98 G0 X20. Z0.\nM98 P0002\nM98 P30002\nM98 P0003 L2\nM98 P0004\nM30\n"
    r = fcheck(text, subprogram_dirs=[tmp_path])
    assert r.ok, r.diagnostics.format()
    feeds = [m for m in r.moves if m.kind == "feed"]
    assert [m.end[1] for m in feeds[:4]] == [-1.0, -2.0, -3.0, -4.0]
    assert [b.block.span.file.endswith("O0002.nc") for b in r.blocks if b.moves][1:5] == [True] * 4
    assert len(feeds) == 7 and feeds[-1].end[0] == pytest.approx(9.5)
    r = fcheck(text)   # without the folder: the control's memory is not known
    assert errors(r) == ["E_UNKNOWN_PROGRAM"] * 4


def test_haas_m97_local_subprogram_with_repeats():
    text = "O1\nG20 G98 G0 X1. Z0.1\nM97 P100 L3\nG0 X2.\nM30\nN100 G01 W-0.1 F10.\nM99\n"
    r = fcheck(text, machine=HAAS)
    assert r.ok, r.diagnostics.format()
    assert [round(m.end[1] / 25.4, 4) for m in r.moves if m.kind == "feed"] == [0.0, -0.1, -0.2]


@pytest.mark.parametrize("first,second", [
    ("G71 U2. R0.5", "G71 P10 Q20 U0.4 W0.1 F0.25"),     # two blocks (0i)
    ("", "G71 P10 Q20 U0.4 W0.1 D2000 F0.25"),            # one block, D in 0.001 mm
    ("", "G71 P10 Q20 U0.4 W0.1 D2. F0.25")])             # one block, D with decimal point
def test_g71_in_both_block_formats(first, second):
    text = (f"O1\nG21 G99 G97 S800 M3\nG0 X50. Z2.\n{first}\n{second}\nN10 G0 X30.\n"
            "G1 Z-20.\nN20 X50.\nG0 X60.\nM30\n")
    r = fcheck(text)
    assert r.ok, r.diagnostics.format()
    cycle = next(m for m in r.moves if m.kind == "cycle")
    # 10 mm of radius in passes of 2 mm: 5 passes along the 42 mm profile at 0.25 mm/rev.
    assert cycle.time_s == pytest.approx(5 * 60 * 42 / (0.25 * 800))
    assert r.moves[-1].end == (30.0, 2.0)


def test_g71_without_a_depth_is_alarm_ps0062():
    r = fcheck("O1\nG21 G99 G97 S800 M3\nG0 X50. Z2.\nG71 P10 Q20 U0.4 W0.1 F0.25\n"
               "N10 G0 X30.\nN20 G1 Z-20.\nM30\n")
    assert errors(r) == ["E_CYCLE_DEPTH"] and "PS0062" in r.diagnostics.items[1].message


@pytest.mark.parametrize("blocks", [
    "G76 P020060 Q50 R0.05\nG76 X17.546 Z-20. P1227 Q300 F2.",   # two blocks
    "G76 X17.546 Z-20. K1.227 D0.3 F2. A60"])                     # one block
def test_g76_in_both_block_formats(blocks):
    r = fcheck(f"O1\nG21 G99 G97 S600 M3\nG0 X23. Z5.\n{blocks}\nG0 X40.\nM30\n")
    assert r.ok, r.diagnostics.format()
    cycle = next(m for m in r.moves if m.kind == "cycle" and m.code == "G76")
    passes = math.ceil((1.227 / 0.3) ** 2) + (2 if "P02" in blocks else 1)
    assert cycle.time_s > passes * 60 * 25 / (2.0 * 600)


def test_inch_program_least_increment_is_a_ten_thousandth():
    r = fcheck("O1\nG20 G98 G0 X10000 Z1000\nM30\n")
    assert r.ok and r.moves[0].end == pytest.approx((0.5 * 25.4, 0.1 * 25.4))


def test_block_delete_and_tape_percent():
    text = "%\nO1\nG21 G0 X10. Z1.\n/G0 X20.\nM30\n%\n"
    assert [m.end[0] for m in fcheck(text).moves] == [5.0, 10.0]
    assert [m.end[0] for m in fcheck(text, block_delete=True).moves] == [5.0]


def test_g31_skip_cannot_be_predicted_like_probing():
    r = fcheck("O1\nG21 G98 G31 X10. F100.\nM30\n")
    assert errors(r) == ["E_UNSUPPORTED"] and "G31" in r.diagnostics.items[0].message


def test_one_mistake_gives_one_error_not_a_cascade():
    # The refused block's end point and feed are taken as reached: the arc after it is checked
    # from where the program meant to be.
    r = fcheck("O1\nG21 G98 G97 S500 M3\nG0 X20. Z2.\nG123 G01 X30. Z-5. F100.\n"
               "G02 X40. Z-10. R5.\nM30\n")
    assert errors(r) == ["E_UNKNOWN_G"]
