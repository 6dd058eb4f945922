"""The dry-run report: files, atomic replacement, summary."""

import json
from pathlib import Path

import numpy as np
import pytest

from spindle_sync import report
from spindle_sync.dryrun import DryRunOptions, run_dry
from spindle_sync.prepare import prepare
from spindle_sync.metrics import compute_metrics

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def run():
    prepared = prepare((EXAMPLES / "eccentricity-removal.ngc").read_text(), filename="ecc.ngc")
    res = run_dry(prepared, DryRunOptions(max_time_s=6.0))
    doc, extra = compute_metrics(res)
    return res, doc, extra


def test_report_has_every_part(tmp_path, run):
    res, doc, extra = run
    out = report.write_report(tmp_path / "rep", res, doc, extra)
    names = {p.name for p in out.iterdir()}
    assert {"metrics.json", "report.html", "summary.txt", "tracking.png", "section.png",
            "amplifier.png", "spindle.png", "phase.png"} <= names
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(doc))
    html = (out / "report.html").read_text()
    assert all(f"src='{n}'" in html for n in ("tracking.png", "section.png", "amplifier.png"))
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]       # no temporary left beside it


def test_a_failed_report_leaves_the_previous_one(tmp_path, run, monkeypatch):
    res, doc, extra = run
    out = report.write_report(tmp_path / "rep", res, doc, extra)
    before = (out / "metrics.json").read_text()

    def boom(*a, **k):
        raise RuntimeError("disk full")
    monkeypatch.setattr(report, "_plot_amplifier", boom)
    with pytest.raises(RuntimeError):
        report.write_report(tmp_path / "rep", res, dict(doc, ticks=0), extra)
    assert (out / "metrics.json").read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]


def test_summary_names_each_profile_with_its_numbers(run):
    _, doc, _ = run
    text = report.summary_text(doc)
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    assert f"line {prof['line']:>4} profile" in text and f"{prof['freq_hz']:.2f} Hz" in text
    assert "amplifier: peak" in text


def test_report_is_readable_by_others(tmp_path, run):
    """mkdtemp/mkstemp create private files; the finished report must follow the umask."""
    import os
    import stat
    res, doc, extra = run
    old = os.umask(0o022)
    try:
        out = report.write_report(tmp_path / "rep", res, doc, extra)
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert stat.S_IMODE((out / "metrics.json").stat().st_mode) == 0o644


@pytest.fixture(scope="module")
def disk_run():
    res = run_dry(prepare((EXAMPLES / "elliptical-disk.ngc").read_text(), filename="disk.ngc"))
    doc, extra = compute_metrics(res)
    return res, doc, extra


def test_the_first_page_is_the_verdict_table(tmp_path, disk_run):
    res, doc, extra = disk_run
    out = report.write_report(tmp_path / "rep", res, doc, extra)
    html = (out / "report.html").read_text()
    body = html[html.index("<body>"):]
    first_page = body[:body.index("</div>")]
    assert first_page.count("<h2") == 1 and "<h2 class='ok'>Verdict: OK" in first_page
    assert "<th>form error um p-p</th>" in first_page and "<th>concentricity um</th>" in first_page
    assert "<td>1</td><td>16</td><td>M154 2-lobe 30 um p-p</td>" in first_page
    assert "Stock: blank D 100.200 mm" in first_page and "Tolerances: form 0.5 um" in first_page
    assert body.index("Verdict") < body.index("<h2>Summary</h2>") < body.index("<h2>Plots</h2>")
    assert "page-break-after" in html


def test_polar_plots_have_a_radial_scale_in_um():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure()
    ax = fig.add_subplot(projection="polar")
    dev = 7.7 * np.cos(np.linspace(0.0, 2 * np.pi, 360))
    report._rings(ax, dev, 12.0)
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert labels == ["-10 um", "-5 um", "0 um", "+5 um", "+10 um"]
    assert ax.get_yticks()[2] == 12.0                  # 0 um of deviation at the offset ring
    plt.close(fig)


def test_the_tracking_plot_zooms_on_the_main_op(disk_run):
    res, doc, extra = disk_run
    whole, tail, op = report._main_window(res, doc, extra)
    prof = next(o for o in res.prepared.schedule.ops if o.kind == "profile")
    assert op == prof.schedule_index
    w = extra["windows"][op]
    inside = np.flatnonzero(w)
    assert whole.start <= inside[0] and whole.stop >= inside[-1]
    assert whole.stop - whole.start < 1.2 * inside.size + 100      # the op, not the program
    rev = 60.0 / 1280.0 / res.dt_s
    assert tail.stop - tail.start == pytest.approx(3 * rev, abs=2)  # its last 3 revolutions


def test_a_profile_table_is_drawn_unrolled_over_angle_and_z(tmp_path):
    """An M156 feature gets unrolled.png (asked for, finished, form error over angle x Z) and
    its polar section; a part without a table gets no unrolled plot."""
    path = EXAMPLES / "barrel-oval.ngc"
    prepared = prepare(path.read_text(), filename=str(path))
    res = run_dry(prepared, DryRunOptions())
    doc, extra = compute_metrics(res)
    out = report.write_report(tmp_path / "rep", res, doc, extra)
    assert {"unrolled.png", "section.png"} <= {p.name for p in out.iterdir()}
    html = (out / "report.html").read_text()
    assert "src='unrolled.png'" in html and "unrolled (angle x Z)" in html
    summary = (out / "summary.txt").read_text()
    assert "M156 P3 profile table, 20.00 um p-p" in summary and "(worst at Z " in summary


def test_a_part_without_a_table_has_no_unrolled_plot(tmp_path, run):
    res, doc, extra = run
    out = report.write_report(tmp_path / "rep", res, doc, extra)
    assert "unrolled.png" not in {p.name for p in out.iterdir()}


def test_long_series_are_plotted_as_their_envelope_with_every_peak():
    rng = np.random.default_rng(3)
    t = np.arange(162_047) * 2e-4
    y = np.cumsum(rng.normal(size=t.size)) + 5.0 * (np.arange(t.size) == 99_999)   # one spike
    x, e = report.plot_envelope(t, y)
    assert x.size <= 2 * report.PLOT_BUCKETS + 2 + 162_047 // report.PLOT_BUCKETS
    idx = np.searchsorted(t, x)
    assert np.all(np.diff(idx) > 0) and np.array_equal(t[idx], x) and np.array_equal(y[idx], e)
    assert idx[0] == 0 and idx[-1] == t.size - 1                   # both ends kept
    m = -(-t.size // report.PLOT_BUCKETS)
    for b in range(0, t.size // m * m, m):                         # each bucket's extremes
        kept = e[(idx >= b) & (idx < b + m)]
        assert kept.max() == y[b:b + m].max() and kept.min() == y[b:b + m].min()
    assert e.max() == y.max() and e.min() == y.min()
    short = np.arange(4 * report.PLOT_BUCKETS, dtype=float)
    assert report.plot_envelope(short, short)[0].size == short.size   # short: drawn whole
    y[5] = np.nan                                                  # not finite: drawn whole
    assert report.plot_envelope(t, y)[0].size == t.size
