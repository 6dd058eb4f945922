"""The M156 examples (issue 15, item 5): each feasible, simulated, its part within form and phase.

Each example has its profile file beside it in ``examples/profiles/``; each is dry-run with the
cutting force on (the default material for a profile, 12L14) by ``rst+zpetc`` and by ``pid``;
the finished part's form error against the table (the ideal part: the same C cut with the tool
where the table puts it at the CNC's Z) and the rotation of its whole shape are judged.
"""

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from spindle_sync.cli import main
from spindle_sync.profile_files import load_profile

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
CASES = ["cam-section", "rounded-hexagon", "barrel-oval"]


def _simulate(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["simulate", "--json", *map(str, args)])
    return code, json.loads(out.getvalue()), err.getvalue()


@pytest.fixture(scope="module")
def runs():
    return {(name, law): _simulate(EXAMPLES / f"{name}.ngc", "--law", law)
            for name in CASES for law in ("rst+zpetc", "pid")}


@pytest.mark.parametrize("law", ["rst+zpetc", "pid"])
@pytest.mark.parametrize("name", CASES)
def test_each_example_cuts_its_table_within_form_and_phase(runs, name, law):
    code, doc, err = runs[(name, law)]
    assert code == 0 and doc["ok"], err
    tables = [f for f in doc["features"] if f.get("table")]
    assert len(tables) == 1, doc["features"]
    f = tables[0]
    assert f["table"].startswith("M156 P") and f["stations"] >= 10
    assert f["form_error_um"] <= 0.5, f
    assert abs(f["phase_error_deg"]) < 0.1, f
    assert f["worst_z_mm"] is not None and 0.0 <= f["worst_angle_deg"] < 360.0


def test_the_barrel_is_measured_against_the_table_at_each_z(runs):
    """The ovality grows along Z on the part as in the table: the part's p-p at each station
    is the table's at that Z (so the ideal part followed Z)."""
    code, doc, _ = runs[("barrel-oval", "rst+zpetc")]
    series = load_profile(EXAMPLES / "profiles" / "3.toml").series
    theta = np.arange(3600) / 3600
    body = [s for s in doc["surface"]["stations"] if s["profile_pp_um"] is not None]
    assert len(body) > 150
    for s in body[::20]:
        want = np.ptp(series.evaluate(theta, s["z_mm"]))
        assert s["profile_pp_um"] == pytest.approx(want, abs=0.3), s
    pps = [s["profile_pp_um"] for s in body]
    assert min(pps) < 6.5 and max(pps) > 19.5


def test_the_example_refused_by_rst_names_the_law_that_cuts_it(capsys):
    code = main(["simulate", str(EXAMPLES / "cam-section.ngc"), "--law", "rst"])
    err = capsys.readouterr().err
    assert code == 1 and "cam-section.ngc:14:1: error: M156: at 1280 rpm M156 P1 is predicted" in err
    assert "[E_TRACKING]" in err and "use the rst+zpetc law (--law rst+zpetc)" in err


def test_a_table_too_fast_for_the_current_is_refused_on_its_line_with_numbers(tmp_path, capsys):
    shutil.copytree(EXAMPLES / "profiles", tmp_path / "profiles")
    prog = tmp_path / "cam.ngc"
    prog.write_text((EXAMPLES / "cam-section.ngc").read_text().replace("S1280", "S3000"))
    code = main(["simulate", str(prog)])
    err = capsys.readouterr().err
    assert code == 1
    line = next(ln for ln in err.splitlines() if "[E_CURRENT]" in ln)
    assert line.startswith(f"{prog}:14:1: error: M156: at 3000 rpm M156 P1 needs 0.")
    assert " A at " in line and "the amplifier gives 0.15 A" in line and "reduce the speed to <= " in line


def test_a_malformed_profile_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "1.toml").write_text("[[harmonic]]\nlobes = 3\namplitude_pp_mm = 16\n")
    prog = tmp_path / "cam.ngc"
    prog.write_text((EXAMPLES / "cam-section.ngc").read_text())
    code = main(["simulate", str(prog)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "1.toml: key 'harmonic[0].amplitude_pp_mm'" in err[0]


def _error_wave_pp(result, harmonics):
    """p-p of the tracking error's part in the table's harmonics over the table at full gain,
    settled (the last three quarters), at the true spindle angle."""
    full = result.ideal_gain >= 1.0 - 1e-12
    th, e = result.true_phase_rev[full], (result.position_um - result.ideal_um)[full]
    tail = slice(e.size // 4, e.size)
    w = 2.0 * np.pi * np.outer(th[tail], harmonics)
    basis = np.column_stack([np.cos(w), np.sin(w), np.ones(w.shape[0])])
    coef = np.linalg.lstsq(basis, e[tail], rcond=None)[0]
    grid = 2.0 * np.pi * np.outer(np.arange(3600) / 3600, harmonics)
    return float(np.ptp(np.column_stack([np.cos(grid), np.sin(grid)]) @ coef[:-1]))


@pytest.mark.parametrize("name, rpm, law, harmonics", [
    ("cam-section", 1000, "rst", [2, 3]), ("cam-section", 1280, "rst+zpetc", [2, 3]),
    ("rounded-hexagon", 400, "rst", list(range(6, 73, 6)))])
def test_the_predicted_form_error_is_what_the_dry_run_tracks_before_any_learning(name, rpm, law,
                                                                                  harmonics):
    """The whole dry run (C loop, non-linear plant, noise, encoder), learning and force off:
    the tracking error in the table's harmonics is what feasibility predicted."""
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.prepare import prepare
    path = EXAMPLES / f"{name}.ngc"
    text = path.read_text()
    text = text.replace(text[text.index("G97 S"):].split()[1], f"S{rpm}", 1)
    prep = prepare(text, filename=str(path), law=law)
    assert prep.ok, [d.format() for d in prep.diagnostics.items]
    predicted = next(o for o in prep.schedule.ops if o.kind == "profile_table").predicted_error_pp_um
    simulated = _error_wave_pp(run_dry(prep, DryRunOptions(material=None, repetitive=False)), harmonics)
    print(f"{name} {law} {rpm} rpm: predicted {predicted:.4f} um p-p, simulated {simulated:.4f}")
    assert simulated == pytest.approx(predicted, rel=0.1, abs=0.004)


def test_a_table_beyond_the_stroke_is_refused_on_its_line_with_numbers(tmp_path, capsys):
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "1.toml").write_text(
        "[[harmonic]]\nlobes = 3\namplitude_pp_um = 30.0\n[[harmonic]]\nlobes = 2\n"
        "amplitude_pp_um = 10.0\n")
    prog = tmp_path / "cam.ngc"
    prog.write_text((EXAMPLES / "cam-section.ngc").read_text())
    code = main(["simulate", str(prog)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if "[E_STROKE]" in ln]
    assert code == 1 and len(err) == 1          # one error per code and line
    assert err[0].startswith(f"{prog}:14:1: error: M156: M156 P1 at its deepest (20.00 um about "
                             "the offset 0 um) puts the actuator at 20 um; the stroke is -16.9 .. 16.9 um")
    assert "its 37.76 um depth range exceeds the stroke -16.9 .. 16.9 um: scale the table down" in err[0]
