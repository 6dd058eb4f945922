"""The dry-run report: metrics.json, PNG plots, report.html, and the summary on the terminal.

:func:`write_report` builds the whole report in a temporary directory beside ``DIR`` and then
renames it into place, so ``DIR`` holds either the previous report or the complete new one, never
a partial one.  Plots (matplotlib, Agg backend):

``tracking.png``
    The program's command at the real spindle angle, the tool position and the error over time,
    the whole run and a few revolutions of the main operation (the thesis' figure style).
``section.png``
    Polar plots of the finished section at up to three Z stations against the command.
``amplifier.png``
    Amplifier voltage and current against their limits.
``spindle.png``
    Commanded and actual spindle speed.
``phase.png``
    Phase error of each profile per revolution (with ``--sync time``: the thesis' scheme
    against the encoder-phase schedule).

Examples
--------
>>> print(summary_text({"ok": True, "duration_s": 1.5, "ticks": 7500, "sync": "phase",
...     "law": "rst+zpetc", "ops": [], "hold": {"rms_um": None, "peak_um": None},
...     "amplifier": {"peak_current_a": 0.1, "peak_voltage_v": 300.0, "saturated_ticks": 0,
...                   "current_limit_a": 0.15}, "surface": {"stations": []}}))
dry run: 1.50 s of machine time, 7500 loop ticks, sync phase, law rst+zpetc
amplifier: peak 300 V, 0.100 A (limit 0.15 A), 0 limited ticks
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from spindle_sync.output import atomic_directory, write_json_atomic

__all__ = ["write_report", "summary_text", "plot_envelope", "PLOT_BUCKETS"]


def _fmt(v, spec: str, none: str = "-") -> str:
    return none if v is None else format(v, spec)


def _verdict_lines(doc: dict) -> list[str]:
    """The verdict, per feature, in the machinist's units (mm for sizes, um for errors)."""
    v = doc.get("verdict")
    if v is None:
        return []
    errors = [d for d in doc.get("diagnostics", []) if d["severity"] == "error"]
    if v["ok"]:
        head = ("verdict: OK -- every feature within tolerance, the amplifier never limited "
                "during an actuator op")
    elif not v.get("completed", True):
        head = f"verdict: FAIL -- the run did not complete ({len(errors)} error(s))"
    else:
        head = f"verdict: FAIL -- {len(errors)} problem(s), each on its line (stderr)"
    lines = [head]
    checks = {f["feature"]: {c["name"]: c for c in f["checks"]} for f in v.get("features", [])}
    for f in doc.get("features", []):
        ck = checks.get(f["feature"], {})
        ok = all(c["ok"] for c in ck.values())
        what = (f"{f['table']} profile table, {f['pp_um']:.2f} um p-p" if f.get("table") else
                f"M154 {f['lobes']}-lobe {f['pp_um']:g} um p-p profile" if f["kind"] == "profile"
                else ("diameter" + (f" (op line {f['op']['line']} {f['op']['code']})"
                                    if f.get("op") and f["line"] == f["op"]["line"] else "")))
        lines.append(f"  feature {f['feature']}: line {f['line']}, {what}, Z "
                     f"{f['body_z_min_mm']:.2f} .. {f['body_z_max_mm']:.2f} mm: "
                     f"{'OK' if ok else 'OUT OF TOLERANCE'}")

        def fig(name, text):
            c = ck.get(name)
            if c is None:
                return text
            return f"{text} {'<=' if c['ok'] else '> '} {c['tolerance_um']:g}" + ("" if c["ok"] else " OUT")
        parts = [fig("diameter", f"D {f['diameter_mm']:.4f} mm, error {f['diameter_error_um']:+.2f} um"),
                 fig("form", f"form {f['form_error_um']:.3f} um p-p"
                     + (f" (worst at Z {f['worst_z_mm']:.2f} mm, {f['worst_angle_deg']:.0f} deg)"
                        if f.get("table") and f.get("worst_angle_deg") is not None else "")),
                 fig("concentricity", f"concentricity {f['concentricity_um']:.3f} um")]
        if f.get("phase_error_deg") is not None:
            parts.append(f"phase {f['phase_error_deg']:+.3f} deg")
        if f.get("mark_um") is not None:
            parts.append(fig("mark", f"mark {f['mark_um']:.3f} um (M151 line {f['mark_line']})"))
        lines.append("      " + ", ".join(parts))
        if f.get("edges"):
            lines.append("      edges, not judged: " + ", ".join(
                f"{e['kind']} Z {e['z_min_mm']:.2f} .. {e['z_max_mm']:.2f} form "
                f"{e['form_error_um']:.3f} um p-p" for e in f["edges"]))
    tol = v.get("tolerances")
    if tol:
        from spindle_sync.tolerances import Tolerances
        lines.append(f"  tolerances: {Tolerances.from_dict(tol).text()}")
    if doc.get("stock"):
        lines.append(f"stock: {doc['stock']}")
    return lines


