"""The verdict (issue 11 item 4): exit 0 only when every feature is within tolerance and the
amplifier never limited during an actuator op; otherwise a diagnostic on the op's line."""

import contextlib
import copy
import io
import json
from pathlib import Path

import numpy as np
import pytest

from actuator_rt.rt import LIMIT_CURRENT, LIMIT_VOLTAGE
from spindle_sync.cli import main
from spindle_sync.dryrun import run_dry
from spindle_sync.metrics import compute_metrics
from spindle_sync.prepare import prepare

ROOT = Path(__file__).resolve().parents[2]
DISK = ROOT / "examples" / "elliptical-disk.ngc"


def simulate(*args: str):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["simulate", *args])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def disk():
    return run_dry(prepare(DISK.read_text(), filename="elliptical-disk.ngc"))


def test_a_good_part_exits_0_and_the_summary_leads_with_the_verdict():
    code, out, err = simulate(str(DISK))
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("verdict: OK -- every feature within tolerance")
    assert lines[1].startswith("  feature 1: line 16, M154 2-lobe 30 um p-p profile, Z -2.00 .. "
                               "-0.40 mm: OK")
    assert "D 99.999" in lines[2] and "form 0." in lines[2] and "um p-p <= 0.5" in lines[2]
    assert lines[3].startswith("      edges, not judged: exit Z -2.40 .. -2.00")
    assert lines[4] == ("  tolerances: form 0.5 um, diameter 1 um, concentricity 2 um, "
                        "mark 0.5 um")
    assert lines[5].startswith("stock: blank D 100.200 mm, Z -2.400 .. 0.000 mm")
    assert "E_" not in err


def test_out_of_tolerance_is_an_error_on_the_ops_line_and_exit_1():
    code, out, err = simulate(str(DISK), "--tolerance", "form=0.05um", "--json")
    doc = json.loads(out)
    assert code == 1 and not doc["ok"] and not doc["verdict"]["ok"]
    [d] = [d for d in doc["diagnostics"] if d["code"] == "E_OUT_OF_TOLERANCE"]
    assert d["line"] == 16 and d["column"] == 1 and d["source_line"].startswith("M154 P30")
    assert "form error" in d["message"] and "tolerance 0.05 um (--tolerance)" in d["message"]
    assert "elliptical-disk.ngc:16:1: error: feature 1" in err and "[E_OUT_OF_TOLERANCE]" in err
    check = next(c for c in doc["verdict"]["features"][0]["checks"] if c["name"] == "form")
    assert (check["tolerance_um"], check["ok"], check["source"]) == (0.05, False, "--tolerance")


def test_a_tolerance_line_in_the_program_counts_and_the_command_line_beats_it(tmp_path):
    prog = tmp_path / "disk.ngc"
    prog.write_text("(piezoturn tolerance form=0.05um)\n" + DISK.read_text())
    code, out, _ = simulate(str(prog), "--json")
    doc = json.loads(out)
    assert code == 1
    assert doc["verdict"]["tolerances"]["sources"] == {"form_um": "program line 1"}
    assert simulate(str(prog), "--tolerance", "form=1um")[0] == 0


def _judge(result, **changes):
    res = copy.copy(result)
    for k, v in changes.items():
        setattr(res, k, v)
    doc, _ = compute_metrics(res)
    return doc, [d for d in doc["diagnostics"] if d["severity"] == "error"]


def test_amplifier_limiting_during_an_op_fails_on_its_line(disk):
    prof = disk.prepared.schedule.ops[2]
    assert prof.kind == "profile" and prof.line == 16
    limited = np.zeros(disk.ticks, dtype=np.uint8)
    k = np.flatnonzero(disk.active == prof.schedule_index)[500:540]
    limited[k] = LIMIT_CURRENT
    limited[k[:3]] |= LIMIT_VOLTAGE
    doc, errors = _judge(disk, limited=limited)
    [d] = errors
    assert d["code"] == "E_AMPLIFIER_LIMITED" and d["line"] == 16
    assert "current and voltage limit bound on 40 ticks (8.0 ms)" in d["message"]
    assert not doc["ok"] and not doc["verdict"]["ok"]


def test_a_micro_retract_may_run_at_the_limit(disk):
    retract = next(o for o in disk.prepared.schedule.ops if o.kind == "retract")
    limited = np.zeros(disk.ticks, dtype=np.uint8)
    limited[np.flatnonzero(disk.active == retract.schedule_index)[:20]] = LIMIT_CURRENT
    # and its first ticks, which the command plays a preview ahead of the op's start
    first = int(np.flatnonzero(disk.active == retract.schedule_index)[0])
    limited[first - disk.prepared.setup.preview_ticks:first] = LIMIT_CURRENT
    doc, errors = _judge(disk, limited=limited)
    assert not errors and doc["ok"]


