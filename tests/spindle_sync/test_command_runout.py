"""piezoturn runout end to end (issue 11 item 7): a sensor log of a datum that runs out, the
M154 words it prints, and a dry run that shows they make the part concentric to that datum --
and that the opposite phase doubles the runout."""

import contextlib
import io
import json
import re

import numpy as np
import pytest

from spindle_sync.cli import main
from spindle_sync.surface import WorkpieceSurface

ECC_UM, HIGH_DEG = 4.0, 137.0           # the datum: 8 um TIR, high spot at 137 deg


def journal(words: str) -> str:
    """A journal re-turned concentric to its datum, the 1-lobe profile from `piezoturn runout`."""
    return f"""(piezoturn stock blank=60.2mm part-z=-5,0mm)
G21 G18 G7 G90 G40 G80
G97 S600 M3
G0 X62 Z2
G0 X60 Z0.5
G95 F0.05
M150 P0 Q1
{words} K1
G1 Z-5.5
M155 K1
G1 Z-6
M151 P15
G0 X66
M5
M2
"""


def run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """What a laser sensor sees of the datum: the blank the dry run models, as radius over the
    spindle angle, with noise and a chip spike."""
    blank = WorkpieceSurface(60.2, bins_per_rev=720, eccentricity_um=ECC_UM,
                             eccentricity_phase_deg=HIGH_DEG)
    rng = np.random.default_rng(11)
    th = np.tile(blank.angles_deg, 3) + np.repeat([0.0, 360.0, 720.0], 720)
    r_um = (np.tile(blank.radius_mm[0], 3) - 30.1) * 1000.0 + rng.normal(0.0, 0.2, th.size)
    r_um[1000] += 800.0
    path = tmp_path_factory.mktemp("runout") / "lts.csv"
    path.write_text("angle_deg,radius_um\n" + "".join(f"{a:.3f},{v:.4f}\n" for a, v in zip(th, r_um)))
    return path


def test_runout_prints_the_words_that_remove_it(log):
    code, out, err = run("runout", str(log))
    assert code == 0 and err == ""
    assert "runout: 8.00 um TIR (1 lobe), high spot at 137.0 deg after the index" in out
    assert "1 spike(s) dropped" in out
    m = re.search(r"M154 P([\d.]+) Q1 R([\d.]+)", out)
    assert m and float(m.group(1)) == pytest.approx(8.0, abs=0.02)
    assert float(m.group(2)) == pytest.approx(317.0, abs=0.2)
    assert "--eccentricity 4.00@137.0" in out
    code, out, _ = run("runout", str(log), "--json")
    doc = json.loads(out)
    assert doc["ok"] and doc["m154"]["Q"] == 1 and doc["checked_rpm"] == 3000.0


def test_the_right_phase_removes_the_runout_and_the_opposite_doubles_it(log, tmp_path):
    _, out, _ = run("runout", str(log), "--json")
    fit = json.loads(out)
    p, r = fit["m154"]["P"], fit["m154"]["R"]
    ecc = fit["eccentricity_option"]
    results = {}
    for name, words in (("right", f"M154 P{p} Q1 R{r}"),
                        ("opposite", f"M154 P{p} Q1 R{(r + 180.0) % 360.0:.1f}")):
        prog = tmp_path / f"{name}.ngc"
        prog.write_text(journal(words))
        code, out, _ = run("simulate", str(prog), "--eccentricity", ecc, "--json")
        results[name] = (code, json.loads(out)["features"][0])
    tir = 2 * ECC_UM
    code, right = results["right"]
    assert code == 0 and right["concentricity_um"] < 0.1 * tir
    code, opposite = results["opposite"]
    assert code == 1 and opposite["concentricity_um"] == pytest.approx(2 * tir, rel=0.05)
    # roundness about the spindle axis cannot tell them apart (both are offset circles)
    assert right["roundness_um"] == pytest.approx(opposite["roundness_um"], abs=0.3)


def test_without_the_profile_the_part_keeps_the_datums_runout(tmp_path):
    prog = tmp_path / "plain.ngc"
    prog.write_text(journal("M150 P0").replace("M155 K1\n", ""))
    code, out, err = run("simulate", str(prog), "--eccentricity", "4@137", "--json")
    [f] = json.loads(out)["features"]
    assert code == 1 and f["concentricity_um"] == pytest.approx(8.0, abs=0.1)
    assert "concentricity (TIR about the datum) 8.0" in err


def test_a_runout_beyond_the_stroke_is_refused(tmp_path):
    th = np.arange(0.0, 360.0, 1.0)
    path = tmp_path / "big.csv"
    path.write_text("angle_deg,radius_um\n" + "".join(
        f"{a},{20.0 * np.cos(np.deg2rad(a))}\n" for a in th))
    code, out, err = run("runout", str(path))
    assert code == 1 and "E_STROKE" not in out and "stroke" in err
    assert "M154" not in out.split("runout:")[1].split("\n", 1)[1]


def test_a_bad_log_is_exit_2(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("angle,value\n")
    code, _, err = run("runout", str(path))
    assert code == 2 and err.count("\n") == 1 and "x.csv:1: expected a header" in err