def summary_text(doc: dict) -> str:
    """The short summary printed on the terminal: the verdict first.

    Parameters
    ----------
    doc : dict
        The metrics document.

    Returns
    -------
    str
    """
    lines = _verdict_lines(doc)
    run = "live run" if "live" in doc else "dry run"
    lines.append(f"{run}: {doc['duration_s']:.2f} s of machine time, {doc['ticks']} loop ticks, "
                 f"sync {doc.get('sync', 'phase')}, law {doc.get('law', '?')}")
    for op in doc["ops"]:
        if op.get("tracking_rms_um") is None and op["kind"] not in ("profile",):
            continue
        text = f"  line {op['line']:>4} {op['kind']:<15}"
        if op["kind"] == "profile":
            text += f" {op['freq_hz']:.2f} Hz {op['pp_um']:g} um p-p"
            # the part's phase is the feature's (the verdict above); this is the tool path's in
            # its worst revolution on the part, contact transients included (the first bite,
            # the chip ending at an exit face), which later revolutions may cut over
            ph = op.get("phase_error_deg")
            text += (f", tool path phase error {ph:.2f} deg (worst revolution)" if ph is not None
                     else ", no revolution at full gain on the part (no phase to measure)")
        text += (f", tracking {_fmt(op.get('tracking_rms_um'), '.3f')} um RMS / "
                 f"{_fmt(op.get('tracking_peak_um'), '.3f')} um peak")
        if op.get("diameter_after_mm") is not None and op["kind"] == "cut":
            text += f", diameter {op['diameter_before_mm']:.4f} -> {op['diameter_after_mm']:.4f} mm"
        if op.get("mark_depth_um") is not None and op["kind"] == "retract":
            text += f", mark {op['mark_depth_um']:.3f} um"
        lines.append(text)
    h = doc["hold"]
    if h.get("peak_um") is not None:
        lines.append(f"hold: {h['rms_um']:.3f} um RMS, {h['peak_um']:.3f} um peak")
    a = doc["amplifier"]
    lines.append(f"amplifier: peak {a['peak_voltage_v']:.0f} V, {a['peak_current_a']:.3f} A "
                 f"(limit {a.get('current_limit_a', float('nan')):g} A), "
                 f"{a['saturated_ticks']} limited ticks")
    if doc.get("alarm"):
        lines.append(f"CNC {doc['alarm']}")
    if "comparison" in doc:
        c = doc["comparison"]
        lines.append(f"sync comparison: time (thesis) {c['time_phase_error_deg']:.2f} deg, "
                     f"phase (encoder) {c['phase_phase_error_deg']:.2f} deg")
    return "\n".join(lines)


