"""The features of the finished part (issue 11 items 1 and 2): plunge-and-dwell programs and
programs that start at the cut have a measured part; features carry their Z range and source
line; edges are apart from the figures; a station does not widen with the part's length.

The programs are written as a machinist would, from docs/m-codes.md and docs/simulate.md."""

import contextlib
import io
import json

import numpy as np
import pytest

from spindle_sync.cli import main
from spindle_sync.report import summary_text
from spindle_sync.features import concentricity_um, diameter_error_um, form_error_um

# thesis Sec 5.2 as a plunge and dwell: plunge with the piezo standing off, back off, start the
# ellipse in the air, feed in again so that its valleys just meet the rim, dwell, retract
PLUNGE_AND_DWELL_ELLIPSE = """\
(plunge-and-dwell ellipse: 12L14 disk 100 mm, 2 lobes 30 um p-p at 1280 rpm = 42.67 Hz)
G21 G18 G7 G90 G40 G80
G97 S1280 M3
G0 X104 Z-1.2
M150 P-15
G0 X100.4
G95 G1 X100 F0.05
G0 X100.2
M150 P0 Q1
M154 P30 Q2 R0 K1
G1 X100 F0.01
G4 P5
M151 P15
M159 Q10
G0 X110
G0 Z10
M5
M2
"""
# thesis Sec 5.5: plunge, half speed for the dwell, 20 um in-feed, micro-retract
PRECISION_DIAMETER = """\
G21 G18 G7 G90 G40 G80
G97 S640 M3
G0 X104 Z-1
M150 P-10
G0 X101
G95 G1 X100 F0.05
M152 P50
M150 P10 Q5
G4 P8
M159 Q5
M151 P15
M153
G0 X110
G0 Z10
M5
M2
"""
# the first move goes straight to the start point, at the work
START_AT_THE_CUT = """\
G21 G18 G7 G90 G40 G80
G97 S1280 M3
G0 X100 Z0.5
G95 F0.05
M150 P0 Q1
M154 P30 Q2 R0 K1
G1 Z-2.9
M155 K1
G1 Z-3.2
M151 P15
G0 X110
M5
M2
"""


def section_along_z(length_mm: float) -> str:
    return f"""\
G21 G18 G7 G90 G40 G80
G97 S800 M3
G0 X44 Z2
G0 X40 Z1
G95 F0.08
M150 P0 Q1
G1 Z0.5
M154 P20 Q2 R90 K2
G1 Z-{length_mm:g}
M155 K2
G1 Z-{length_mm + 1:g}
M151
G0 X46
M5
M2
"""


def simulate(tmp_path, text: str, *args: str, name: str = "p.ngc"):
    prog = tmp_path / name
    prog.write_text(text)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["simulate", "--json", str(prog), *args])
    return code, json.loads(out.getvalue()), err.getvalue()


@pytest.fixture(scope="module")
def pd_ellipse(tmp_path_factory):
    return simulate(tmp_path_factory.mktemp("pd"), PLUNGE_AND_DWELL_ELLIPSE, "--speed-error", "1")


def test_plunge_and_dwell_ellipse_has_a_measured_part(pd_ellipse):
    code, doc, err = pd_ellipse
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    assert prof["freq_hz"] == pytest.approx(42.67, abs=0.005) and prof["line"] == 10
    [f] = doc["features"]
    assert (f["kind"], f["line"], f["cnc_line"]) == ("profile", 10, 11)   # the M154, cut in G1
    assert (f["z_min_mm"], f["z_max_mm"]) == (-1.4, -1.0)                  # under the tool
    assert f["lobes"] == 2 and f["pp_um"] == 30.0 and f["phase_error_deg"] is not None
    assert doc["verdict"]["features"][0]["feature"] == 1
    # judged: the feed stops at 10 um/rev, one revolution later the chip and its ~15 N end in a
    # few ticks and the tool springs ~1 um into the work (the seam; the dwell cannot take it back)
    assert code == 1 and not doc["verdict"]["ok"] and f["form_error_um"] > 1.0
    assert f["seam"]["line"] == 11 and f["seam"]["angle_deg"] == pytest.approx(
        f["seam"]["deepest_deg"], abs=15.0)
    [d] = [d for d in doc["diagnostics"] if d["code"] == "E_OUT_OF_TOLERANCE"]
    assert d["line"] == 10 and "is the seam where the feed of line 11 stopped" in d["message"]
    assert doc["stock"].startswith("blank D 100.400 mm, Z -1.400 .. -1.000 mm")