def test_the_kick_where_a_retract_stops_is_the_retracts_and_not_the_next_ops():
    # the command plays the set-point P ticks ahead; the kink where the withdrawal stops at the
    # stand-off shows in the command at stop - P (the next op's first tick at k + P): measured,
    # one tick at the current limit there in examples/plunge-and-dwell-ellipse.ngc
    path = ROOT / "examples" / "plunge-and-dwell-ellipse.ngc"
    res = run_dry(prepare(path.read_text(), filename=path.name))
    ops = res.prepared.schedule.ops
    retract, wait = (next(o for o in ops if o.kind == k) for k in ("retract", "wait"))
    assert wait.schedule_index == retract.schedule_index + 1
    p = res.prepared.setup.preview_ticks
    stop = int(np.flatnonzero(res.active == wait.schedule_index)[0])
    start = int(np.flatnonzero(res.active == retract.schedule_index)[0])
    limited = np.zeros(res.ticks, dtype=np.uint8)
    limited[[start - p, stop - p]] = LIMIT_CURRENT
    doc, errors = _judge(res, limited=limited)
    assert not errors and doc["verdict"]["ok"]
    limited[stop - p + 1] = LIMIT_CURRENT                     # a tick of the wait's own command
    doc, errors = _judge(res, limited=limited)
    [d] = errors
    assert (d["code"], d["line"]) == ("E_AMPLIFIER_LIMITED", wait.line)
    assert "on 1 ticks" in d["message"]


def test_an_actuator_fault_fails(disk):
    fault = np.zeros(disk.ticks, dtype=np.uint8)
    k = int(np.flatnonzero(disk.active == 2)[1000])
    fault[k:] = 1
    doc, errors = _judge(disk, fault=fault)
    assert [d["code"] for d in errors] == ["E_ACTUATOR_FAULT"] and errors[0]["line"] == 16


def test_a_blank_the_tool_never_reaches_is_no_part(tmp_path):
    code, out, err = simulate(str(DISK), "--blank", "99", "--json")
    doc = json.loads(out)
    assert code == 1 and doc["features"] == []
    codes = [(d["code"], d["line"]) for d in doc["diagnostics"] if d["severity"] == "error"]
    assert ("E_NO_SURFACE", 16) in codes         # the profile left nothing
    assert ("E_NO_SURFACE", 12) in codes         # and nothing at all was cut: give the stock
    assert "blank D 99.000 mm" in err and "--blank/--part-z" in err


def test_help_says_what_the_exit_status_means(capsys):
    assert main(["simulate", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in ("Exit status: 0 when the run completed and every feature is within tolerance",
                  "E_OUT_OF_TOLERANCE", "E_AMPLIFIER_LIMITED", "E_NO_SURFACE", "--tolerance",
                  "(piezoturn stock"):
        assert words in text


def test_the_json_keeps_its_schema_and_adds_features_and_verdict():
    code, out, _ = simulate(str(DISK), "--json")
    doc = json.loads(out)
    st = doc["surface"]["stations"]
    assert len(st) == 24
    for key in ("z_mm", "mean_diameter_mm", "roundness_um", "profile_error_pp_um",
                "concentricity_um"):
        assert all(s[key] is not None for s in st), key
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    for key in ("freq_hz", "phase_error_deg", "tracking_rms_um", "tracking_peak_um"):
        assert prof[key] is not None
    assert doc["verdict"]["ok"] and doc["verdict"]["completed"]
    # the disk's M151 comes after the tool left the rim: it leaves no mark to judge
    assert {c["name"] for c in doc["verdict"]["features"][0]["checks"]} == {
        "form", "diameter", "concentricity"}
    f = doc["features"][0]
    for key in ("feature", "kind", "line", "cnc_line", "z_min_mm", "z_max_mm", "diameter_mm",
                "commanded_diameter_mm", "diameter_error_um", "form_error_um", "roundness_um",
                "concentricity_um", "phase_error_deg", "mark_um", "edges"):
        assert key in f, key


def test_a_rapid_into_the_part_is_a_crash_on_its_line(tmp_path):
    # the disk's program, sent back through the rim at rapid after its cut
    text = DISK.read_text().replace("G0 Z10\n", "G0 X90 Z-1.2\nG0 Z10\n")
    prog = tmp_path / "crash.ngc"
    prog.write_text(text)
    code, out, err = simulate(str(prog), "--json")
    doc = json.loads(out)
    assert code == 1
    line = text.splitlines().index("G0 X90 Z-1.2") + 1
    crash = [d for d in doc["diagnostics"] if d["code"] == "E_RAPID_INTO_WORK"]
    assert [d["line"] for d in crash] == [line]
    assert "drove the tool into the part" in crash[0]["message"] and "feed into it with G1" in crash[0]["message"]
    assert f"crash.ngc:{line}:1: error: this rapid drove the tool into the part" in err
    # a live log's tool path is the CNC's reports interpolated onto the ticks (a corner between
    # two reports is cut short): its rapids are not judged
    res = run_dry(prepare(text, filename="crash.ngc"))
    assert "E_RAPID_INTO_WORK" in [d["code"] for d in _judge(res)[1]]
    assert "E_RAPID_INTO_WORK" not in [d["code"] for d in _judge(res, cnc_path_exact=False)[1]]
    # the examples' own rapids back off the work: none of them is a crash (their verdicts are OK)
    code, out, _ = simulate(str(DISK), "--json")
    assert code == 0 and not [d for d in json.loads(out)["diagnostics"]
                              if d["code"] == "E_RAPID_INTO_WORK"]