def write_report(out_dir, result, doc: dict, extra: dict, *, comparison=None) -> Path:
    """Write metrics.json, the plots and report.html into ``out_dir``, atomically.

    Parameters
    ----------
    out_dir : path
        The report directory (replaced as a whole).
    result : spindle_sync.dryrun.DryRunResult
    doc, extra : dict
        From :func:`spindle_sync.metrics.compute_metrics`.
    comparison : tuple, optional
        ``(result, doc, extra)`` of the other sync mode, drawn in ``phase.png``.

    Returns
    -------
    pathlib.Path
        The report directory.
    """
    with atomic_directory(out_dir) as tmp:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        plots = []
        plots.append(_plot_tracking(plt, tmp, result, doc, extra))
        plots.append(_plot_section(plt, tmp, result, doc, extra))
        p = _plot_unrolled(plt, tmp, result, doc, extra)
        if p:
            plots.append(p)
        plots.append(_plot_amplifier(plt, tmp, result, doc, extra))
        plots.append(_plot_spindle(plt, tmp, result))
        p = _plot_phase(plt, tmp, result, extra, comparison)
        if p:
            plots.append(p)
        write_json_atomic(tmp / "metrics.json", doc)
        (tmp / "summary.txt").write_text(summary_text(doc) + "\n", encoding="utf-8")
        (tmp / "report.html").write_text(_html(result, doc, plots), encoding="utf-8")
    return Path(out_dir).resolve()


# ------------------------------------------------------------------------------------- plots
def _main_op(result, doc, extra) -> int | None:
    """The schedule op of the headline feature (the first profile's, else the first feature's),
    else the op under way longest."""
    windows = extra.get("windows") or {}
    for f in sorted(doc.get("features", []), key=lambda f: f["kind"] != "profile"):
        sop = next((o for o in result.prepared.schedule.ops if o.line == f["line"]), None)
        if sop is not None and sop.schedule_index in windows:
            return sop.schedule_index
    sizes = {i: int(w.sum()) for i, w in windows.items() if w.any()}
    return max(sizes, key=sizes.get) if sizes else None