def test_the_plunge_and_dwell_example_cuts_the_ellipse_within_0_3_um_after_learning(tmp_path):
    """Issue 11's bar: force and sensor noise on, the repetitive feedforward learning through the
    feed-in, the spark-out and the dwell, the spindle 1 % off its commanded speed."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / "examples" / "plunge-and-dwell-ellipse.ngc")
    code, doc, err = simulate(tmp_path, text.read_text(), "--speed-error", "1")
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    assert prof["freq_hz"] == pytest.approx(42.67, abs=0.005)
    [f] = doc["features"]
    assert (f["kind"], f["line"]) == ("profile", prof["line"]) and f["lobes"] == 2
    assert f["form_error_um"] <= 0.3 and abs(f["phase_error_deg"]) < 0.1
    assert abs(f["diameter_error_um"]) < 1.0 and f["mark_um"] < 0.1
    assert code == 0 and doc["verdict"]["ok"], err
    # the spark-out's own seam is a 0.1 um chip's: the part's deepest point is not at a feed's stop
    assert f["seam"] is None


def test_plunge_and_dwell_ellipse_without_force_is_within_0_3_um_and_0_1_deg(tmp_path):
    code, doc, _ = simulate(tmp_path, PLUNGE_AND_DWELL_ELLIPSE, "--speed-error", "1",
                            "--material", "none")
    [f] = doc["features"]
    assert code == 0 and doc["verdict"]["ok"]
    assert f["form_error_um"] < 0.3 and abs(f["phase_error_deg"]) < 0.1


def test_precision_diameter_is_within_1_um_of_the_commanded_diameter(tmp_path):
    code, doc, _ = simulate(tmp_path, PRECISION_DIAMETER, "--law", "state-feedback")
    [f] = doc["features"]
    assert (f["kind"], f["line"], f["cnc_line"]) == ("round", 8, 9)      # the M150 in-feed, in G4
    assert f["commanded_diameter_mm"] == pytest.approx(100.0 - 0.020, abs=1e-6)
    assert abs(f["diameter_error_um"]) < 1.0
    assert f["diameter_mm"] == pytest.approx(f["commanded_diameter_mm"], abs=0.001)
    assert f["mark_line"] == 11 and f["mark_um"] < 0.1                    # the M151 left none
    assert doc["hold"]["peak_um"] is not None


def test_a_program_that_starts_at_the_cut_has_a_measured_part(tmp_path):
    code, doc, _ = simulate(tmp_path, START_AT_THE_CUT)
    [f] = doc["features"]
    assert (f["kind"], f["line"], f["cnc_line"]) == ("profile", 6, 7)
    assert f["form_error_um"] < 0.5 and code == 0


def test_edges_are_reported_apart_and_never_as_the_figure(tmp_path):
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / "examples" / "elliptical-disk.ngc").read_text()
    code, doc, _ = simulate(tmp_path, text)
    [f] = doc["features"]
    assert (f["z_min_mm"], f["z_max_mm"]) == (-2.4, 0.0)                  # the 2.4 mm rim
    assert (f["body_z_min_mm"], f["body_z_max_mm"]) == (-2.0, -0.4)       # a tool width less
    assert [(e["kind"], e["z_min_mm"], e["z_max_mm"]) for e in f["edges"]] == [
        ("exit", -2.4, -2.0), ("entry", -0.4, 0.0)]
    body = [s for s in doc["surface"]["stations"] if s["feature"] == 1 and s["edge"] is None]
    assert len(body) == 16
    assert f["form_error_um"] == max(s["profile_error_pp_um"] for s in body)
    edges = [s for s in doc["surface"]["stations"] if s["edge"] is not None]
    assert len(edges) == 8 and all(s["feature"] == 1 for s in edges)


def test_a_station_measures_the_same_on_a_long_part(tmp_path):
    short = simulate(tmp_path, section_along_z(6.0), "--material", "none", name="short.ngc")[1]
    long_ = simulate(tmp_path, section_along_z(60.0), "--material", "none", name="long.ngc")[1]
    fs, fl = short["features"][0], long_["features"][0]
    assert fl["body_z_max_mm"] - fl["body_z_min_mm"] > 55.0
    widths = {round(b["z_mm"] - a["z_mm"], 6) for d in (short, long_)
              for a, b in zip(d["surface"]["stations"], d["surface"]["stations"][1:])}
    assert widths == {0.1}
    assert fs["form_error_um"] < 0.5 and fl["form_error_um"] < 0.5
    assert abs(fl["form_error_um"] - fs["form_error_um"]) < 0.15


def test_a_profile_ramped_out_in_the_work_leaves_no_surface(tmp_path):
    # M155 with the tool still at the rim: the ramp-out cuts the valleys again
    text = PLUNGE_AND_DWELL_ELLIPSE.replace("M151 P15\n", "M155 K1\n")
    code, doc, err = simulate(tmp_path, text, "--material", "none")
    assert code == 1
    [d] = [d for d in doc["diagnostics"] if d["code"] == "E_NO_SURFACE"]
    assert d["line"] == 10 and "retract before M155" in d["message"]
    assert "p.ngc:10:1: error: M154: the profile left no surface" in err


# A shop's bore-land plunge: the profile comes on at the end of the feed, not stood off
BORE_LAND_PLUNGE = """\
(3-lobe section into a 40 mm land: plunge, spark out, dwell)
G21 G18 G7 G90
T2 M6
G97 S900 M3
G0 X44 Z-3
M150 P-15
G0 X40.4
G95 G1 X40.05 F0.02        (rough plunge, piezo off the work)
{back_off}M150 P0 Q2
M154 P12 Q3 R0 K1           (3 lobes 12 um p-p)
G1 X40.0 F0.01
G1 X39.996 F0.0001          (spark-out 2 um)
G4 P1
M151 P15
M159 Q10
G0 X46
M151 P15
M5
M2
"""


def test_a_profile_at_full_gain_with_too_little_feed_left_says_so_and_the_way_out_cuts(tmp_path):
    code, doc, err = simulate(tmp_path, BORE_LAND_PLUNGE.format(back_off=""))
    assert code == 1
    [d] = [d for d in doc["diagnostics"] if d["code"] == "E_NO_SURFACE"]
    # full gain came on the spark-out (line 12): 2 um of radius left against 6 um of crest
    assert d["line"] == 10 and "at full gain (from " in d["message"] and "line 12)" in d["message"]
    assert "less than the 6.0 um its crests stand out" in d["message"]
    assert "stand the tool off before M154 and feed in at least 6.0 um" in d["message"]
    fed = float(d["message"].split("slide fed only ")[1].split(" um")[0])
    assert 1.5 <= fed <= 2.0                      # the spark-out's 2 um on the diameter's radius
    # the way out it names: a back-off before the profile comes on, then feed in at full profile
    code, doc, _ = simulate(tmp_path, BORE_LAND_PLUNGE.format(back_off="G0 X40.2\n"))
    assert code == 0 and doc["verdict"]["ok"]
    assert doc["features"][0]["kind"] == "profile"


def test_a_profile_whose_ramp_never_ends_says_so(tmp_path):
    text = """\
