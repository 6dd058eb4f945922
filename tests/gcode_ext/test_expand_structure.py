"""Expansion keeps the program's structure, and its motion.

N numbers on M150-M159 lines stay (a GOTO or a restart still finds them, and runs the
handshake that replaced the operation); the expanded program of every example, of the shop
corpus and of the differential corpus (random and shipped LinuxCNC programs that check
clean) moves exactly as the original.
"""

from pathlib import Path

import pytest

from gcode_ext.check import check_program
from gcode_ext.expand import ExpandError, expand_program
from gcode_ext.machine import MachineConfig
from gcode_ext.parameters import Parameters
from spindle_sync.config import load_config

from _differential import NCFILES, shipped_job, shipped_programs
from _rs274_gen import PROGRAM_COUNT_CI, program

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SHOP = Path(__file__).parent / "shop"
FANUC = load_config("machines", "fanuc-lathe", MachineConfig)
HAAS = load_config("machines", "haas-lathe", MachineConfig)
LINUXCNC = MachineConfig()


def _moves(result):
    # Dwells are left out: a Fanuc wait polls with G04.
    return [(m.kind, m.code, round(m.end[0], 9), round(m.end[1], 9))
            for b in result.blocks for m in b.moves if m.kind not in ("dwell", "spindle")]


def _params(machine):
    # The add-on answers every handshake at once: the PLC's done index is the counter.
    p = Parameters(machine.input_dialect)
    if machine.input_dialect == "fanuc":
        io = machine.fanuc
        p.bind_system(lambda key: p.numbered(io.counter_var), numbers=(io.done_index_var,))
    return p


def assert_same_motion(text, machine, filename, dirs=()):
    original = check_program(text, filename=filename, machine=machine, keep=True,
                             subprogram_dirs=dirs)
    assert original.ok, original.diagnostics.format()
    out = expand_program(text, filename=filename, machine=machine, subprogram_dirs=dirs)
    again = check_program(out.program_text, filename="cnc." + filename, machine=machine,
                          keep=True, params=_params(machine), subprogram_dirs=dirs)
    assert again.ok, again.diagnostics.format()
    assert _moves(again) == _moves(original)
    return out


EXAMPLE_FILES = sorted(EXAMPLES.glob("*.ngc")) + sorted(EXAMPLES.glob("*.nc"))


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.name)
def test_expanded_example_moves_as_the_original(path):
    machine = FANUC if path.suffix == ".nc" else LINUXCNC
    out = assert_same_motion(path.read_text(), machine, path.name)
    assert out.job.ops


SHOP_FILES = sorted(p for p in SHOP.glob("*/*.nc") if p.name not in ("O7001.nc",))


@pytest.mark.parametrize("path", SHOP_FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_expanded_shop_program_moves_as_the_original(path):
    machine = HAAS if path.parent.name == "haas" else FANUC
    if not check_program(path.read_text(), machine=machine, subprogram_dirs=[path.parent]).ok:
        pytest.skip("rejected by the check (test_shop_programs.py)")
    assert_same_motion(path.read_text(), machine, path.name, dirs=[path.parent])


def test_expanded_random_programs_move_as_the_originals():
    # The differential harness's random programs (the CI set) that check without errors.
    compared = 0
    for seed in range(PROGRAM_COUNT_CI):
        text = program(seed)
        if not check_program(text).ok:
            continue
        assert_same_motion(text, LINUXCNC, f"random{seed}.ngc")
        compared += 1
    assert compared >= 20


SHIPPED = shipped_programs() if NCFILES.is_dir() else []


def test_expanded_shipped_programs_move_as_the_originals():
    compared = 0
    for path in SHIPPED:
        text, dirs = shipped_job(path)
        if not check_program(text, subprogram_dirs=dirs, max_iterations=200_000).ok:
            continue
        assert_same_motion(text, LINUXCNC, path.name, dirs=dirs)
        compared += 1
    if not SHIPPED:
        pytest.skip("LinuxCNC's programs are not installed (linuxcnc-uspace)")
    assert compared >= 40


def test_n_numbers_and_goto_targets_on_operation_lines_survive():
    src = ("O1\nG21 G99 G97 S800 M03\nG00 X50. Z1.\n#101=0\nN90 M154 P4 Q2\nG01 Z-5. F0.1\n"
           "M155\n#101=#101+1\nIF[#101LT2]GOTO90\nG00 Z2.\nM05\nM30\n")
    out = assert_same_motion(src, FANUC, "goto.nc")
    lines = out.program_text.splitlines()
    target = next(i for i, l in enumerate(lines) if l.startswith("N90"))
    assert lines[target + 1:target + 4] == ["#599=#599+1", "#1132=#599", "M180"]
    assert "IF[#101LT2]GOTO90" in lines
    out = expand_program("G21 G18 G7\nG97 S800 M3\nG0 X50 Z1\nN20 M150 P-5\nM5\nM2\n")
    assert any(l.startswith("N20 ;") for l in out.program_text.splitlines())


def test_a_user_m_code_above_199_is_refused_before_expansion():
    # LinuxCNC refuses M1500 ("M-code greater than 199"): so does the check, and expand.
    with pytest.raises(ExpandError) as exc:
        expand_program("G21 G18\nG0 X1 Z1\nM1500\nM2\n")
    assert exc.value.code == "E_M_ABOVE_199"