def _main_window(result, doc, extra) -> tuple[slice, slice, int | None]:
    """The main op's ticks (with a margin) and its last few revolutions."""
    n = result.ticks
    op = _main_op(result, doc, extra)
    w = extra.get("windows", {}).get(op) if op is not None else None
    if w is None or not w.any():
        return slice(0, n), slice(max(0, n - 2000), n), None
    k = np.flatnonzero(w)
    a, b = int(k[0]), int(k[-1]) + 1
    margin = max((b - a) // 20, 50)
    rpm = max(float(np.abs(result.trace.rpm[min(b - 1, n - 1)])), 1.0)
    rev = int(60.0 / rpm / result.dt_s)
    tail = slice(max(a, b - 3 * rev), b)
    return slice(max(0, a - margin), min(n, b + margin)), tail, op


# Buckets per plotted line: twice the plots' width in pixels (10 in at 100 dpi).
PLOT_BUCKETS = 2000


def plot_envelope(x, y, buckets: int = PLOT_BUCKETS) -> tuple[np.ndarray, np.ndarray]:
    """A long series cut to each bucket's lowest and highest point, in their order, with both
    ends kept: drawn as a line at the plots' resolution it is the same line (every peak stays),
    and drawing and laying out a plot no longer grow with the length of the run.

    Parameters
    ----------
    x, y : array_like
        The series (one length); returned whole when it has at most ``4 buckets`` points or
        a value that is not finite.
    buckets : int

    Returns
    -------
    tuple of numpy.ndarray
        ``(x, y)`` at the kept points.

    Examples
    --------
    >>> t = np.arange(100_000) * 2e-4
    >>> x, y = plot_envelope(t, np.sin(2 * np.pi * 3.0 * t))
    >>> int(x.size) <= 2 * PLOT_BUCKETS + 50, float(y.max()) == float(np.sin(2 * np.pi * 3.0 * t).max())
    (True, True)
    """
    x, y = np.asarray(x), np.asarray(y)
    n = y.size
    if n <= 4 * buckets or not np.all(np.isfinite(y)):
        return x, y
    m = -(-n // buckets)                  # points per bucket
    nb = n // m
    rows = y[:nb * m].reshape(nb, m)
    base = np.arange(nb) * m
    keep = np.concatenate((base + rows.argmin(axis=1), base + rows.argmax(axis=1),
                           [0, n - 1], np.arange(nb * m, n)))
    keep = np.unique(keep)
    return x[keep], y[keep]


def _line(ax, x, y, *args, **kwargs):
    """``ax.plot`` of :func:`plot_envelope` of the series."""
    return ax.plot(*plot_envelope(x, y), *args, **kwargs)


def _save(plt, fig, path: Path, name: str, title: str) -> tuple[str, str]:
    fig.savefig(path / name, dpi=100)
    plt.close(fig)
    return name, title


def _plot_tracking(plt, path, result, doc, extra):
    t = result.trace.time_s
    err = result.position_um - result.ideal_um
    win, tail, op = _main_window(result, doc, extra)
    sop = result.prepared.schedule.op_for_schedule_index(op) if op is not None else None
    name = f"line {sop.line} {sop.code} ({sop.kind})" if sop is not None else "the run"
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), layout="constrained")
    ax = axes[0]
    _line(ax, t, result.ideal_um, lw=0.8, label="command (the program at the spindle angle)")
    _line(ax, t, result.position_um, lw=0.8, label="tool position")
    ax.axvspan(t[win.start], t[win.stop - 1], color="C2", alpha=0.15, label=f"main op: {name}")
    ax.set(ylabel="um (+ into the work)", title="whole program")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax = axes[1]
    _line(ax, t[win], result.ideal_um[win], lw=0.8, label="command")
    _line(ax, t[win], result.position_um[win], lw=0.8, label="tool position")
    ax.set(ylabel="um", title=f"the main op, {name}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax = axes[2]
    ax.plot(t[tail], result.ideal_um[tail], lw=1.2, label="command")
    ax.plot(t[tail], result.position_um[tail], "--", lw=1.2, label="tool position")
    ax.set(ylabel="um", title="its last three revolutions")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax = axes[3]
    _line(ax, t[win], err[win], lw=0.8, color="C3")
    # scaled on the op itself: the step of the op after it (a retract) may run off the scale
    own = extra.get("windows", {}).get(op) if op is not None else None
    sel = err[own] if own is not None and own.any() else err[win]
    lim = float(np.max(np.abs(sel))) if sel.size else 1.0
    ax.set_ylim(-1.1 * max(lim, 0.01), 1.1 * max(lim, 0.01))
    ax.set(xlabel="time (s)", ylabel="error (um)",
           title="tracking error over the main op (tool position - command)")
    for a in axes:
        a.grid(True, alpha=0.3)
    return _save(plt, fig, path, "tracking.png",
                 f"Command, tool position and tracking error; zoom on {name}")


def _rings(ax, values_um, offset: float) -> None:
    """Radial ticks labelled in um of deviation (the plot's radius is deviation + offset)."""
    lo, hi = float(np.min(values_um)), float(np.max(values_um))
    span = max(hi - lo, 1e-3)
    step = 10.0 ** math.floor(math.log10(span / 2.0))
    for m in (1.0, 2.0, 5.0, 10.0):
        if span / (m * step) <= 4.0:
            step *= m
            break
    ticks = np.arange(math.floor(lo / step) * step, hi + step * 0.999, step)
    ax.set_rticks(ticks + offset)
    ax.set_yticklabels([f"{v:+.3g} um" if v else "0 um" for v in ticks], fontsize=7)
    ax.set_rlim(offset + ticks[0] - 0.3 * step, offset + ticks[-1] + 0.3 * step)
    ax.set_rlabel_position(100.0)


def _plot_section(plt, path, result, doc, extra):
    pm = extra.get("part")
    feats = [f for f in doc.get("features", [])][:3]
    surf = result.surface
    theta = np.deg2rad(surf.angles_deg)
    ring = np.append(theta, theta[0])
    cols = max(1, len(feats))
    fig = plt.figure(figsize=(max(4.6 * cols, 7.0), 9.6), layout="constrained")
    if not feats or pm is None:
        ax = fig.add_subplot(1, 1, 1, projection="polar")
        ax.set_title("no feature was cut")
        return _save(plt, fig, path, "section.png", "Finished section per feature")
    z = surf.station_z_mm
    lines = []
    for k, f in enumerate(feats):
        body = [s for s in np.flatnonzero(pm.station_feature == f["feature"])
                if f["body_z_min_mm"] <= z[s] <= f["body_z_max_mm"]]
        err = (pm.real_mm - pm.ideal_mm) * 1000.0
        s = max(body, key=lambda i: np.ptp(err[i])) if body else int(np.argmin(np.abs(z - f["z_min_mm"])))
        real = (pm.real_mm[s] - pm.ideal_mm[s].mean()) * 1000.0
        cmd = (pm.ideal_mm[s] - pm.ideal_mm[s].mean()) * 1000.0
        both = np.concatenate((real, cmd))
        off = -float(both.min()) + 0.6 * max(float(np.ptp(both)), 1.0)
        ax = fig.add_subplot(2, cols, k + 1, projection="polar")
        ax.set_theta_zero_location("E")
        lines = [ax.plot(ring, np.append(cmd, cmd[0]) + off, "k--", lw=1.0,
                         label="the part the program asks for")[0],
                 ax.plot(ring, np.append(real, real[0]) + off, lw=1.2, color="C0",
                         label="finished part")[0]]
        _rings(ax, both, off)
        ax.set_title(f"feature {f['feature']}, line {f['line']}: Z {z[s]:.2f} mm\n"
                     f"D {2 * pm.real_mm[s].mean():.4f} mm, radius about its mean", fontsize=9)
        e = err[s]
        off_e = -float(e.min()) + 0.6 * max(float(np.ptp(e)), 0.05)
        ax = fig.add_subplot(2, cols, cols + k + 1, projection="polar")
        ax.set_theta_zero_location("E")
        lines.append(ax.plot(ring, np.append(e, e[0]) + off_e, lw=1.2, color="C3",
                             label="form error: finished - asked for")[0])
        _rings(ax, e, off_e)
        ax.set_title(f"form error {np.ptp(e):.3f} um p-p at Z {z[s]:.2f} mm", fontsize=9)
    fig.legend(handles=lines, loc="outside lower center", ncol=3 if cols > 1 else 2, fontsize=8)
    return _save(plt, fig, path, "section.png",
                 "Finished section of each feature (its worst station) against the part the "
                 "program asks for; radial scales in um")


def _plot_unrolled(plt, path, result, doc, extra):
    """A profile table's feature unrolled, angle x Z: the part asked for, the finished part
    (with the asked-for part's contours over it) and the form error, each station about its
    mean radius; None without a table."""
    pm = extra.get("part")
    feats = [f for f in doc.get("features", []) if f.get("table")][:2]
    if pm is None or not feats:
        return None
    surf = result.surface
    z, ang = surf.station_z_mm, surf.angles_deg
    fig, axes = plt.subplots(len(feats), 3, figsize=(15, 4.2 * len(feats)), squeeze=False,
                             layout="constrained")
    for row, f in zip(axes, feats):
        st = np.array([s for s in np.flatnonzero(pm.station_feature == f["feature"])
                       if f["body_z_min_mm"] <= z[s] <= f["body_z_max_mm"]])
        if st.size == 0:
            continue
        ideal = (pm.ideal_mm[st] - pm.ideal_mm[st].mean(axis=1, keepdims=True)) * 1000.0
        real = (pm.real_mm[st] - pm.real_mm[st].mean(axis=1, keepdims=True)) * 1000.0
        err = real - ideal
        lim = float(np.max(np.abs(ideal))) or 1.0
        extent = (float(ang[0]), float(ang[-1]), float(z[st[0]]), float(z[st[-1]]))
        for ax, data, title, cmap, vlim in (
                (row[0], ideal, "asked for (the table at each Z)", "coolwarm", lim),
                (row[1], real, "finished part, contours: asked for", "coolwarm", lim),
                (row[2], err, f"form error: finished - asked for, {f['form_error_um']:.3f} um p-p "
                              f"at worst", "PiYG", max(float(np.max(np.abs(err))), 1e-3))):
            im = ax.imshow(data, aspect="auto", origin="lower", extent=extent, cmap=cmap,
                           vmin=-vlim, vmax=vlim, interpolation="nearest")
            fig.colorbar(im, ax=ax, label="radius about the station's mean, um")
            ax.set_xlabel("spindle angle from the index, deg")
            ax.set_ylabel("Z, mm")
            ax.set_title(f"feature {f['feature']} ({f['table']}): {title}", fontsize=9)
        if st.size > 1:
            row[1].contour(ang, z[st], ideal, levels=8, colors="k", linewidths=0.5)
    return _save(plt, fig, path, "unrolled.png",
                 "Profile tables unrolled (angle x Z): the part asked for, the finished part and "
                 "the form error, each station about its mean radius")


def _plot_amplifier(plt, path, result, doc, extra):
    v, cur, sat = extra["amplifier"]
    t = result.trace.time_s
    a = doc["amplifier"]
    lo, hi = a["voltage_range_v"]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True, layout="constrained")
    _line(axes[0], t, v, lw=0.8)
    for lim in (lo, hi):
        axes[0].axhline(lim, color="C3", ls="--", lw=0.8)
    axes[0].set(ylabel="voltage (V, about the bias)", title="amplifier output against its range")
    _line(axes[1], t, cur, lw=0.8)
    for lim in (-a["current_limit_a"], a["current_limit_a"]):
        axes[1].axhline(lim, color="C3", ls="--", lw=0.8)
    axes[1].set(xlabel="time (s)", ylabel="current (A)", title="amplifier current against its limit")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return _save(plt, fig, path, "amplifier.png", "Amplifier voltage and current")


