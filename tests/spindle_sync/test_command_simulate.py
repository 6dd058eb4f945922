"""piezoturn simulate: the acceptance of issue 5, each point a test."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from gcode_ext.machine import MachineConfig
from spindle_sync.cli import main
from spindle_sync.config import load_config
from spindle_sync.dryrun import run_dry
from spindle_sync.prepare import prepare

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
DISK = str(EXAMPLES / "elliptical-disk.ngc")


def _json(capsys, args):
    code = main(["simulate", "--json", *args])
    out = capsys.readouterr().out
    return code, json.loads(out)


def _profile(doc):
    return next(o for o in doc["ops"] if o["kind"] == "profile")


@pytest.fixture(scope="module")
def disk_doc():
    import io
    import contextlib
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["simulate", "--json", DISK])
    return code, json.loads(buf.getvalue())


# 1. the thesis' elliptical disk: 42.67 Hz, finished profile < 1 um p-p, phase < 0.5 deg
def test_acceptance_1_elliptical_disk_frequency_and_phase(disk_doc):
    code, doc = disk_doc
    assert code == 0 and doc["ok"]
    prof = _profile(doc)
    assert prof["freq_hz"] == pytest.approx(42.67, abs=0.005)
    assert abs(prof["phase_error_deg"]) < 0.5
    stations = [s for s in doc["surface"]["stations"] if s["profile_line"] == prof["line"]]
    assert len(stations) >= 20                                  # the 2.4 mm rim
    assert max(abs(s["phase_error_deg"]) for s in stations) < 0.5


def test_acceptance_1_elliptical_disk_profile_error_below_1_um(disk_doc):
    _, doc = disk_doc
    prof = _profile(doc)
    stations = [s for s in doc["surface"]["stations"] if s["profile_line"] == prof["line"]]
    assert max(s["profile_error_pp_um"] for s in stations) < 1.0


# 2. phase mode keeps the phase under speed error and ripple; the thesis' scheme drifts
@pytest.mark.parametrize("args", [["--speed-error", "1"], ["--speed-ripple", "2"]])
def test_acceptance_2_phase_mode_holds_under_speed_error_and_ripple(capsys, args):
    code, doc = _json(capsys, [DISK, *args])
    assert code == 0
    assert abs(_profile(doc)["phase_error_deg"]) < 0.5


def test_acceptance_2_time_mode_drifts_past_10_deg_within_20_revs_and_grows(capsys, tmp_path):
    rep = tmp_path / "thesis"
    code, doc = _json(capsys, [DISK, "--sync", "time", "--speed-error", "1", "--report", str(rep)])
    prof = _profile(doc)
    # the drifting ellipse is no part: the verdict says so on the M154 line, exit 1
    assert code == 1 and not doc["ok"] and not doc["verdict"]["ok"]
    bad = [d for d in doc["diagnostics"] if d["code"] == "E_OUT_OF_TOLERANCE"]
    assert bad and all(d["line"] == prof["line"] for d in bad)
    revs = np.array(prof["phase_error_revs"])
    curve = np.abs(np.array(prof["phase_error_by_rev_deg"]))
    assert len(curve) >= 30 and np.all(np.diff(revs) == 1)     # every revolution of the cut
    assert curve[revs < revs[0] + 20].max() > 10.0
    # it keeps growing: 1 % of a revolution (3.6 deg) per revolution
    slope = np.polyfit(revs, curve, 1)[0]
    assert slope == pytest.approx(3.6, rel=0.1)
    assert curve[-1] > curve[0] + 90.0
    assert doc["comparison"]["phase_phase_error_deg"] < 0.5 < 10.0 < doc["comparison"]["time_phase_error_deg"]
    assert (rep / "phase.png").stat().st_size > 10_000


# 3. G96 360 m/min at each diameter of Table 5.1
TABLE_5_1 = [(114.3, 33.4), (101.6, 37.6), (88.9, 43.0), (76.2, 50.1), (63.5, 60.1),
             (50.8, 75.2), (38.1, 100.3), (25.4, 150.4), (12.7, 300.8), (6.35, 601.5)]


@pytest.fixture(scope="module")
def fast_machine(tmp_path_factory):
    text = (ROOT / "configs" / "machines" / "linuxcnc-sim-lathe.toml").read_text()
    text = re.sub(r"max_rpm = [0-9.]+", "max_rpm = 20000.0", text)
    text = re.sub(r"accel_rpm_per_s = [0-9.]+", "accel_rpm_per_s = 5000.0", text)
    path = tmp_path_factory.mktemp("machines") / "fast-lathe.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("diameter_mm, freq_hz", TABLE_5_1)
def test_acceptance_3_table_5_1(capsys, tmp_path, fast_machine, diameter_mm, freq_hz):
    prog = tmp_path / f"g96-{diameter_mm}.ngc"
    prog.write_text(f"""G21 G18 G7 G90
