"""piezoturn check."""

import json
from pathlib import Path

from spindle_sync.cli import main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_check_example_ok(capsys):
    assert main(["check", str(EXAMPLES / "elliptical-disk.ngc")]) == 0
    out = capsys.readouterr().out
    assert "0 error(s)" in out and "7 actuator ops" in out


def test_check_json_document(tmp_path, capsys):
    bad = tmp_path / "bad.ngc"
    bad.write_text("G21 G18 G7\nG97 S500 M3\nM150 P40\nG0 G1 X1\nM2\n")
    assert main(["check", "--json", str(bad)]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is False
    assert [(d["severity"], d["line"], d["column"], d["code"]) for d in doc["diagnostics"]] == [
        ("error", 3, 1, "E_STROKE"), ("error", 4, 4, "E_MODAL_CONFLICT")]
    assert all(d["message"] for d in doc["diagnostics"])
    assert set(doc["summary"]) >= {"blocks", "moves", "ops", "estimated_time_s"}


def test_check_prints_file_line_col_and_caret(tmp_path, capsys):
    bad = tmp_path / "bad.ngc"
    bad.write_text("G1 X1 X2 F10\nM2\n")
    assert main(["check", str(bad)]) == 1
    err = capsys.readouterr().err
    assert f"{bad}:1:7: error: X appears twice" in err and "[E_WORD_REPEATED]" in err
    assert err.splitlines()[2].strip() == "^~"


def test_check_fanuc_machine(capsys):
    assert main(["check", "--machine", "fanuc-lathe", "--json",
                 str(EXAMPLES / "fanuc-elliptical-disk.nc")]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True


def test_unknown_machine_is_a_config_error(capsys):
    assert main(["check", "--machine", "nope", str(EXAMPLES / "elliptical-disk.ngc")]) == 2


def test_check_m156_finds_its_profile_and_a_malformed_one_exits_2(tmp_path, capsys):
    prog = tmp_path / "cam.ngc"
    prog.write_text("G21 G18 G7\nG97 S800 M3\nM150 P0\nM156 P2\nG1 Z-3 F100\nM155\nM5\nM2\n")
    assert main(["check", str(prog)]) == 2
    assert f"{prog}:4:1: M156 P2: no 2.toml or 2.csv in" in capsys.readouterr().err
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "2.csv").write_text("angle_deg,depth_um\n0,1\n120,oops\n240,0\n")
    assert main(["check", str(prog)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("2.csv:3: key 'depth_um': expected a number, got 'oops'")
    (tmp_path / "profiles" / "2.csv").write_text("angle_deg,depth_um\n0,1\n120,0\n240,0\n")
    assert main(["check", str(prog)]) == 0


def test_check_m156_looks_in_the_machines_profiles_dir(tmp_path, capsys):
    shared = tmp_path / "shared-profiles"
    shared.mkdir()
    (shared / "9.toml").write_text("[[harmonic]]\nlobes = 2\namplitude_pp_um = 4.0\n")
    machine = tmp_path / "lathe.toml"
    machine.write_text('profiles_dir = "../shared-profiles"\n')
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    prog = jobs / "oval.ngc"
    prog.write_text("G21 G18 G7\nG97 S800 M3\nM150 P0\nM156 P9\nG1 Z-3 F100\nM155\nM5\nM2\n")
    assert main(["check", str(prog)]) == 2
    assert "no 9.toml or 9.csv" in capsys.readouterr().err
    assert main(["check", "--machine", str(machine), str(prog)]) == 0
