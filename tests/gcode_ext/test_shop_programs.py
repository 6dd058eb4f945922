"""Shop programs (tests/gcode_ext/shop/, see its README): Fanuc and Haas lathe jobs as
machinists write them.

Acceptance: at least 50 programs; at least 95 % are accepted, and every one that is not is
rejected for the fault the control itself refuses it for (:data:`REJECTED`: our code and the
control's alarm).  Stored subprograms are checked through the programs that call them.
"""

from pathlib import Path

import pytest

from gcode_ext.check import check_program
from gcode_ext.machine import MachineConfig
from spindle_sync.config import load_config

SHOP = Path(__file__).parent / "shop"
MACHINE = {"fanuc": "fanuc-lathe", "haas": "haas-lathe"}
# Stored subprograms: called by the programs, not run on their own.
SUBPROGRAMS = {"O7001.nc"}
# Programs with a fault the control refuses: file -> (our code, the control's alarm).
REJECTED = {
    "O1060.nc": ("E_DECIMAL_POINT", "PS0007 ILLEGAL USE OF DECIMAL POINT (G04 P1.5)"),
    "O1061.nc": ("E_UNKNOWN_PROGRAM", "PS0078 NUMBER NOT FOUND (M98 P7002, never loaded)"),
}
PROGRAMS = sorted(p for p in SHOP.glob("*/*.nc") if p.name not in SUBPROGRAMS)


def _check(path: Path):
    machine = load_config("machines", MACHINE[path.parent.name], MachineConfig)
    return check_program(path.read_text(), filename=path.name, machine=machine,
                         subprogram_dirs=[path.parent])


def test_the_corpus_is_large_enough_and_mostly_accepted():
    assert len(PROGRAMS) >= 50
    accepted = [p for p in PROGRAMS if _check(p).ok]
    assert len(accepted) / len(PROGRAMS) >= 0.95
    assert {p.name for p in PROGRAMS} - {p.name for p in accepted} == set(REJECTED)


@pytest.mark.parametrize("path", PROGRAMS, ids=[f"{p.parent.name}/{p.name}" for p in PROGRAMS])
def test_shop_program(path):
    result = _check(path)
    errors = [d for d in result.diagnostics.items if d.severity == "error"]
    if path.name in REJECTED:
        code, alarm = REJECTED[path.name]
        assert [d.code for d in errors] == [code], alarm
        return
    assert result.ok, result.diagnostics.format()
    summary = result.summary()
    assert summary["moves"] > 0 and summary["estimated_time_s"] > 0


def test_a_profile_without_its_last_block_is_an_error():
    text = (SHOP / "fanuc" / "O1001.nc").read_text().replace("N200 X76.", "X76.")
    machine = load_config("machines", "fanuc-lathe", MachineConfig)
    r = check_program(text, filename="O1001.nc", machine=machine)
    errors = [d for d in r.diagnostics.items if d.severity == "error"]
    assert [d.code for d in errors] == ["E_CYCLE_PROFILE"] and "N200" in errors[0].message


def test_haas_programs_need_the_haas_variant():
    # M97 is Haas's: on a Fanuc it is a PLC M-code that does not call anything, so the local
    # subprogram after M30 never runs and G28 alone moves nothing.
    path = SHOP / "haas" / "O01048.nc"
    fanuc = load_config("machines", "fanuc-lathe", MachineConfig)
    r = check_program(path.read_text(), filename=path.name, machine=fanuc)
    assert "N_G28_NO_AXIS" in r.diagnostics.codes()
    haas = _check(path)
    assert haas.ok and haas.summary()["moves"] > r.summary()["moves"]