def _plot_spindle(plt, path, result):
    tr = result.trace
    fig, ax = plt.subplots(figsize=(10, 3.5), layout="constrained")
    _line(ax, tr.time_s, tr.command_rpm, lw=1.0, label="commanded")
    _line(ax, tr.time_s, tr.rpm, lw=0.8, label="actual")
    ax.set(xlabel="time (s)", ylabel="rpm", title="spindle speed")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, path, "spindle.png", "Spindle speed")


def _plot_phase(plt, path, result, extra, comparison):
    curves = extra.get("phase_by_rev", {})
    if not any(len(v[1]) for v in curves.values()):
        return None
    fig, ax = plt.subplots(figsize=(10, 4), layout="constrained")
    label = {"phase": "encoder phase (piezoturn)", "time": "commanded speed only (thesis)"}
    for line, (revs, err) in curves.items():
        if len(err):
            ax.plot(np.arange(len(err)), err, lw=1.4,
                    label=f"line {line}: {label[result.options.sync]}")
    if comparison is not None:
        other, _, other_extra = comparison
        for line, (revs, err) in other_extra.get("phase_by_rev", {}).items():
            if len(err):
                ax.plot(np.arange(len(err)), err, lw=1.4, ls="--",
                        label=f"line {line}: {label[other.options.sync]}")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set(xlabel="revolutions at full profile", ylabel="phase error (spindle deg, + = late)",
           title="where the profile is cut against where the program put it")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, path, "phase.png", "Phase error per revolution")