G97 S1000 M3
G0 X{diameter_mm + 4} Z1
G0 X{diameter_mm} Z0.5
G96 S360
G95 F0.1
M150 P0 Q1
M154 P30 Q2 R0 K1
G1 Z-0.5
M155 K1
G1 Z-0.7
M151 P15
G0 X{diameter_mm + 6}
M5
M2
""")
    code, doc = _json(capsys, ["--machine", fast_machine, "--material", "none", str(prog)])
    prof = _profile(doc)
    assert prof["freq_hz"] == pytest.approx(freq_hz, abs=0.1)
    feasible = freq_hz <= 72.1          # the current limit (docs/feasibility.md)
    assert code == (0 if feasible else 1) and doc["ok"] == feasible
    errors = [d for d in doc["diagnostics"] if d["severity"] == "error"]
    if feasible:
        assert doc["ticks"] > 0 and not errors
    else:
        assert doc["ticks"] == 0 and any(d["code"] == "E_CURRENT" and d["line"] == 8 for d in errors)


# 4. precision diameter with the state feedback controller
def test_acceptance_4_precision_diameter(capsys):
    code, doc = _json(capsys, [str(EXAMPLES / "precision-diameter.ngc"), "--law", "state-feedback"])
    assert code == 0 and doc["law"] == "state-feedback"
    assert doc["hold"]["ticks"] > 10_000 and doc["hold"]["peak_um"] < 0.5
    infeed = next(o for o in doc["ops"] if o["kind"] == "cut" and o["line"] == 17)   # M150 P10 Q5
    finished = np.mean([s["mean_diameter_mm"] for s in doc["surface"]["stations"]])
    assert finished == pytest.approx(infeed["diameter_before_min_mm"] - 0.040, abs=0.001)
    retract = next(o for o in doc["ops"] if o["kind"] == "retract")
    assert retract["mark_depth_um"] < 0.1


# 6. a bad program or an infeasible job: diagnostics, exit 1, no report
@pytest.mark.parametrize("body, code_", [
    ("G21 G18 G7\nG97 S1280 M3\nG0 G1 X100\nM2\n", "E_MODAL_CONFLICT"),
    ("G21 G18 G7\nG97 S2400 M3\nG0 X30 Z1\nM150 P0\nM154 P30 Q2\nG1 Z-1 F100\nM155\nM151\nM5\nM2\n",
     "E_CURRENT"),
])
def test_acceptance_6_errors_exit_1_without_a_report(capsys, tmp_path, body, code_):
    prog = tmp_path / "bad.ngc"
    prog.write_text(body)
    rep = tmp_path / "rep"
    assert main(["simulate", str(prog), "--report", str(rep)]) == 1
    out, err = capsys.readouterr()
    assert f"[{code_}]" in err and "bad.ngc:" in err          # diagnostics: stderr
    assert "not simulated: 1 error(s)" in out                 # the result: stdout
    assert not rep.exists() and [p.name for p in tmp_path.iterdir()] == ["bad.ngc"]


def test_acceptance_1_the_bundled_actuator_does_it_without_a_hysteresis_warning(disk_doc):
    _, doc = disk_doc
    assert not [d for d in doc["diagnostics"] if d["code"] == "W_HYSTERESIS"]


def test_with_the_bouc_wen_stage_on_the_crests_clip_and_it_is_announced(capsys, tmp_path):
    """Eq 4.43 already holds the hysteresis' average effect; with the Bouc-Wen stage switched on
    as well, 30 um p-p needs ~+-520 V of the +-500 V: the M154 line gets W_HYSTERESIS and the
    clipped crests leave more than 1 um p-p of form error (a real limit, announced, not hidden)."""
    text = (ROOT / "configs" / "actuators" / "lathe.toml").read_text()
    text, count = re.subn(r"(\[hysteresis\][^\[]*?)enabled = false", r"\1enabled = true", text)
    assert count == 1
    act = tmp_path / "lathe-with-bouc-wen.toml"
    act.write_text(text)
    code, doc = _json(capsys, ["--actuator", str(act), DISK])
    prof = _profile(doc)
    warn = [d for d in doc["diagnostics"] if d["code"] == "W_HYSTERESIS"]
    assert len(warn) == 1 and warn[0]["severity"] == "warning" and warn[0]["line"] == prof["line"]
    stations = [s for s in doc["surface"]["stations"] if s["profile_line"] == prof["line"]]
    assert max(s["profile_error_pp_um"] for s in stations) > 1.0
    assert abs(prof["phase_error_deg"]) < 0.5
    # the clipped crests are out of tolerance, and the amplifier limited: no go, on the M154
    assert code == 1 and not doc["verdict"]["ok"]
    errors = [d for d in doc["diagnostics"] if d["severity"] == "error"]
    assert {d["code"] for d in errors} == {"E_OUT_OF_TOLERANCE", "E_AMPLIFIER_LIMITED"}
    assert {d["line"] for d in errors if d["code"] == "E_OUT_OF_TOLERANCE"} == {prof["line"]}
    assert prof["line"] in {d["line"] for d in errors if d["code"] == "E_AMPLIFIER_LIMITED"}


def test_the_runs_form_tolerance_is_what_a_profiles_predicted_tracking_is_held_to(capsys, tmp_path):
    """--tolerance form=... (and a program's tolerance line) reach the scheduler: the disk's
    30 um ellipse, predicted 0.02 um out of form, is refused for a 0.01 um form tolerance with
    E_TRACKING on its M154 line and a way out, and nothing runs; the machine's 0.5 um passes."""
    assert main(["simulate", DISK, "--tolerance", "form=0.01um"]) == 1
    err = capsys.readouterr().err
    assert re.search(r"elliptical-disk\.ngc:16:\d+: error: M154: .* way out: .*\[E_TRACKING\]", err)
    prog = tmp_path / "disk.ngc"
    prog.write_text("(piezoturn tolerance form=0.01um)\n" + Path(DISK).read_text())
    assert main(["simulate", str(prog)]) == 1
    assert "[E_TRACKING]" in capsys.readouterr().err
    assert main(["simulate", DISK, "--tolerance", "form=0.5um"]) == 0


# A shop's Fanuc job: it ends, as nearly every Fanuc program does, with the turret sent home
FANUC_SEAT = """\
%
O4001 (SEAT OVAL)
G21 G18 G40 G99
G50 S2500
T0101
G96 S180 M03
G00 X44.0 Z2.0
M150 P-10
G00 X40.2 Z0.5
G01 Z0.0 F0.05
G01 X40.0 Z-0.1
G01 Z-6.0 F0.08
G00 X44.0
G00 Z0.5
G00 X40.0
M150 P0 Q2
M154 P10 Q2 R0 K2
G01 Z-5.0 F0.06
M155 K2
M150 P-10
M159 Q10
G00 X46.0
M151 P15
G28 U0 W0
M05
M30
%
"""


def test_a_fanuc_job_sent_home_with_g28_u0_w0_is_cut_and_the_turret_goes_to_its_reference(
        tmp_path, capsys):
    prog = tmp_path / "o4001.nc"
    prog.write_text(FANUC_SEAT)
    code, doc = _json(capsys, [str(prog), "--machine", "fanuc-lathe"])
    assert code == 0 and doc["verdict"]["ok"], doc["diagnostics"]
    [f] = doc["features"]
    assert f["kind"] == "profile" and f["form_error_um"] < 0.5
    # G28 went to the machine's reference position (X300 Z200), not through the part to X0 Z0
    mach = load_config("machines", "fanuc-lathe", MachineConfig)
    res = run_dry(prepare(FANUC_SEAT, filename="o4001.nc", machine=mach))
    assert res.finished and res.alarm is None and not np.any(res.fault)
    assert res.trace.x_mm[-1] == pytest.approx(150.0) and res.trace.z_mm[-1] == pytest.approx(200.0)