G21 G18 G7 G90 G40 G80
T1 M6
G97 S900 M3
G0 X44 Z1
M150 P-15
G0 X40 Z0.2
G95 F0.05
M150 P0 Q2
G1 Z0
M154 P10 Q2 R0 K8           (an 8-revolution ramp ...)
G1 Z-0.15                   (... over a 3-revolution pass)
M155 K1
M150 P-15
M159 Q10
G0 X50
M151 P15
M2
"""
    code, doc, _ = simulate(tmp_path, text)
    assert code == 1
    [d] = [d for d in doc["diagnostics"] if d["code"] == "E_NO_SURFACE"]
    assert d["line"] == 10 and "it never reached full gain" in d["message"]
    assert "no revolution at full gain on the part" in summary_text(doc)


def test_the_figures_are_the_finished_part_against_the_ideal_part():
    th = np.deg2rad(np.arange(360) + 0.5)
    ideal = 50.0 - 0.015 * np.cos(2 * th)[None]
    real = ideal + 0.0002 * np.cos(7 * th)[None] - 0.0001                  # 0.4 um p-p, -0.2 um D
    assert form_error_um(real, ideal)[0] == pytest.approx(0.4, abs=1e-3)
    assert diameter_error_um(real, ideal)[0] == pytest.approx(-0.2, abs=1e-6)
    # the ellipse's own lobes are no eccentricity: TIR about the spindle axis is the form
    assert concentricity_um(real, ideal, np.rad2deg(th), 0.0, 0.0)[0] == pytest.approx(0.4, abs=2e-3)