def _cell(v, spec: str = "") -> str:
    return "-" if v is None else html.escape(format(v, spec) if spec else str(v))


def _verdict_table(doc: dict) -> str:
    """The report's first page: the verdict, one row per feature, then the problems."""
    esc = html.escape
    v = doc.get("verdict", {})
    checks = {f["feature"]: {c["name"]: c for c in f["checks"]} for f in v.get("features", [])}
    rows = []
    for f in doc.get("features", []):
        ck = checks.get(f["feature"], {})

        def judged(name, value, spec):
            c = ck.get(name)
            if c is None:
                return f"<td>{_cell(value, spec)}</td>"
            mark = "ok" if c["ok"] else "OUT"
            return (f"<td class='{mark}'>{_cell(value, spec)} "
                    f"<small>(&le; {c['tolerance_um']:g}) {mark}</small></td>")
        what = (f"{f['table']} table, {f['pp_um']:.2f} um p-p" if f.get("table") else
                f"M154 {f['lobes']}-lobe {f['pp_um']:g} um p-p" if f["kind"] == "profile"
                else "diameter")
        ok = all(c["ok"] for c in ck.values())
        rows.append(f"<tr><td>{f['feature']}</td><td>{f['line']}</td><td>{esc(what)}</td>"
                    f"<td>{f['body_z_min_mm']:.2f} .. {f['body_z_max_mm']:.2f}</td>"
                    f"<td>{_cell(f['diameter_mm'], '.4f')}</td>"
                    + judged("diameter", f["diameter_error_um"], "+.2f")
                    + judged("form", f["form_error_um"], ".3f")
                    + judged("concentricity", f["concentricity_um"], ".3f")
                    + f"<td>{_cell(f.get('phase_error_deg'), '+.3f')}</td>"
                    + judged("mark", f.get("mark_um"), ".3f")
                    + f"<td class='{'ok' if ok else 'OUT'}'>{'OK' if ok else 'OUT'}</td></tr>")
    problems = "".join(
        f"<li><code>{esc(d['file'])}:{d['line']}</code> {esc(d['severity'])}: "
        f"{esc(d['message'])} [{esc(d['code'])}]</li>"
        for d in doc.get("diagnostics", []) if d["severity"] == "error") or "<li>none</li>"
    head = "OK: every feature within tolerance, you may cut" if v.get("ok") else "FAIL: do not cut"
    tol = v.get("tolerances")
    tol_text = ""
    if tol:
        from spindle_sync.tolerances import Tolerances
        tol_text = f"<p>Tolerances: {esc(Tolerances.from_dict(tol).text())}.</p>"
    return f"""<h2 class='{"ok" if v.get("ok") else "OUT"}'>Verdict: {esc(head)}</h2>
<table><tr><th>feature</th><th>line</th><th>what</th><th>Z mm</th><th>D mm</th>
<th>diameter error um</th><th>form error um p-p</th><th>concentricity um</th>
<th>phase error deg</th><th>retract mark um</th><th>verdict</th></tr>{''.join(rows)}</table>
{tol_text}<p>Stock: {esc(doc.get('stock') or '-')}.</p>
<h3>Problems</h3><ul>{problems}</ul>"""


