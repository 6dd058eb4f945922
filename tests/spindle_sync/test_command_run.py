"""piezoturn run / piezoturn report: issue 6, acceptance 1.

End to end over ptys: ``piezoturn run examples/elliptical-disk.ngc --rt spawn --cnc mock``
completes, and its report agrees with the dry run of the same program: the finished part's worst
form error (``profile_error_pp_um``, the summary's "form error <= X um p-p") within 0.2 um of the
dry run's, and station by station within 0.15 um on average (at most 0.3 um: the first stations
differ most, where the repetitive feedforward starts learning one chunk apart).  The live machine has no cutting force (the sim backend's plant is driven
by the amplifier alone), so the dry run it is compared with is ``piezoturn simulate --material
none``.  ``piezoturn report LOG`` gives the same document again.
"""

import contextlib
import io
import json
from pathlib import Path

import pytest

from spindle_sync.cli import main

ROOT = Path(__file__).resolve().parents[2]
DISK = str(ROOT / "examples" / "elliptical-disk.ngc")
TOLERANCE_UM = 0.2


def _main_json(args):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(args)
    return code, json.loads(buf.getvalue())


def _profile_stations(doc):
    return {round(s["z_mm"], 4): s for s in doc["surface"]["stations"]
            if s.get("profile_line") is not None}


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    log = tmp / "disk.run.jsonl"
    code, doc = _main_json(["run", DISK, "--rt", "spawn", "--cnc", "mock", "--json",
                            "--log", str(log), "--report", str(tmp / "report")])
    return code, doc, log, tmp


@pytest.fixture(scope="module")
def dry():
    return _main_json(["simulate", DISK, "--json", "--material", "none"])


def test_acceptance_1_live_run_completes_and_agrees_with_the_dry_run(live, dry):
    code, doc, log, tmp = live
    assert code == 0 and doc["ok"], doc.get("live")
    assert doc["live"]["finished"] and not doc["live"]["fault"] and not doc["live"]["problems"]
    dcode, ddoc = dry
    assert dcode == 0
    # the same metrics schema as the dry run
    assert set(ddoc) <= set(doc) and set(doc) - set(ddoc) == {"live"}
    assert [(o["line"], o["kind"]) for o in doc["ops"]] == \
        [(o["line"], o["kind"]) for o in ddoc["ops"]]
    live_st, dry_st = _profile_stations(doc), _profile_stations(ddoc)
    common = sorted(set(live_st) & set(dry_st))
    assert len(common) >= 0.9 * len(dry_st) and len(dry_st) >= 10
    diffs = [abs(live_st[z]["profile_error_pp_um"] - dry_st[z]["profile_error_pp_um"])
             for z in common]
    worst_live = max(s["profile_error_pp_um"] for s in live_st.values())
    worst_dry = max(s["profile_error_pp_um"] for s in dry_st.values())
    print(f"profile error: live <= {worst_live:.3f} um p-p, dry run <= {worst_dry:.3f} um p-p, "
          f"largest difference at a station {max(diffs):.3f} um over {len(common)} stations")
    assert abs(worst_live - worst_dry) <= TOLERANCE_UM
    assert sum(diffs) / len(diffs) <= 0.15 and max(diffs) <= 0.3
    # the ellipse itself: 30 um p-p, at the programmed phase, on both
    for z in common:
        assert live_st[z]["profile_pp_um"] == pytest.approx(dry_st[z]["profile_pp_um"], abs=0.3)
        assert abs(live_st[z]["phase_error_deg"]) < 0.5
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    assert prof["freq_hz"] == pytest.approx(42.67, abs=0.01)
    assert (tmp / "report" / "report.html").is_file()
    assert json.loads((tmp / "report" / "metrics.json").read_text()) == doc


def test_report_of_the_log_is_the_same_document(live, tmp_path):
    _, doc, log, _ = live
    code, again = _main_json(["report", str(log), "--json", "--report", str(tmp_path / "r")])
    assert code == 0 and again == doc
    assert (tmp_path / "r" / "tracking.png").is_file()


def test_a_program_with_errors_is_not_run(tmp_path, capsys):
    bad = tmp_path / "bad.ngc"
    bad.write_text("G21 G18 G7\nG97 S1280 M3\nG0 X100 Z1\nM154 P300 Q2\nM2\n")
    code = main(["run", str(bad), "--log", str(tmp_path / "never.jsonl")])
    err = capsys.readouterr().err
    assert code == 1 and "not run" in err
    assert not (tmp_path / "never.jsonl").exists()


def test_report_refuses_a_file_that_is_not_a_run_log(tmp_path, capsys):
    other = tmp_path / "x.jsonl"
    other.write_text('{"kind": "header"}\n')
    assert main(["report", str(other)]) == 1
    assert "not the log of `piezoturn run`" in capsys.readouterr().err