def _html(result, doc, plots) -> str:
    esc = html.escape
    rows = []
    for op in doc["ops"]:
        rows.append("<tr>" + "".join(f"<td>{_cell(op.get(k))}</td>"
                                     for k in ("line", "kind", "freq_hz", "pp_um", "tracking_rms_um",
                                               "tracking_peak_um", "phase_error_deg")) + "</tr>")
    st_rows = []
    for s in doc["surface"]["stations"]:
        st_rows.append("<tr>" + "".join(f"<td>{_cell(s.get(k))}</td>"
                                        for k in ("z_mm", "feature", "edge", "mean_diameter_mm",
                                                  "roundness_um", "profile_error_pp_um",
                                                  "concentricity_um", "phase_error_deg")) + "</tr>")
    diags = "".join(f"<li><code>{esc(d['file'])}:{d['line']}</code> {esc(d['severity'])}: "
                    f"{esc(d['message'])}</li>" for d in doc["diagnostics"]) or "<li>none</li>"
    figs = "".join(f"<figure><img src='{esc(n)}' alt='{esc(t)}'><figcaption>{esc(t)}</figcaption>"
                   f"</figure>" for n, t in plots)
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>piezoturn dry run: {esc(result.prepared.filename)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;font-size:90%}}img{{max-width:100%}}
.ok{{color:#060}}.OUT{{color:#b00;font-weight:bold}}
.page{{page-break-after:always;break-after:page}}</style></head><body>
<div class="page"><h1>Dry run of {esc(result.prepared.filename)}</h1>
{_verdict_table(doc)}</div>
<h2>Summary</h2><pre>{esc(summary_text(doc))}</pre>
<h2>Diagnostics</h2><ul>{diags}</ul>
<h2>Operations</h2><table><tr><th>line</th><th>kind</th><th>freq Hz</th><th>p-p um</th>
<th>tracking RMS um</th><th>tracking peak um</th><th>phase error deg</th></tr>{''.join(rows)}</table>
<h2>Plots</h2>{figs}
<h2>Finished part, per Z station</h2><table><tr><th>Z mm</th><th>feature</th><th>edge</th>
<th>mean diameter mm</th><th>roundness um</th><th>form error um p-p</th><th>concentricity um</th>
<th>phase error deg</th></tr>{''.join(st_rows)}</table>
<p>All numbers: <a href="metrics.json">metrics.json</a>. What they mean: docs/simulate.md.</p>
</body></html>
"""
